"""xfer's unsignalled intersections as Gymnasium environments.

    import gymnasium, xfer_gym
    env = gymnasium.make("xfer/right-v0")              # or left, left2, forward, challenge
    env = gymnasium.make("xfer/recorded-v0", path="recordings/synthetic-left/train.yaml")
    env = gymnasium.make("xfer_gym:xfer/left-v0", arrival_probability=0.3)   # without the import

See python/README.md for the spaces, the seeding and vectorised use.
"""

from ._xfer import derive_seed
from .envs import ACTIONS, TASKS, RecordedEnv, XferEnv, register_envs

register_envs()

__all__ = ["ACTIONS", "TASKS", "RecordedEnv", "XferEnv", "derive_seed", "register_envs"]
