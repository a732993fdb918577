"""Would choosing a run's checkpoint on courses of its own steady the policy a user gets?

For each seed of a experiments/time_to_success.py run folder: every ``--every``-th checkpoint is
evaluated (deterministic policy) on ``--select-episodes`` rough + as many flat **selection**
courses (seeds 2**21 and 2**21 + 1: disjoint from training, from the validation courses the goals
are measured on, 2**20 + 1000, and from the test courses, 2**20). At each ``--at`` time the
checkpoint with the best selection score among those written by then (the worse of rough and
flat success; a tie goes to the newer) is evaluated on 500 + 500 validation courses, against the
time-to-policy goals, as time_to_success.py evaluates the newest checkpoint.

    python experiments/checkpoint_selection.py --work runs/time_to_success --seeds 0 1 2

This is offline: the training runs did not spend time on the selection evaluations. The output
says what one selection evaluation cost here (``select_s``), so that its share of a training
run's wall clock can be judged.

With ``--validate-all`` every selection-evaluated checkpoint is also evaluated on the validation
courses; ``--replay`` then compares selection rules on that output without evaluating anything:
at each time, the newest of those checkpoints against the best on the selection courses, with
each selection evaluation charged ``--overhead-s`` seconds of the training's wall clock (a run
that selects while it trains reaches each checkpoint that much later per evaluation before it):

    python experiments/checkpoint_selection.py --replay bench/results/checkpoint_selection_h128.json --overhead-s 5.2
"""
import argparse
import json
import sys
import time
from pathlib import Path

from taichi_quad.lab import time_to_success as tts

from taichi_quad.rl.selection import SELECTION_SEED_BASE as SELECTION, score  # what training uses


def pick(evaluated, seconds: float):
    """The best-scoring of the ``evaluated`` checkpoints [(iteration, wall_s, steps, path, row)]
    written by ``seconds``; a tie goes to the newer one. None if none was written by then."""
    done = [e for e in evaluated if e[1] <= seconds]
    if not done:
        return None
    return max(reversed(done), key=lambda e: score(e[4]))


def replay(path: Path, overhead_s: float, at_minutes):
    """Rules compared on a ``--validate-all`` output (see the module doc); prints a table, returns its rows."""
    res = json.loads(Path(path).read_text())
    out = []
    for mins in at_minutes:
        goal = tts.GOALS.get(mins)
        for rule in ("newest", "best"):
            picks, worse, met = {}, [], 0
            for seed, per in res["seeds"].items():
                if "validation_all" not in per:
                    raise SystemExit(f"{path}: seed {seed} has no validation_all (run with --validate-all)")
                val = {v["iteration"]: v for v in per["validation_all"]}
                charge = 0.0 if rule == "newest" else overhead_s
                done = [(e["iteration"], e["wall_s"] + charge * (k + 1), None, None, e)
                        for k, e in enumerate(per["selection"])]
                done = [e for e in done if e[1] <= 60 * mins]
                if not done:
                    continue
                it = done[-1][0] if rule == "newest" else pick(done, 60 * mins)[0]
                v = val[it]
                picks[seed] = it
                worse.append(score(v))
                met += bool(goal and tts.meets(v, goal))
            row = dict(minutes=mins, rule=rule, overhead_s=0.0 if rule == "newest" else overhead_s, seeds=len(worse),
                       met=met, median=sorted(worse)[len(worse) // 2] if worse else None,
                       worst=min(worse) if worse else None, mean=sum(worse) / len(worse) if worse else None, picks=picks)
            out.append(row)
            print(f"{mins:g} min, {rule:6s}: goal met on {met} of {len(worse)} seeds; worse terrain's success: worst "
                  f"{100 * row['worst']:.1f} %, mean {100 * row['mean']:.1f} %; iterations {picks}")
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--replay", default="", help="a --validate-all output JSON: compare rules on it, evaluate nothing")
    ap.add_argument("--overhead-s", type=float, default=0.0, help="with --replay: seconds per selection evaluation")
    ap.add_argument("--work", help="a experiments/time_to_success.py --work folder (seed<S>/ runs)")
    ap.add_argument("--seeds", type=int, nargs="+")
    ap.add_argument("--every", type=int, default=2, help="evaluate every k-th checkpoint for the selection")
    ap.add_argument("--select-episodes", type=int, default=128, help="selection courses per terrain")
    ap.add_argument("--episodes", type=int, default=500, help="validation courses per terrain for the pick")
    ap.add_argument("--at", type=float, nargs="+", default=[2.5, 5.0], help="minutes")
    ap.add_argument("--validate-all", action="store_true",
                    help="also evaluate every selection-evaluated checkpoint on the validation courses (to compare "
                         "selection rules offline: validation_all in the output)")
    ap.add_argument("--out", default="", help="result JSON (default: print only)")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    args = ap.parse_args(argv)
    if args.replay:
        if args.overhead_s < 0:
            ap.error("--overhead-s must be >= 0")
        replay(Path(args.replay), args.overhead_s, args.at)
        return
    if not args.work or not args.seeds:
        ap.error("--work and --seeds are required (or --replay)")
    if args.every < 1 or args.select_episodes < 1 or args.episodes < 1:
        ap.error("--every, --select-episodes and --episodes must be >= 1")
    import taichi_quad as tq
    from taichi_quad.provenance import provenance

    tq.init(args.arch)
    out = dict(provenance(), argv=" ".join(sys.argv[1:] if argv is None else argv), selection_seed_base=SELECTION,
               validation_seed_base=tts.VALIDATION, goals={str(k): v for k, v in tts.GOALS.items()}, seeds={})
    select_s = []
    for seed in args.seeds:
        ckpts = tts.checkpoints(Path(args.work) / f"seed{seed}")
        if not ckpts:
            ap.error(f"seed {seed}: no checkpoints in {args.work}/seed{seed}")
        evaluated, validation_all = [], []
        for it, wall, steps, p in ckpts[args.every - 1::args.every]:
            t0 = time.time()
            row = tts.evaluate(p, args.select_episodes, seed_base=SELECTION)
            select_s.append(time.time() - t0)
            evaluated.append((it, wall, steps, p, row))
            msg = (f"seed {seed}: iter {it} ({wall:.0f} s): selection {100 * row['rough_success_rate']:.1f} / "
                   f"{100 * row['flat_success_rate']:.1f} % ({select_s[-1]:.1f} s)")
            if args.validate_all:
                v = tts.evaluate(p, args.episodes)
                validation_all.append(dict(iteration=it, wall_s=wall, **v))
                msg += f"; validation {100 * v['rough_success_rate']:.1f} / {100 * v['flat_success_rate']:.1f} %"
            print(msg, flush=True)
        per = dict(selection=[dict(iteration=e[0], wall_s=e[1], **e[4]) for e in evaluated], at={})
        if args.validate_all:
            per["validation_all"] = validation_all
        for mins in args.at:
            e = pick(evaluated, 60 * mins)
            if e is None:
                continue
            row = dict(iteration=e[0], wall_s=e[1], global_step=e[2], selection_score=score(e[4]),
                       **tts.evaluate(e[3], args.episodes))
            row["met"] = tts.meets(row, tts.GOALS[mins]) if mins in tts.GOALS else None
            per["at"][str(mins)] = row
            print(f"seed {seed}: at {mins:g} min picked iter {e[0]}: validation {100 * row['rough_success_rate']:.1f} / "
                  f"{100 * row['flat_success_rate']:.1f} %, falls {100 * row['rough_fall_rate']:.1f} / "
                  f"{100 * row['flat_fall_rate']:.1f} %; goal met: {row['met']}", flush=True)
        out["seeds"][str(seed)] = per
    out["select_s"] = dict(median=sorted(select_s)[len(select_s) // 2], n=len(select_s))
    out["summary"] = tts.summarise(out["seeds"], args.at)
    print(json.dumps(out["summary"]), f"one selection evaluation: {out['select_s']['median']:.1f} s (median)")
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1, default=str))


if __name__ == "__main__":
    main()
