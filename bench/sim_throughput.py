"""Simulator throughput: policy steps/s and physics substeps/s versus the number of envs.

Each measured policy step is what an RL loop needs from the simulator: fresh uniformly random
joint targets (NumPy -> device), one 40 ms policy step (4 PD ticks x 10 substeps of 1 ms),
a LiDAR scan of every env, reading the body-contact flags back, and resetting fallen envs
onto a fresh random course (from a CoursePool) in the standing pose.  Timing starts after a
5 s (simulated) warm-up so that the mix of standing, flailing and reset robots is steady.  Also measured: the LiDAR alone for several ray
counts, and, in the same run, gymnasium's BipedalWalker-v3 (Box2D, the engine the paper
modified) stepping one env with random actions.

    python bench/sim_throughput.py [--arch cpu|gpu] [--envs 1 64 512 4096] [--substeps S] [--contacts implicit] [--out FILE]

``--substeps`` sets ``ModelConfig.substeps`` (physics substeps per 10 ms PD tick; default: the
config's), ``--contacts`` its ``contact_integrator``.

Writes JSON (default bench/results/sim_throughput_<arch>.json) and prints a Markdown table.
"""
import time

import numpy as np

import taichi_quad as tq
from taichi_quad.lab.simbench import bench_sim
from taichi_quad.provenance import bench_parser, bench_start, write_json


def bench_lidar(n, rays_list, rng, reps):
    out = []
    for nr in rays_list:
        lc = tq.LidarConfig(n_rays=nr)
        sim = tq.Simulator(n, lidar=lc)
        sim.random_courses(rng)
        q = np.tile(sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.0, x=5.0), (n, 1))
        q[:, 0] += rng.uniform(0, 80, n)  # scatter along the course
        sim.set_state(q)
        sim.scan()
        sim.sync()
        t0 = time.perf_counter()
        for _ in range(reps):
            sim.scan()
        sim.sync()
        dt = (time.perf_counter() - t0) / reps
        out.append(dict(n_envs=n, n_rays=nr, scans_per_s=n / dt, rays_per_s=n * nr / dt))
    return out


def bench_bipedal(seconds):
    try:
        import gymnasium as gym

        env = gym.make("BipedalWalker-v3")
    except Exception as exc:  # Box2D missing
        return dict(error=f"BipedalWalker-v3 unavailable: {exc}")
    env.reset(seed=0)
    env.action_space.seed(0)
    steps = 0
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        steps += 1
        if term or trunc:
            env.reset()
    el = time.perf_counter() - t0
    return dict(n_envs=1, steps=steps, seconds=el, policy_steps_per_s=steps / el)


def main():
    ap = bench_parser(__doc__, "bench/results/sim_throughput_<arch>.json")
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 64, 512, 4096])
    ap.add_argument("--rays", type=int, nargs="+", default=[10, 20, 40, 80])
    ap.add_argument("--lidar-envs", type=int, default=4096)
    ap.add_argument("--seconds", type=float, default=4.0, help="measuring time per env count")
    ap.add_argument("--substeps", type=int, default=None, help="physics substeps per PD tick (default: the config's)")
    ap.add_argument("--contacts", default="explicit", choices=["explicit", "implicit"],
                    help="the contact integrator (ModelConfig.contact_integrator)")
    ap.add_argument("--skip-extras", action="store_true", help="the simulator rows only (no LiDAR, no BipedalWalker)")
    args = ap.parse_args()
    kw = dict(contact_integrator=args.contacts)
    if args.substeps is not None:
        kw["substeps"] = args.substeps
    try:
        cfg = tq.ModelConfig(**kw)
    except ValueError as exc:
        ap.error(f"--substeps / --contacts: {exc}")
    res = bench_start(args)
    rng = np.random.default_rng(0)
    res["config"] = (f"dt {cfg.dt * 1e3:.3g} ms, PD {1 / cfg.pd_dt:.0f} Hz, policy {1 / cfg.step_dt:.0f} Hz "
                     f"({cfg.ticks_per_step * cfg.substeps} substeps/step), {cfg.contact_integrator} contacts, 20 LiDAR rays, float32")
    res["substeps"] = cfg.substeps
    res["contacts"] = cfg.contact_integrator
    res["sim"] = []
    for n in args.envs:
        r = bench_sim(n, args.seconds, rng, cfg=cfg)
        res["sim"].append(r)
        print(f"N={n:6d}: {r['policy_steps_per_s']:10.0f} policy steps/s ({r['substeps_per_s'] / 1e6:.2f} M substeps/s), "
              f"physics only {r['physics_only_policy_steps_per_s']:.0f}, resets/step {r['reset_fraction_per_step']:.4f}",
              flush=True)
    res["lidar"] = [] if args.skip_extras else bench_lidar(args.lidar_envs, args.rays, rng, reps=20)
    for r in res["lidar"]:
        print(f"LiDAR N={r['n_envs']} rays={r['n_rays']}: {r['scans_per_s']:.0f} scans/s, {r['rays_per_s'] / 1e6:.2f} M rays/s",
              flush=True)
    res["bipedal_walker"] = {} if args.skip_extras else bench_bipedal(args.seconds)
    if res["bipedal_walker"]:
        print("BipedalWalker-v3 (Box2D, 1 env):", res["bipedal_walker"])
    out = write_json(args.out.replace("<arch>", args.arch), res)
    print(f"\nwrote {out}\n")
    print(f"Machine: {res['machine']}, arch {args.arch}, commit {res['commit']}")
    print("| N envs | policy steps/s (all in) | M substeps/s | physics only, policy steps/s | resets per env-step |")
    print("|---:|---:|---:|---:|---:|")
    for r in res["sim"]:
        print(f"| {r['n_envs']} | {r['policy_steps_per_s']:,.0f} | {r['substeps_per_s'] / 1e6:.2f} | "
              f"{r['physics_only_policy_steps_per_s']:,.0f} | {r['reset_fraction_per_step']:.4f} |")
    bw = res["bipedal_walker"]
    if "policy_steps_per_s" in bw:
        print(f"| BipedalWalker-v3, Box2D, 1 env | {bw['policy_steps_per_s']:,.0f} | | | |")


if __name__ == "__main__":
    main()
