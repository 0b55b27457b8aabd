"""Gymnasium's own checker passes on every environment xfer registers."""

import gymnasium
import pytest
from gymnasium.utils.env_checker import check_env

import xfer_gym
from conftest import RECORDING


@pytest.mark.parametrize("task", xfer_gym.TASKS)
def test_check_env_passes_on_each_sumo_task(task):
    env = gymnasium.make(f"xfer/{task}-v0")
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_check_env_passes_on_a_recording():
    env = gymnasium.make("xfer/recorded-v0", path=RECORDING)
    try:
        check_env(env.unwrapped, skip_render_check=True)
    finally:
        env.close()


def test_the_spaces_are_the_papers():
    env = gymnasium.make("xfer/left-v0")
    assert env.observation_space.shape == (18, 26, 3)
    assert env.action_space.n == 5
    env.close()


@pytest.mark.parametrize("speed_dev", [0.1, 0.25])
def test_observations_lie_in_the_space_the_bound_on_speed_included(speed_dev):
    env = gymnasium.make("xfer/left2-v0", speed_dev=speed_dev).unwrapped
    env.action_space.seed(0)
    fastest = 0.0
    try:
        obs, _ = env.reset(seed=2)
        for _ in range(400):
            assert env.observation_space.contains(obs)
            fastest = max(fastest, float(obs[:, :, 1].max()))
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                obs, _ = env.reset()
    finally:
        env.close()
    # The bound is near what traffic reaches: not vacuous.
    assert 1.0 < fastest <= env.observation_space.high[0, 0, 1]
