"""taichi_quad: a batched 2-D quadruped simulator in Taichi (CPU and GPU).

Quick start::

    import taichi_quad as tq
    tq.init(arch="cpu")                     # once, in your entry point
    sim = tq.Simulator(n_envs=64)
    sim.random_courses(np.random.default_rng(0))
    sim.set_state(np.tile(sim.model.stance_q(0.4, -0.8), (64, 1)))
    sim.step(targets)                       # one 40 ms policy step (4 PD ticks)

Modules: ``config`` (ModelConfig, LidarConfig, coordinates), ``model`` (static model, NumPy
kinematics), ``dynamics`` (the physics stages), ``sim`` (Simulator), ``diff``
(DiffSimulator: gradients of rollouts), ``lidar``, ``terrain`` / ``courses`` /
``terrain_field`` (terrain description, random courses, device field), ``envs`` (Gymnasium),
``rl`` (PPO), ``analysis``.  docs/physics.md describes the physics and the terrain API.
"""
from .config import (JOINT_NAMES, N_JOINTS, N_LEGS, N_Q, Q_NAMES, LidarConfig, ModelConfig)
from .model import Model
from .runtime import init
from .courses import COURSES, CourseConfig, CoursePool, course_config, generate_courses
from .terrain import Box, Flat, Gap, Heightfield, Terrain, TerrainBatch, sdf_numpy

from . import envs  # noqa: E402,F401  (importing registers the Gymnasium ids)
from .envs import OBS_LAYOUT, OBS_NAMES, EnvConfig, QuadEnv, QuadVecEnv, RewardConfig  # noqa: E402

__version__ = "0.1.0"


def __getattr__(name):
    # the simulator needs an initialised Taichi runtime only when it is used
    if name == "Simulator":
        from .sim import Simulator

        return Simulator
    if name == "DiffSimulator":
        from .diff import DiffSimulator

        return DiffSimulator
    raise AttributeError(name)


__all__ = [
    "init", "ModelConfig", "LidarConfig", "Model", "Simulator", "DiffSimulator", "Terrain", "TerrainBatch", "CourseConfig", "CoursePool", "COURSES", "course_config",
    "Box", "Gap", "Flat", "Heightfield", "generate_courses", "sdf_numpy", "JOINT_NAMES", "Q_NAMES",
    "N_JOINTS", "N_LEGS", "N_Q", "QuadEnv", "QuadVecEnv", "EnvConfig", "RewardConfig", "OBS_LAYOUT", "OBS_NAMES",
]
