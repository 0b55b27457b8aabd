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
