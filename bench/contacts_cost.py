"""What the contacts that cannot miss cost: the simulator's all-in policy steps/s (the
``bench/sim_throughput.py`` loop) with the legs' segment contacts, the body-outline test and
the LiDAR's safe steps on, against all three off (the point contacts and the march from
before), side by side in alternating rounds, on the default and the challenging course.

    python bench/contacts_cost.py [--envs 512 4096] [--rounds 3] [--out FILE]

Writes JSON (default bench/results/contacts_cost.json) and prints a Markdown table.
"""
import numpy as np

import taichi_quad as tq
from taichi_quad.lab.simbench import bench_sim
from taichi_quad.provenance import bench_parser, bench_start, write_json

VARIANTS = {
    "off (before)": (dict(segment_contacts=False, body_outline=False), dict(safe_steps=False)),
    "on": (dict(segment_contacts=True, body_outline=True), dict(safe_steps=True)),
}


def main():
    ap = bench_parser(__doc__, "bench/results/contacts_cost.json")
    ap.add_argument("--envs", type=int, nargs="+", default=[512, 4096])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=4.0)
    args = ap.parse_args()
    res = bench_start(args)
    rows = []
    for course_name in ("default", "challenging"):
        course = tq.course_config(course_name)
        for n in args.envs:
            for rnd in range(args.rounds):
                for name, (mkw, lkw) in VARIANTS.items():
                    r = bench_sim(n, args.seconds, np.random.default_rng(rnd), lidar=tq.LidarConfig(**lkw),
                                  cfg=tq.ModelConfig(**mkw), course=course)
                    r.update(course=course_name, variant=name, round=rnd)
                    rows.append(r)
                    print(f"{course_name:12s} N={n:5d} round {rnd} {name:13s}: {r['policy_steps_per_s']:8.0f} steps/s "
                          f"(physics only {r['physics_only_policy_steps_per_s']:.0f})", flush=True)
    res["rows"] = rows
    table = ["| course | N envs | off (before): steps/s | on: steps/s | on / off | physics only on / off |",
             "|---|---|---|---|---|---|"]
    for course_name in ("default", "challenging"):
        for n in args.envs:
            sel = [r for r in rows if r["course"] == course_name and r["n_envs"] == n]
            med = {v: float(np.median([r["policy_steps_per_s"] for r in sel if r["variant"] == v])) for v in VARIANTS}
            phy = {v: float(np.median([r["physics_only_policy_steps_per_s"] for r in sel if r["variant"] == v]))
                   for v in VARIANTS}
            table.append(f"| {course_name} | {n} | {med['off (before)']:.0f} | {med['on']:.0f} | "
                         f"{med['on'] / med['off (before)']:.3f} | {phy['on'] / phy['off (before)']:.3f} |")
    res["table"] = table
    out = write_json(args.out, res)
    print(f"\nwrote {out}\nMachine: {res['machine']}, commit {res['commit']}, medians of {args.rounds} rounds\n")
    print("\n".join(table))


if __name__ == "__main__":
    main()
