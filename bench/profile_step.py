"""Where an all-in policy step goes: the loop of bench/sim_throughput.py split into its parts,
each followed by a sync so that its time is its own (the syncs cost a little extra in all).

  targets_gen    NumPy random joint targets
  set_targets    NumPy -> device
  physics        sim.step(): 4 PD ticks x 10 substeps, fused kernel
  lidar          sim.scan(): 20 rays per env into a device array
  lidar_read     that array device -> NumPy (the env's sim.lidar() casts into NumPy directly)
  contacts_read  body-contact flags device -> NumPy
  resets         fresh courses (CoursePool) and the standing pose for fallen envs
  read_outputs   the env's per-step readback (q, qd, contacts, torques, accelerations)

    python bench/profile_step.py [--envs 512 4096] [--steps 60] [--out bench/results/profile_step.json]
"""
import time

import numpy as np

import taichi_quad as tq
from taichi_quad.config import N_JOINTS
from taichi_quad.provenance import bench_parser, bench_start, write_json

PARTS = ("targets_gen", "set_targets", "physics", "lidar", "lidar_read", "contacts_read", "resets", "read_outputs")


def profile(n, steps, rng):
    cfg = tq.ModelConfig()
    sim = tq.Simulator(n, cfg)
    pool = tq.CoursePool(rng, size=256)
    sim.random_courses(pool)
    stance = sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.0, x=5.0)
    sim.set_state(np.tile(stance, (n, 1)))
    lo, hi = np.array(cfg.joint_lower), np.array(cfg.joint_upper)
    T = dict.fromkeys(PARTS, 0.0)
    resets = 0

    def one(timed):
        nonlocal resets
        t = [time.perf_counter()]
        tg = rng.uniform(lo, hi, (n, N_JOINTS))
        t.append(time.perf_counter())
        sim.set_targets(tg)
        sim.sync()
        t.append(time.perf_counter())
        sim.step()
        sim.sync()
        t.append(time.perf_counter())
        sim.scan()
        sim.sync()
        t.append(time.perf_counter())
        sim._scan.to_numpy()
        t.append(time.perf_counter())
        fallen = np.nonzero(sim.body_contacts)[0]
        t.append(time.perf_counter())
        if len(fallen):
            sim.random_courses(pool, env_ids=fallen)
            sim.set_state(np.tile(stance, (len(fallen), 1)), env_ids=fallen)
        sim.sync()
        t.append(time.perf_counter())
        sim.read_outputs()
        t.append(time.perf_counter())
        if timed:
            resets += len(fallen)
            for k, a, b in zip(PARTS, t[:-1], t[1:]):
                T[k] += b - a

    for _ in range(126):  # compile, then 5 s simulated to a steady mix of standing, flailing, reset robots
        one(False)
    for _ in range(steps):
        one(True)
    total = sum(T.values())
    return dict(n_envs=n, steps=steps, ms_per_step=1e3 * total / steps, policy_steps_per_s=n * steps / total,
                reset_fraction_per_step=resets / (n * steps),
                parts={k: dict(ms=1e3 * v / steps, percent=100 * v / total) for k, v in T.items()})


def main():
    ap = bench_parser(__doc__, "bench/results/profile_step.json")
    ap.add_argument("--envs", type=int, nargs="+", default=[512, 4096])
    ap.add_argument("--steps", type=int, default=60)
    args = ap.parse_args()
    res = bench_start(args)
    rng = np.random.default_rng(0)
    res["rows"] = []
    for n in args.envs:
        r = profile(n, max(5, args.steps if n <= 1024 else args.steps // 4), rng)
        res["rows"].append(r)
        print(f"N={n}: {r['ms_per_step']:.2f} ms per step = {r['policy_steps_per_s']:,.0f} policy steps/s")
        for k, v in r["parts"].items():
            print(f"   {k:14s} {v['ms']:8.3f} ms  {v['percent']:5.1f} %")
    write_json(args.out, res)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
