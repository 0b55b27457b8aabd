"""Decisions per second through the Gymnasium door (scripts/bench_gym.sh runs it).

  python scripts/bench_gym.py gym TASK DECISIONS         one process, xfer_gym
  python scripts/bench_gym.py vector TASK DECISIONS N    AsyncVectorEnv, N processes
  python scripts/bench_gym.py highway DECISIONS          highway-env's intersection-v0

Every row plays uniformly random actions from a fixed seed and counts one
decision per env.step of one environment (the vector rows reset in the same
step, so each step is a decision). Prints one line: `decisions seconds`.
"""

import sys
import time

import gymnasium
import numpy as np


def single(env_id, decisions, **kwargs):
    env = gymnasium.make(env_id, **kwargs)
    env.action_space.seed(0)
    env.reset(seed=0)
    start = time.perf_counter()
    for _ in range(decisions):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            env.reset()
    seconds = time.perf_counter() - start
    env.close()
    return decisions, seconds


def vector(env_id, decisions, n):
    from gymnasium.vector import AutoresetMode

    envs = gymnasium.make_vec(env_id, num_envs=n, vectorization_mode="async",
                              vector_kwargs={"autoreset_mode": AutoresetMode.SAME_STEP})
    envs.action_space.seed(0)
    envs.reset(seed=0)
    steps = decisions // n
    start = time.perf_counter()
    for _ in range(steps):
        envs.step(envs.action_space.sample())
    seconds = time.perf_counter() - start
    envs.close()
    return steps * n, seconds


def main():
    kind = sys.argv[1]
    if kind == "highway":
        import warnings

        import highway_env  # noqa: F401  (registers intersection-v0)

        # intersection-v0 is the version the comparison names; its
        # deprecation notice ("consider v2") is not news here.
        warnings.simplefilter("ignore", DeprecationWarning)

        done, seconds = single("intersection-v0", int(sys.argv[2]))
    else:
        import xfer_gym  # noqa: F401

        env_id = f"xfer/{sys.argv[2]}-v0"
        if kind == "gym":
            done, seconds = single(env_id, int(sys.argv[3]))
        else:
            done, seconds = vector(env_id, int(sys.argv[3]), int(sys.argv[4]))
    print(done, f"{seconds:.3f}")


if __name__ == "__main__":
    np.seterr(all="ignore")
    main()
