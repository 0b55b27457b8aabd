"""Gymnasium's own checker passes, without a warning, on every environment
xfer registers."""

import csv
import math
import warnings

import gymnasium
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import xfer_gym
from conftest import RECORDING


def check_env_without_warnings(env):
    """`check_env`, failing on any warning it gives (an unbounded Box, say)."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, skip_render_check=True)
    messages = [f"{w.category.__name__}: {w.message}" for w in caught]
    assert not messages, "check_env warned:\n" + "\n".join(messages)


@pytest.mark.parametrize("task", xfer_gym.TASKS)
def test_check_env_passes_on_each_sumo_task(task):
    env = gymnasium.make(f"xfer/{task}-v0")
    try:
        check_env_without_warnings(env.unwrapped)
    finally:
        env.close()


def test_check_env_passes_on_a_recording_without_warnings():
    env = gymnasium.make("xfer/recorded-v0", path=RECORDING)
    try:
        check_env_without_warnings(env.unwrapped)
    finally:
        env.close()


def test_a_recordings_speed_channel_is_bounded_by_its_fastest_car():
    # The shipped recording has no mask: every row is replayed.
    with open(RECORDING.with_suffix(".csv"), newline="") as f:
        fastest = max(math.hypot(float(r["vx"]), float(r["vy"])) for r in csv.DictReader(f))
    env = gymnasium.make("xfer/recorded-v0", path=RECORDING).unwrapped
    high = env.observation_space.high[:, :, 1]
    assert np.all(high == high[0, 0])
    # The fastest speed over the 20 m/s limit, rounded up to the next float32.
    assert fastest / 20.0 <= high[0, 0] <= fastest / 20.0 * (1 + 1e-6)
    env.action_space.seed(0)
    seen = 0.0
    try:
        obs, _ = env.reset(seed=4)
        for _ in range(400):
            assert env.observation_space.contains(obs)
            seen = max(seen, float(obs[:, :, 1].max()))
            obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
            if terminated or truncated:
                obs, _ = env.reset()
    finally:
        env.close()
    # The bound is near what the replay shows: not vacuous.
    assert 0.8 * high[0, 0] < seen <= high[0, 0]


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
