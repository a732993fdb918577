"""Gymnasium environments on the simulator.

Registered ids (after ``import taichi_quad``):

* ``TaichiQuad-v0``: rough courses with 5 obstacles (the paper's main setting);
* ``TaichiQuadFlat-v0``: flat courses with 5 obstacles;
* ``TaichiQuad-v1``, ``TaichiQuadFlat-v1``: the same on the ``challenging`` course preset
  (gaps 3-7 m, stumps 1.5-3 m: :data:`taichi_quad.courses.COURSES`); ``-v0`` is unchanged.

``course="challenging"`` (or a :class:`~taichi_quad.courses.CourseConfig`) picks the course of
any id.

``gymnasium.make(id, reward="drs", target="vx", ...)`` gives a single :class:`QuadEnv`;
``gymnasium.make_vec(id, num_envs=N, ...)`` gives the natively batched :class:`QuadVecEnv`.
"""
import gymnasium

from .config import EnvConfig
from .layout import ACTION_DIM, OBS_DIM, OBS_LAYOUT, OBS_NAMES, action_to_targets, obs_index, targets_to_action
from .rewards import RewardConfig, make_reward
from .single import QuadEnv
from .vector import QuadVecEnv, start_conditions

ENV_IDS = {"TaichiQuad-v0": dict(rough=True), "TaichiQuadFlat-v0": dict(rough=False),
           "TaichiQuad-v1": dict(rough=True, course="challenging"),
           "TaichiQuadFlat-v1": dict(rough=False, course="challenging")}


def register_envs():
    for env_id, kw in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="taichi_quad.envs.single:QuadEnv",
                               vector_entry_point="taichi_quad.envs.vector:QuadVecEnv", kwargs=dict(kw))


register_envs()

__all__ = ["QuadEnv", "QuadVecEnv", "EnvConfig", "RewardConfig", "make_reward", "OBS_LAYOUT", "OBS_NAMES", "OBS_DIM",
           "ACTION_DIM", "obs_index", "action_to_targets", "targets_to_action", "ENV_IDS", "start_conditions"]
