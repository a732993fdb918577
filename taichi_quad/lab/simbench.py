"""The simulator's throughput loop, shared by ``bench/sim_throughput.py`` and ``bench/contacts_cost.py``."""
import time

import numpy as np

import taichi_quad as tq
from taichi_quad.config import N_JOINTS


def bench_sim(n, seconds, rng, lidar=None, cfg=None, course=None) -> dict:
    """The all-in policy step of ``n`` envs for ``seconds`` (random targets, a LiDAR scan, the
    fallen envs reset onto fresh courses) after a 5 s simulated warm-up, then the physics step
    alone in the same state mix: policy steps/s both ways, substeps/s, resets per step and the
    first step's time (compile included)."""
    lidar = tq.LidarConfig() if lidar is None else lidar
    cfg = tq.ModelConfig() if cfg is None else cfg
    course = tq.CourseConfig() if course is None else course
    sim = tq.Simulator(n, cfg, lidar=lidar, terrain_samples=course.n_samples)
    pool = tq.CoursePool(rng, cfg=course, size=256)
    sim.random_courses(pool)
    stance = sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.0, x=5.0)
    sim.set_state(np.tile(stance, (n, 1)))
    lo, hi = np.array(cfg.joint_lower), np.array(cfg.joint_upper)
    resets = 0

    def one_step():
        nonlocal resets
        sim.step(rng.uniform(lo, hi, (n, N_JOINTS)))
        sim.lidar()
        fallen = np.nonzero(sim.body_contacts)[0]
        if len(fallen):
            resets += len(fallen)
            sim.random_courses(pool, env_ids=fallen)
            sim.set_state(np.tile(stance, (len(fallen), 1)), env_ids=fallen)

    t0 = time.perf_counter()
    one_step()  # compile
    compile_s = time.perf_counter() - t0
    # warm up to a steady mix of standing, flailing and freshly reset robots (5 s simulated)
    for _ in range(125):
        one_step()
    resets = 0
    steps = 0
    t0 = time.perf_counter()
    while True:
        one_step()
        steps += 1
        el = time.perf_counter() - t0
        if el > seconds and steps >= 5:
            break
    # physics alone, same state distribution (no LiDAR, no resets, no host work)
    k = max(3, steps // 2)
    t1 = time.perf_counter()
    for _ in range(k):
        sim.step()
    sim.sync()
    phys = (time.perf_counter() - t1) / k
    sub = cfg.ticks_per_step * cfg.substeps
    return dict(
        n_envs=n, steps=steps, seconds=el, policy_steps_per_s=n * steps / el,
        substeps_per_s=n * steps * sub / el, physics_only_policy_steps_per_s=n / phys,
        reset_fraction_per_step=resets / (n * steps), compile_s=compile_s,
    )
