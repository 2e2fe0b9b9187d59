"""The L-SA project's first-person multi-target navigation simulator, batched, from Python.

An agent gets an instruction naming one of a map's targets and must walk to it; some targets
("hard") always spawn far from the start. The paper's six maps are built in: no game files,
no display. ``make`` gives an EnvPool-style batch of envs with automatic reset::

    import lsa_sim
    env = lsa_sim.make("studio-2n2h", num_envs=64, seed=0)
    obs, info = env.reset()
    obs, reward, terminated, truncated, info = env.step(actions)   # actions: (64,) ints 0..2

``obs["obs"]`` is uint8 ``(num_envs, 16, 42, 42)``: the 4 frames rendered during the last
action's 4 tics, oldest first, each as R, G, B and depth planes. ``obs["instruction"]`` is the
target index each env's current episode asks for. When an episode ends, the env starts the next
one in the same step: the returned observation and instruction are already the new episode's,
and ``info["success"]``, ``info["target"]`` (the instruction of the episode that ended) and
``info["elapsed_step"]`` describe the step just taken.

``gymnasium.make("lsa_sim/studio-2n2h-v0")`` (any map name) gives one env without auto-reset,
the plain Gymnasium interface.
"""

from __future__ import annotations

from typing import Any, Optional, Sequence

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector.utils import batch_space

from ._native import NativePool, map_info, maps

__all__ = ["make", "maps", "map_info", "VectorEnv", "SingleEnv", "ACTIONS"]

#: The actions, by index.
ACTIONS = ("turn_left", "turn_right", "move_forward")

OBS_SHAPE = (16, 42, 42)


def _observation_space(map_name: str) -> spaces.Dict:
    n_targets = len(map_info(map_name)["targets"])
    return spaces.Dict(
        {
            "obs": spaces.Box(0, 255, OBS_SHAPE, dtype=np.uint8),
            "instruction": spaces.Discrete(n_targets),
        }
    )


def _as_index_array(values: Any, n: int, what: str) -> np.ndarray:
    """``values`` as a contiguous int64 array of ``n`` entries, or a one-line ValueError."""
    array = np.asarray(values)
    if array.dtype.kind not in "iu":
        raise ValueError(f"{what} must be integers, got dtype {array.dtype}")
    if array.shape != (n,):
        raise ValueError(f"{what} must have shape ({n},), got {array.shape}")
    return np.ascontiguousarray(array, dtype=np.int64)


class VectorEnv:
    """``num_envs`` simulators of one map stepped as a batch, with automatic reset.

    Episode layouts and uniformly drawn instructions are deterministic per (seed, env index),
    whatever ``num_threads``. Each ``reset`` and ``step`` returns a new observation array; with
    ``copy=False`` it is the pool's one buffer instead, overwritten by the next call (copy what
    you keep).
    """

    metadata = {"render_modes": ["rgb_array"], "autoreset_mode": "same-step"}

    def __init__(
        self,
        map_name: str,
        num_envs: int,
        seed: int = 0,
        num_threads: int = 1,
        random_heading: bool = False,
        copy: bool = True,
    ) -> None:
        self._native = NativePool(map_name, num_envs, seed, num_threads, random_heading, True)
        self.map_name = map_name
        self.num_envs = num_envs
        self.copy = copy
        info = map_info(map_name)
        self.target_names = [name for name, _ in info["targets"]]
        self.target_difficulties = [difficulty for _, difficulty in info["targets"]]
        self.max_steps = info["max_steps"]
        self.single_observation_space = _observation_space(map_name)
        self.single_action_space = spaces.Discrete(len(ACTIONS))
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self._obs = np.zeros((num_envs, *OBS_SHAPE), dtype=np.uint8)
        self._env_id = np.arange(num_envs, dtype=np.int64)

    def _next_buffer(self) -> np.ndarray:
        """Where the next observations go: with ``copy``, a new array each call (the envs write
        straight into it, so nothing is copied afterwards); without, the pool's one buffer."""
        if self.copy:
            return np.empty((self.num_envs, *OBS_SHAPE), dtype=np.uint8)
        return self._obs

    def _observation(self, instruction: np.ndarray) -> dict:
        return {"obs": self._obs, "instruction": instruction}

    def reset(self, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts a new episode in every env; with ``seed``, replays the pool from its start."""
        if options:
            raise ValueError(f"reset takes no options, got {sorted(options)}")
        if seed is not None and not (isinstance(seed, (int, np.integer)) and seed >= 0):
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        buffer = self._next_buffer()
        instruction, *_ = self._native.reset(buffer, None if seed is None else int(seed))
        self._obs = buffer
        return self._observation(instruction), {"env_id": self._env_id.copy()}

    def step(self, actions: Any):
        """Plays ``actions[i]`` (0 turn left, 1 turn right, 2 forward) in env ``i``."""
        actions = _as_index_array(actions, self.num_envs, "actions")
        buffer = self._next_buffer()
        instruction, reward, terminated, truncated, success, target, elapsed = self._native.step(
            actions, buffer
        )
        self._obs = buffer
        info = {
            "env_id": self._env_id.copy(),
            "success": success,
            "target": target,
            "elapsed_step": elapsed,
        }
        return self._observation(instruction), reward, terminated, truncated, info

    def set_instructions(self, instructions: Sequence[int]) -> None:
        """Sets each env's next episode's instruction (-1: draw it uniformly), used once.

        Call it before the ``step`` (or ``reset``) that starts the episodes, e.g. with draws
        from an active-querying distribution before every step.
        """
        self._native.set_instructions(_as_index_array(instructions, self.num_envs, "instructions"))

    def render(self, env_id: int = 0, size: int = 320):
        """Env ``env_id``'s newest RGB frame ``(42, 42, 3)`` and the map from above
        ``(size, size, 3)``: walls, targets (hard ones outlined red, the instructed one ringed
        green) and the path of the current episode."""
        return self._native.render(env_id, size)

    def layout(self, env_id: int = 0) -> dict:
        """Env ``env_id``'s current episode in world units (y up): ``agent`` (x, y, heading in
        degrees), ``targets`` [(index, class, difficulty, x, y)], ``instruction``, ``steps``."""
        return self._native.layout(env_id)

    def close(self) -> None:
        """Nothing to release; here for Gymnasium's interface."""


def make(map_name: str, num_envs: int, **options: Any) -> VectorEnv:
    """A batch of ``num_envs`` envs of ``map_name`` (one of ``maps()``); ``options`` are
    ``VectorEnv``'s: ``seed=0, num_threads=1, random_heading=False, copy=True``."""
    return VectorEnv(map_name, num_envs, **options)


class SingleEnv(gymnasium.Env):
    """One env with the plain Gymnasium interface: no auto-reset, ``reset`` starts the next
    episode. ``options={"instruction": k}`` in ``reset`` chooses its instruction."""

    # One agent step is 4 of Doom's 35 tics per second.
    metadata = {"render_modes": ["rgb_array"], "render_fps": 8.75}

    def __init__(self, map_name: str, render_mode: Optional[str] = None, random_heading: bool = False):
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self._native = NativePool(map_name, 1, 0, 1, random_heading, False)
        self.map_name = map_name
        self.render_mode = render_mode
        self.observation_space = _observation_space(map_name)
        self.action_space = spaces.Discrete(len(ACTIONS))
        self._obs = np.zeros((1, *OBS_SHAPE), dtype=np.uint8)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        options = dict(options or {})
        if "instruction" in options:
            self._native.set_instructions(
                _as_index_array([options.pop("instruction")], 1, "instruction")
            )
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; the one option is 'instruction'")
        instruction, *_ = self._native.reset(self._obs, seed)
        return self._observation(instruction), {"env_id": 0}

    def step(self, action):
        actions = _as_index_array([action], 1, "action")
        instruction, reward, terminated, truncated, success, target, elapsed = self._native.step(
            actions, self._obs
        )
        info = {"success": bool(success[0]), "target": int(target[0]), "elapsed_step": int(elapsed[0])}
        return (
            self._observation(instruction),
            float(reward[0]),
            bool(terminated[0]),
            bool(truncated[0]),
            info,
        )

    def _observation(self, instruction: np.ndarray) -> dict:
        return {"obs": self._obs[0].copy(), "instruction": np.int64(instruction[0])}

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("render() without render_mode='rgb_array' returns nothing")
            return None
        return self._native.render(0, 320)[1]


for _name in maps():
    gymnasium.register(
        id=f"lsa_sim/{_name}-v0",
        entry_point=SingleEnv,
        kwargs={"map_name": _name},
        max_episode_steps=None,
        disable_env_checker=True,
    )
