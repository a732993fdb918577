"""Contact integrators side by side in one process: the simulator's throughput loop
(``taichi_quad.lab.simbench.bench_sim``: all-in policy steps and physics only, the mix of
standing, flailing and reset robots of ``bench/sim_throughput.py``) for each arm, the arms
alternating over rounds so that drift on a shared machine falls on all of them.

    python bench/contacts_ab.py [--arms explicit:10 implicit:2:0.5 implicit:2:1] [--envs 512 4096] [--rounds 3]

An arm is ``integrator:substeps[:theta]`` (``ModelConfig.contact_integrator``, ``substeps``,
``contact_theta``); the first is the baseline of the ratios.  Writes JSON (default
bench/results/contacts_ab.json) and prints a Markdown table of medians over rounds and their
ratios to the baseline.  What each arm keeps of the physics is ``bench/stable_step.py``'s.
"""
import statistics

import numpy as np

import taichi_quad as tq
from taichi_quad.lab.simbench import bench_sim
from taichi_quad.provenance import bench_parser, bench_start, write_json


def arm_config(spec: str) -> tq.ModelConfig:
    parts = spec.split(":")
    if len(parts) not in (2, 3):
        raise ValueError(f"arm {spec!r}: expected integrator:substeps[:theta]")
    kw = dict(contact_integrator=parts[0], substeps=int(parts[1]))
    if len(parts) == 3:
        kw["contact_theta"] = float(parts[2])
    return tq.ModelConfig(**kw)


def main():
    ap = bench_parser(__doc__, "bench/results/contacts_ab.json")
    ap.add_argument("--arms", nargs="+", default=["explicit:10", "implicit:2:0.5", "implicit:2:1"])
    ap.add_argument("--envs", type=int, nargs="+", default=[512, 4096])
    ap.add_argument("--seconds", type=float, default=3.0, help="measuring time per arm, env count and round")
    ap.add_argument("--rounds", type=int, default=3)
    args = ap.parse_args()
    try:
        cfgs = {a: arm_config(a) for a in args.arms}
    except ValueError as exc:
        ap.error(str(exc))
    res = bench_start(args)
    res.update(arms=args.arms, rounds=args.rounds, seconds=args.seconds, runs=[])
    for rnd in range(args.rounds):
        for n in args.envs:
            for a, cfg in cfgs.items():
                r = bench_sim(n, args.seconds, np.random.default_rng(n), cfg=cfg)
                r.update(arm=a, round=rnd)
                res["runs"].append(r)
                print(f"round {rnd} N={n} {a}: all in {r['policy_steps_per_s']:.0f}, physics only "
                      f"{r['physics_only_policy_steps_per_s']:.0f} policy steps/s", flush=True)
    med = {}
    for n in args.envs:
        for a in args.arms:
            rows = [r for r in res["runs"] if r["arm"] == a and r["n_envs"] == n]
            med[f"{a}@{n}"] = {k: statistics.median(r[k] for r in rows)
                               for k in ("policy_steps_per_s", "physics_only_policy_steps_per_s")}
    res["median"] = med
    out = write_json(args.out, res)
    print(f"\nwrote {out}; machine {res['machine']}, commit {res['commit']}\n")
    print("| arm | N envs | all in, policy steps/s | ratio | physics only, policy steps/s | ratio |")
    print("|---|---:|---:|---:|---:|---:|")
    base = args.arms[0]
    for n in args.envs:
        b = med[f"{base}@{n}"]
        for a in args.arms:
            m = med[f"{a}@{n}"]
            print(f"| {a} | {n} | {m['policy_steps_per_s']:,.0f} | {m['policy_steps_per_s'] / b['policy_steps_per_s']:.2f} | "
                  f"{m['physics_only_policy_steps_per_s']:,.0f} | "
                  f"{m['physics_only_policy_steps_per_s'] / b['physics_only_policy_steps_per_s']:.2f} |")


if __name__ == "__main__":
    main()
