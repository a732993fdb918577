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
    ap.add_argument("--out", default="figures/gait_table.json")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    args = ap.parse_args(argv)
    for p in args.policies:
        if not Path(p).is_file():
            ap.error(f"policy file {p} does not exist")
    import taichi_quad as tq

    tq.init(args.arch)
    rows = {}
    for p in args.policies:
        b = an.collect(p, args.episodes, args.seed, not args.flat, args.course, label=Path(p).stem)
        g = an.gait_summary(b)
        g.update(success_rate=float(b.success.mean()), fall_rate=float(b.fell.mean()))
        rows[b.label] = g
    out = dict(course=args.course or "each policy's own", episodes=args.episodes, seed=args.seed,
               rough=not args.flat, policies=rows)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(out, indent=1))
    print(f"| policy | success | falls | gaits (episodes) | stride CV (median) | duty per leg (median) | "
          f"max time at a joint limit |")
    print("|---|---|---|---|---|---|---|")
    for name, g in rows.items():
        if not g.get("episodes"):
            print(f"| {name} | {100 * g['success_rate']:.0f} % | {100 * g['fall_rate']:.0f} % | (episodes too short) | | | |")
            continue
        lim = np.array(g["at_limit_fraction"])
        worst = int(lim.argmax())
        gaits = ", ".join(f"{k} {v}" for k, v in sorted(g["gait_names"].items(), key=lambda kv: -kv[1]))
        print(f"| {name} | {100 * g['success_rate']:.0f} % | {100 * g['fall_rate']:.0f} % | {gaits} | "
              f"{g['stride_cv_median']:.2f} | {', '.join(f'{d:.2f}' for d in g['duty_median'])} | "
              f"{100 * lim[worst]:.0f} % ({JOINT_NAMES[worst]}) |")
    print(f"\nwrote {args.out}")


if __name__ == "__main__":
    main()
