"""Sets of training runs compared at one iteration on the validation courses, paired by seed:
each run's ``iter_<K>.pt`` on 500 rough + 500 flat validation courses (seed base 2**20 + 1000,
never the test courses), deterministic policy, the worse terrain's success per seed, and each
set's difference from the first, paired by seed (mean +- 95 % t).

    python experiments/validate_iteration.py A_WORK B_WORK [--seeds 0 1 2 3 4 5] [--iteration 300] \
        [--env-kw TEXT] [--out FILE]

Each WORK is a folder of seed<S>/checkpoints/ (``rl/ppo.py --out-dir WORK --run-name seed<S>``,
or experiments/time_to_success.py's --work). experiments/compare_runs.py compares the selection scores the
runs logged (128 + 128 courses, every 50 iterations); this costs an evaluation per run but its
500 + 500 courses halve the course sample's noise.

``--env-kw TEXT`` evaluates every run in the env that TEXT describes instead of its own
``env_kw`` ("" = the default env): e.g. runs trained with ``--env-kw model.substeps=6``
evaluated at the default 10 substeps. Runs trained with ``--train-env-kw`` need no such flag:
they are evaluated in their ``env_kw``'s env anyway.
"""
import dataclasses
import sys
import time
from pathlib import Path

from taichi_quad.lab import time_to_success as tts

from taichi_quad.provenance import bench_parser, bench_start, write_json
from taichi_quad.stats import t_interval


def main(argv=None):
    ap = bench_parser(__doc__, "")
    ap.add_argument("works", nargs="+", help="run folders (seed<S>/checkpoints/); the first is the reference")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4, 5])
    ap.add_argument("--iteration", type=int, default=300)
    ap.add_argument("--episodes", type=int, default=500, help="validation courses per terrain")
    ap.add_argument("--env-kw", default=None, help="evaluate in this env_kw's env instead of each run's own")
    args = ap.parse_args(argv)
    if args.episodes < 1 or args.iteration < 1:
        ap.error("--episodes and --iteration must be >= 1")
    paths = {(w, s): Path(w) / f"seed{s}" / "checkpoints" / f"iter_{args.iteration:05d}.pt"
             for w in args.works for s in args.seeds}
    missing = [str(p) for p in paths.values() if not p.is_file()]
    if missing:
        ap.error(f"no checkpoint at {', '.join(missing)}")
    head = bench_start(args)
    from taichi_quad.rl.evaluate import load_policy

    out = dict(head, argv=" ".join(sys.argv[1:] if argv is None else argv), iteration=args.iteration,
               episodes=args.episodes, env_kw=args.env_kw, runs={})
    for w in args.works:
        rows = out["runs"][w] = {}
        for s in args.seeds:
            cfg, model, norm = load_policy(paths[w, s])
            if args.env_kw is not None:
                cfg = dataclasses.replace(cfg, env_kw=args.env_kw)
            t0 = time.perf_counter()
            r = tts.evaluate_model(cfg, model, norm, args.episodes)
            r["worse_success"] = min(r["rough_success_rate"], r["flat_success_rate"])
            rows[str(s)] = r
            print(f"{w} seed {s}: rough {100 * r['rough_success_rate']:.1f} % / flat {100 * r['flat_success_rate']:.1f} %"
                  f" success, falls {100 * r['rough_fall_rate']:.1f} / {100 * r['flat_fall_rate']:.1f} % "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
    ref = args.works[0]
    out["difference_from_first"] = {}
    for w in args.works[1:]:
        d = [100 * (out["runs"][w][str(s)]["worse_success"] - out["runs"][ref][str(s)]["worse_success"])
             for s in args.seeds]
        m, h, n = t_interval(d)
        out["difference_from_first"][w] = dict(per_seed=d, mean=m, ci95_half=h, n=n)
        hw = f"{h:.1f}" if h is not None else "n/a"
        print(f"{w} - {ref}: {m:+.1f} +- {hw} points (95 % t, {n} seeds; by seed "
              f"{', '.join(f'{x:+.1f}' for x in d)})")
    if args.out:
        write_json(args.out, out)
        print("wrote", args.out)


if __name__ == "__main__":
    main()
