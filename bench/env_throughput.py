"""Throughput through the Gymnasium API versus the raw simulator, side by side in one run.

  raw: sim.step(random targets) + sim.lidar()  -- the simulation an env step needs
  env: QuadVecEnv.step(random actions)         -- the same plus observations, rewards,
       termination, SAME_STEP resets onto fresh courses, info dicts
Also: frames/s of the rgb_array renderer at 600x400.

    python bench/env_throughput.py [--envs 512] [--seconds 5] [--out bench/results/env_throughput.json]
"""
import json
import time

import numpy as np

import taichi_quad as tq
from taichi_quad.config import N_JOINTS
from taichi_quad.provenance import bench_parser, bench_start, write_json


def timed(fn, seconds):
    fn()
    n = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds or n < 5:
        fn()
        n += 1
    return n, time.perf_counter() - t0


def main():
    ap = bench_parser(__doc__, "bench/results/env_throughput.json")
    ap.add_argument("--envs", type=int, default=512)
    ap.add_argument("--seconds", type=float, default=5.0)
    args = ap.parse_args()
    res = bench_start(args)
    n = args.envs
    rng = np.random.default_rng(0)
    env = tq.QuadVecEnv(num_envs=n, autoreset_mode="same_step")
    env.reset(seed=0)
    for _ in range(125):  # 5 s simulated warm-up to a steady mix of episodes
        env.step(rng.uniform(-1, 1, (n, N_JOINTS)).astype(np.float32))
    res["n_envs"] = n
    sim = env.sim  # same simulator, same states
    lo, hi = env.joint_lo, env.joint_hi

    def raw():
        sim.step(rng.uniform(lo, hi, (n, N_JOINTS)))
        sim.lidar()

    def api():
        env.step(rng.uniform(-1, 1, (n, N_JOINTS)).astype(np.float32))

    rows = {}
    for _ in range(2):  # interleave to share the machine's noise
        for name, fn in (("raw", raw), ("env", api)):
            k, el = timed(fn, args.seconds / 2)
            rows.setdefault(name, []).append(n * k / el)
    res["raw_steps_per_s"] = float(np.mean(rows["raw"]))
    res["env_steps_per_s"] = float(np.mean(rows["env"]))
    res["env_overhead"] = res["raw_steps_per_s"] / res["env_steps_per_s"] - 1
    r1 = tq.QuadVecEnv(num_envs=1, render_mode="rgb_array")
    r1.reset(seed=0)
    r1.step(np.zeros((1, N_JOINTS), np.float32))
    k, el = timed(r1.frame, 2.0)
    res["render_fps_600x400"] = k / el
    write_json(args.out, res)
    print(json.dumps(res, indent=1))
    print(f"\n| N | raw sim steps/s | env API steps/s | env overhead | render fps 600x400 |\n|---:|---:|---:|---:|---:|\n"
          f"| {n} | {res['raw_steps_per_s']:,.0f} | {res['env_steps_per_s']:,.0f} | {100 * res['env_overhead']:.0f} % | "
          f"{res['render_fps_600x400']:.0f} |")


if __name__ == "__main__":
    main()
