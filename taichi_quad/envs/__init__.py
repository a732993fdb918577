"""Gymnasium environments on the simulator.

Registered ids (after ``import taichi_quad``), one pair per course preset of
:data:`taichi_quad.courses.COURSES`:

* ``TaichiQuad-v0``: the default course, rough ground, 5 obstacles (the paper's main setting);
* ``TaichiQuadFlat-v0``: the default course on flat ground;
* ``TaichiQuadChallenging-v0``, ``TaichiQuadChallengingFlat-v0``: the ``challenging`` preset
  (gaps 3-7 m, stumps 1.5-3 m), rough and flat.

A different course is a different env name: Gymnasium reads ``-vN`` as a version of the same
env (it warns that ``-v0`` is out of date once a ``-v1`` of that name exists).  The earlier ids
``TaichiQuad-v1`` and ``TaichiQuadFlat-v1`` (the challenging course) still make the same envs,
with a :class:`DeprecationWarning`; they are kept out of Gymnasium's version lookup
(:data:`DEPRECATED_IDS`), so ``TaichiQuad-v0`` is not reported out of date.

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

from ..courses import COURSES


def _env_name(course: str, rough: bool) -> str:
    stem = "" if course == "default" else "".join(w.capitalize() for w in course.split("_"))
    return f"TaichiQuad{stem}{'' if rough else 'Flat'}-v0"


ENV_IDS = {_env_name(c, rough): (dict(rough=rough) if c == "default" else dict(rough=rough, course=c))
           for c in COURSES for rough in (True, False)}
# earlier ids of the challenging course: {old id: the id it now is}
DEPRECATED_IDS = {"TaichiQuad-v1": "TaichiQuadChallenging-v0", "TaichiQuadFlat-v1": "TaichiQuadChallengingFlat-v0"}


def env_kwargs(env_id: str) -> dict:
    """The registered keyword arguments of ``env_id`` (a deprecated id gives its new id's); {}
    for an id that is not ours."""
    return dict(ENV_IDS.get(DEPRECATED_IDS.get(env_id, env_id), {}))


def register_envs():
    for env_id, kw in ENV_IDS.items():
        if env_id not in gymnasium.registry:
            gymnasium.register(env_id, entry_point="taichi_quad.envs.single:QuadEnv",
                               vector_entry_point="taichi_quad.envs.vector:QuadVecEnv", kwargs=dict(kw))
    for old, new in DEPRECATED_IDS.items():
        if old not in gymnasium.registry:
            gymnasium.register(old, entry_point="taichi_quad.envs.single:deprecated_env",
                               vector_entry_point="taichi_quad.envs.vector:deprecated_vec_env",
                               kwargs=dict(ENV_IDS[new], deprecated_id=old, new_id=new))
            # out of Gymnasium's version lookup (find_highest_version skips version None), so
            # that make("TaichiQuad-v0") does not call v0 out of date; make(old) finds it by id
            gymnasium.registry[old].version = None


register_envs()

__all__ = ["QuadEnv", "QuadVecEnv", "EnvConfig", "RewardConfig", "make_reward", "OBS_LAYOUT", "OBS_NAMES", "OBS_DIM",
           "ACTION_DIM", "obs_index", "action_to_targets", "targets_to_action", "ENV_IDS", "DEPRECATED_IDS",
           "env_kwargs", "start_conditions"]
