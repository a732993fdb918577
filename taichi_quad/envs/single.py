"""A single-env ``gymnasium.Env`` over the same machinery (one robot, no autoreset)."""
import warnings
from typing import Optional

import gymnasium as gym
import numpy as np

from .vector import QuadVecEnv


class QuadEnv(gym.Env):
    """One quadruped; same observation, action, reward and termination as :class:`QuadVecEnv`
    (see its docstring).  Call ``reset()`` after an episode ends.  Info values are scalars."""

    metadata = {"render_modes": ["rgb_array", "human"], "render_fps": 25}

    def __init__(self, render_mode: Optional[str] = None, **kwargs):
        kwargs.pop("num_envs", None)
        self._vec = QuadVecEnv(num_envs=1, render_mode=render_mode, autoreset=False, **kwargs)
        self.render_mode = render_mode
        self.observation_space = self._vec.single_observation_space
        self.action_space = self._vec.single_action_space
        self.config = self._vec.config
        self._done = True

    @property
    def sim(self):
        return self._vec.sim

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        super().reset(seed=seed)
        # the vector env keeps its own RNG: derive it from ours so that seeds reproduce
        vec_seed = None if seed is None else int(self.np_random.integers(2**31 - 1))
        if seed is None and self._vec._pool is None:
            vec_seed = int(self.np_random.integers(2**31 - 1))
        obs, info = self._vec.reset(seed=vec_seed, options=options)
        self._done = False
        return obs[0], self._unbatch(info)

    def step(self, action):
        if self._done:
            raise RuntimeError("the episode has ended: call reset()")
        a = np.asarray(action)
        if a.shape != (8,):
            raise ValueError(f"action: expected shape (8,), got {a.shape}")
        obs, r, term, trunc, info = self._vec.step(a[None])
        self._done = bool(term[0] or trunc[0])
        return obs[0], float(r[0]), bool(term[0]), bool(trunc[0]), self._unbatch(info)

    @staticmethod
    def _unbatch(info):
        out = {}
        for k, v in info.items():
            if k.startswith("_") or isinstance(v, dict):
                continue
            v = v[0]
            out[k] = v.item() if isinstance(v, np.generic) else v
        return out

    def render(self):
        """``rgb_array``: the frame (H, W, 3) uint8; ``human``: show it in the window, return
        None (see :meth:`QuadVecEnv.render`).  None before the first reset, or with no render mode."""
        if self.render_mode == "rgb_array":
            return None if self._vec._terrain is None else self._vec.frame(0)
        return self._vec.render()

    def close(self):
        self._vec.close()


def deprecation(deprecated_id: str, new_id: str) -> None:
    warnings.warn(f"{deprecated_id} is deprecated: the same env is now {new_id} (a different course is a "
                  f"different env name, not a version)", DeprecationWarning, stacklevel=4)


def deprecated_env(deprecated_id: str, new_id: str, **kwargs) -> QuadEnv:
    """The entry point of a deprecated id (:data:`taichi_quad.envs.DEPRECATED_IDS`): its new
    id's env, with a :class:`DeprecationWarning`."""
    deprecation(deprecated_id, new_id)
    return QuadEnv(**kwargs)
