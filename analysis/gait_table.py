"""The gait statistics of policies over many episodes: the named gait (how many episodes got
each name), the median stride-period CV, the median duty factor per leg, and per joint the
fraction of time within 0.05 rad of one of its limits (after the first 1.5 s of each episode).

    python analysis/gait_table.py policies/drs.pt policies/static.pt --course default --episodes 100

Writes JSON (``--out``, default figures/gait_table.json) and prints a Markdown table.
Validation course seeds by default (never the test set).
"""
import argparse
import json
from pathlib import Path

import numpy as np

from taichi_quad.analysis import anticipation as an
from taichi_quad.config import JOINT_NAMES


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--course", default="", help="course preset (default: each policy's own)")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--seed", type=int, default=2**20 + 6000)
    ap.add_argument("--flat", action="store_true")
    ap.add_argument("--labels", nargs="*", default=None, help="a name per policy (default: the file names)")
    ap.add_argument("--out", default="figures/gait_table.json")
    ap.add_argument("--md", default=None, help="also write the Markdown table to this file")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    args = ap.parse_args(argv)
    for p in args.policies:
        if not Path(p).is_file():
            ap.error(f"policy file {p} does not exist")
    labels = args.labels or [Path(p).stem for p in args.policies]
    if len(labels) != len(args.policies) or len(set(labels)) != len(labels):
        ap.error("--labels: one distinct name per policy")
    import taichi_quad as tq

    tq.init(args.arch)
    rows = {}
    for p, lab in zip(args.policies, labels):
        b = an.collect(p, args.episodes, args.seed, not args.flat, args.course, label=lab)
        g = an.gait_summary(b)
        g.update(success_rate=float(b.success.mean()), fall_rate=float(b.fell.mean()))
        rows[b.label] = g
    out = dict(course=args.course or "each policy's own", episodes=args.episodes, seed=args.seed,
               rough=not args.flat, policies=rows)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    md = ["| policy | success | falls | gaits (episodes) | stride CV (median) | duty per leg (median) | "
          "max time at a joint limit | joints <= 25 % at a limit |", "|---|---|---|---|---|---|---|---|"]
    for name, g in rows.items():
        if not g.get("episodes"):
            md.append(f"| {name} | {100 * g['success_rate']:.0f} % | {100 * g['fall_rate']:.0f} % | (episodes too short) "
                      f"| | | | |")
            continue
        lim = np.array(g["at_limit_fraction"])
        worst = int(lim.argmax())
        gaits = ", ".join(f"{k} {v}" for k, v in sorted(g["gait_names"].items(), key=lambda kv: -kv[1]))
        md.append(f"| {name} | {100 * g['success_rate']:.0f} % | {100 * g['fall_rate']:.0f} % | {gaits} | "
                  f"{g['stride_cv_median']:.2f} | {', '.join(f'{d:.2f}' for d in g['duty_median'])} | "
                  f"{100 * lim[worst]:.0f} % ({JOINT_NAMES[worst]}) | {int((lim <= 0.25).sum())} of {lim.size} |")
    print("\n".join(md))
    if args.md:
        Path(args.md).write_text("\n".join(md) + "\n")
    print(f"\nwrote {args.out}" + (f" and {args.md}" if args.md else ""))


if __name__ == "__main__":
    main()
