"""Evaluate several training seeds' checkpoints on one course: per checkpoint the success and
fall rates on ``--episodes`` rough + ``--episodes`` flat courses, each with its 95 % Wilson
interval over those courses, then the mean and the 95 % t interval over the checkpoints (the
seeds), as the sweep's summary does; likewise the gait of each checkpoint's episodes (its
``rough_gait`` and ``flat_gait``) and, over the checkpoints, the sweep's gait summary
(``gait``: stride CV, duty factor, speed, Froude number, cost of transport, time at a joint
limit, the dominant gait).  The output JSON carries its provenance (commit, machine, date,
command).

    python experiments/evaluate_seeds.py A.pt B.pt C.pt --course challenging --episodes 500 \\
        --out experiments/challenging/easy_drs_on_hard.json

Test courses (seed base 2**20) by default; ``--seed-base 1049576`` (2**20 + 1000) gives the
validation courses on which to choose checkpoints.
"""
import argparse
from pathlib import Path

import shlex
import sys

from taichi_quad.provenance import write_json
from taichi_quad.rl.evaluate import (EVAL_SEED_BASE, eval_env_config, evaluation_course, flat_rates, load_policy,
                                     policy_course, run_terrains)
from taichi_quad.stats import t_interval, wilson
from taichi_quad.sweep import gait_summary


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoints", nargs="+")
    ap.add_argument("--course", default="", help="course preset (default: each checkpoint's own)")
    ap.add_argument("--course-kw", default="", help="CourseConfig keys on top of the course, e.g. 'gap_width=7,9'")
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--seed-base", type=int, default=EVAL_SEED_BASE)
    ap.add_argument("--label", default="")
    ap.add_argument("--out", default="")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    args = ap.parse_args(argv)
    for c in args.checkpoints:
        if not Path(c).is_file():
            ap.error(f"checkpoint {c} does not exist")
    try:
        evaluation_course(args.course, args.course_kw)  # a clear error before anything compiles
    except ValueError as exc:
        ap.error(str(exc))
    import taichi_quad as tq

    tq.init(args.arch)
    per = []
    envs = {}  # checkpoints with the same evaluation env share it (built, and compiled, once)
    for c in args.checkpoints:
        cfg, model, norm = load_policy(c)
        course = policy_course(cfg, args.course, args.course_kw)
        row = dict(checkpoint=str(c), seed=cfg.seed, course=args.course or cfg.course_name, course_kw=args.course_kw)
        key = repr(eval_env_config(cfg, True, course))
        res = run_terrains(cfg, model, norm, args.episodes, args.seed_base, course=course,
                           envs=envs.setdefault(key, {}))
        row.update(flat_rates(res, ("success_rate", "fall_rate", "mean_speed", "failures")))
        row.update({f"{t}_gait": res[t]["gait"] for t in ("rough", "flat") if res[t].get("gait")})
        for terrain in ("rough", "flat"):
            n = int(res[terrain]["episodes"])
            for k in ("success_rate", "fall_rate"):
                row[f"{terrain}_{k}_wilson95"] = wilson(round(row[f"{terrain}_{k}"] * n), n)
        per.append(row)
        print(f"{c}: rough {100 * row['rough_success_rate']:.1f} % (falls {100 * row['rough_fall_rate']:.1f} %), "
              f"flat {100 * row['flat_success_rate']:.1f} % (falls {100 * row['flat_fall_rate']:.1f} %)", flush=True)
    agg = {}
    for key in ("rough_success_rate", "rough_fall_rate", "flat_success_rate", "flat_fall_rate"):
        m, h, n = t_interval([r[key] for r in per])
        agg[key] = dict(mean=m, ci95_half=h, n=n)
    out = dict(label=args.label, course=args.course or "each checkpoint's own", episodes=args.episodes,
               seed_base=args.seed_base, checkpoints=per, summary=agg,
               gait=gait_summary({i: {t: r[f"{t}_gait"] for t in ("rough", "flat") if f"{t}_gait" in r}
                                  for i, r in enumerate(per)}),
               command=shlex.join(["python", "experiments/evaluate_seeds.py", *(sys.argv[1:] if argv is None else argv)]))
    print("; ".join(f"{k} {100 * v['mean']:.1f}" + (f" +- {100 * v['ci95_half']:.1f}" if v["ci95_half"] is not None else "")
                    + " %" for k, v in agg.items()))
    if args.out:
        Path(args.out).parent.mkdir(parents=True, exist_ok=True)
        write_json(args.out, out)  # with its commit, machine and date
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
