"""One process per environment (libsumo runs one simulation per process):
AsyncVectorEnv works, and a second SUMO environment in one process is refused
with a message rather than waited for forever. Bad input is a clear error."""

import gymnasium
import numpy as np
import pytest

import xfer_gym  # noqa: F401  (registers the environments)


def test_async_vector_env_runs_one_simulation_per_process():
    envs = gymnasium.make_vec("xfer/right-v0", num_envs=2, vectorization_mode="async")
    try:
        obs, info = envs.reset(seed=3)
        assert obs.shape == (2, 18, 26, 3)
        # Gymnasium seeds sub-environment k with seed + k.
        assert list(info["base_seed"]) == [3, 4]
        outcomes = []
        for _ in range(60):
            obs, reward, terminated, truncated, info = envs.step(np.zeros(2, dtype=np.int64))
            if "outcome" in info:
                outcomes += [o for o, done in zip(info["outcome"], info["_outcome"]) if done]
        assert set(outcomes) <= {"success", "collision", "timeout"} and len(outcomes) >= 2
    finally:
        envs.close()


def test_a_second_sumo_env_in_one_process_is_refused_with_a_hint():
    a = gymnasium.make("xfer/right-v0")
    b = gymnasium.make("xfer/left-v0")
    try:
        a.reset(seed=0)
        with pytest.raises(RuntimeError, match="one simulation per process"):
            b.reset(seed=0)
        a.close()
        b.reset(seed=0)  # the first one closed: now it may start
    finally:
        a.close()
        b.close()


def test_an_unknown_setting_is_a_value_error_naming_it():
    with pytest.raises(ValueError, match="arival_probability"):
        gymnasium.make("xfer/right-v0", arival_probability=0.3)


def test_an_out_of_range_setting_is_a_value_error():
    with pytest.raises(ValueError, match="lanes"):
        gymnasium.make("xfer/right-v0", lanes=9)


def test_a_missing_recording_is_a_value_error_naming_the_file(tmp_path):
    with pytest.raises(ValueError, match="nope.yaml"):
        gymnasium.make("xfer/recorded-v0", path=tmp_path / "nope.yaml")


def test_an_action_outside_the_five_is_refused():
    env = gymnasium.make("xfer/right-v0").unwrapped
    try:
        env.reset(seed=0)
        with pytest.raises(ValueError, match="not one of the five"):
            env.step(7)
    finally:
        env.close()


def test_make_without_importing_first(tmp_path):
    import subprocess
    import sys

    code = ("import gymnasium; e = gymnasium.make('xfer_gym:xfer/forward-v0'); "
            "o, _ = e.reset(seed=1); print(o.shape); e.close()")
    out = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                         text=True, cwd=tmp_path)
    assert out.stdout.strip() == "(18, 26, 3)"


def test_step_before_any_reset_says_to_reset():
    env = gymnasium.make("xfer/right-v0").unwrapped
    try:
        with pytest.raises(RuntimeError, match="no episode yet"):
            env.step(0)
    finally:
        env.close()
