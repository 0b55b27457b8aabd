"""xfer's intersections as Gymnasium environments.

Each environment is one xfer task played by xfer's own simulator (the Rust
extension ``xfer_gym._xfer``, the code ``xfer sim`` and xfer's training run):
the observation, the five actions, the rewards, the outcomes and the step cap
are those of docs/tasks.md, and episode ``i`` after ``reset(seed=S)`` meets
the traffic of ``xfer sim --seed S``'s episode ``i``.
"""

from __future__ import annotations

import importlib.util
import os
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces

from . import _xfer

#: The five SUMO tasks of Isele & Cosgun (2017), in xfer's names.
TASKS = ("right", "left", "left2", "forward", "challenge")

#: What each action index does (Q-network output order, as in xfer).
ACTIONS = ("go", "wait 1", "wait 2", "wait 4", "wait 8")

ROWS, COLS, CHANNELS = _xfer.ROWS, _xfer.COLS, _xfer.CHANNELS


def _setting(key: str, value: Any) -> str:
    """One keyword argument as the ``KEY=VALUE`` that ``xfer sim --set`` takes."""
    if value is None:
        raise ValueError(
            f"setting {key}=None has no meaning\n"
            "  (hint: leave the keyword out to keep xfer's default; docs/tasks.md lists them)"
        )
    if isinstance(value, bool):
        value = "true" if value else "false"
    return f"{key}={value}"


def _observation_space(max_speed: float) -> spaces.Box:
    # Channels: occupancy in [0, 1]; speed over the speed limit, in [0,
    # max_speed]; heading relative to the ego over 180 degrees, in [-1, 1].
    low = np.zeros((ROWS, COLS, CHANNELS), dtype=np.float32)
    high = np.ones((ROWS, COLS, CHANNELS), dtype=np.float32)
    high[:, :, 1] = max_speed
    low[:, :, 2] = -1.0
    return spaces.Box(low=low, high=high, dtype=np.float32)


class XferEnv(gymnasium.Env):
    """One of xfer's intersection tasks.

    Args:
        task: ``right``, ``left``, ``left2``, ``forward``, ``challenge``, or the
            path of a recording's intersection file.
        render_mode: ``None`` or ``"svg"`` (``render()`` returns the current
            decision drawn in the ego frame, as ``xfer sim --render`` does).
        **settings: simulation parameters, as ``xfer sim --set KEY=VALUE``
            takes them (``arrival_probability=0.3``, ``lanes=2``, ...).

    Observation: ``Box(18, 26, 3)`` float32, rows x columns x channels of the
    ego-centric grid (docs/tasks.md: occupancy, speed / speed limit, relative
    heading / 180 degrees; the speed channel is bounded by
    1.01 * (1 + 2 * speed_dev) on a SUMO task, and on a recording by its
    fastest car's speed over the speed limit, both rounded up to the next
    float32).
    Actions: ``Discrete(5)``: go, wait 1, 2, 4, 8 steps.
    Reward: the sum over the simulated steps of a decision (-0.01 a step, +1
    success, -1 collision, 0 timeout). ``terminated`` on success or collision,
    ``truncated`` on the step cap (timeout); ``info["outcome"]`` says which
    when an episode ends.

    Seeding: ``reset(seed=S)`` sets the base seed and starts episode 0 of it;
    each later ``reset()`` starts the next episode. Episode ``i`` meets the
    traffic of ``derive_seed(S, i)``, the same as ``xfer sim --seed S``'s
    episode ``i``, whatever ran before it. ``reset(options={"episode": i})``
    starts episode ``i`` of the current base seed directly. A first
    ``reset()`` without a seed draws the base seed from Gymnasium's
    ``np_random`` (itself seeded from the OS).
    """

    metadata = {"render_modes": ["svg"], "render_fps": 5}

    def __init__(self, task: str = "right", render_mode: str | None = None, **settings: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode {render_mode!r} is not offered\n  (hint: None or 'svg')"
            )
        task = os.fspath(task)
        if task in TASKS and importlib.util.find_spec("libsumo") is None:
            raise ImportError(
                "libsumo is not installed in this Python environment\n"
                "  (hint: pip install eclipse-sumo==1.28.0 libsumo==1.28.0)"
            )
        self._sim = _xfer.Simulator(task, [_setting(k, v) for k, v in settings.items()])
        self.render_mode = render_mode
        # The speed channel's bound (the extension's `speed_max`): on a SUMO
        # task, the traffic's fastest desired speed, (1 + 2 speed_dev) times
        # the limit, with 1% slack for SUMO's rounding; on a recording, its
        # fastest replayed car, known once it is loaded. Over the speed limit
        # either way, as the channel is.
        self.observation_space = _observation_space(self._sim.speed_max)
        self.action_space = spaces.Discrete(len(ACTIONS))
        self.task = self._sim.task
        self.base_seed: int | None = None
        self.episode_index: int | None = None
        self._next_episode = 0

    @staticmethod
    def _obs(raw: bytes) -> np.ndarray:
        return np.frombuffer(raw, dtype="<f4").reshape(ROWS, COLS, CHANNELS).astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.base_seed = int(seed)
            self._next_episode = 0
        elif self.base_seed is None:
            self.base_seed = int(self.np_random.integers(0, 2**63))
            self._next_episode = 0
        if options and "episode" in options:
            episode = int(options["episode"])
            if episode < 0:
                raise ValueError(f"options['episode'] = {episode} must be 0 or more")
            self._next_episode = episode
        self.episode_index = self._next_episode
        self._next_episode += 1
        episode_seed = _xfer.derive_seed(self.base_seed, self.episode_index)
        obs = self._obs(self._sim.reset(episode_seed))
        # Seeds are 64-bit unsigned: as NumPy's uint64, so that a vector
        # env's info arrays hold them (a Python int over 2**63 does not fit
        # the int64 array Gymnasium would make for it).
        info = {
            "episode_index": self.episode_index,
            "episode_seed": np.uint64(episode_seed),
            "base_seed": np.uint64(self.base_seed),
        }
        return obs, info

    def step(self, action):
        raw, reward, outcome, steps = self._sim.step(int(action))
        info: dict[str, Any] = {"steps": steps, "episode_steps": self._sim.episode_steps()}
        if outcome is not None:
            info["outcome"] = outcome
            if outcome == "success":
                info["time_to_cross"] = self._sim.time_to_cross()
        terminated = outcome in ("success", "collision")
        truncated = outcome == "timeout"
        return self._obs(raw), float(reward), terminated, truncated, info

    def policy_action(self, name: str = "ttc", threshold: float | None = None) -> int:
        """The action xfer's rule-based policy ``name`` (``ttc`` or ``go``) takes
        now, from the same ground truth ``xfer sim --policy NAME`` reads."""
        return self._sim.policy_action(name, threshold)

    def svg(self, title: str | None = None) -> str:
        """The current decision drawn in the ego frame, as SVG text."""
        return self._sim.render_svg(title or f"{self.task}: episode {self.episode_index}")

    def render(self):
        if self.render_mode == "svg":
            return self.svg()
        return None

    def close(self):
        self._sim.close()
        super().close()


class RecordedEnv(XferEnv):
    """A recorded intersection replayed (docs/recordings.md): ``path`` is its
    intersection file; everything else is as for the SUMO tasks."""

    def __init__(self, path: str | os.PathLike, render_mode: str | None = None, **settings: Any):
        super().__init__(task=os.fspath(path), render_mode=render_mode, **settings)


def register_envs() -> None:
    """Registers ``xfer/<task>-v0`` for the five tasks and ``xfer/recorded-v0``."""
    for task in TASKS:
        env_id = f"xfer/{task}-v0"
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="xfer_gym.envs:XferEnv", kwargs={"task": task})
    if "xfer/recorded-v0" not in gymnasium.registry:
        gymnasium.register(id="xfer/recorded-v0", entry_point="xfer_gym.envs:RecordedEnv")
