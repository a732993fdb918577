"""Trainer start-up with tq.init's frontend memo on and off: the default command's trainer
(``rl/ppo.py --envs 512``, the 'parallel' preset) for a few iterations with a checkpoint
selection at the last one, in a fresh process per run, memo arms alternating.

It reports, from each run's metrics.jsonl: the wall clock from the process start to the end of
the first iteration (building the training env's kernels included), the first selection's time
(building its two evaluation envs included) and the run's end. The kernel cache is Taichi's
default one, primed by one unreported run first, as after any earlier training on the machine.

    python bench/trainer_startup.py [--iterations 5] [--rounds 2] [--out FILE]
    python bench/trainer_startup.py --baseline DIR   # this checkout against another (memo on in both)

With ``--baseline``, the two arms are this checkout's ``taichi_quad`` and another's (e.g. a
``git worktree`` of an earlier commit), each with its own primed default cache use.

Writes JSON (default bench/results/trainer_startup.json) and prints a Markdown table.
"""
import functools
import json
import os
import statistics
import sys
import tempfile
from pathlib import Path

from taichi_quad.provenance import (bench_parser, child_result, cpu_times, git_commit, provenance, run_child,
                                    steal_fraction, write_report)


def child(memo: bool, out: str, iterations: int):
    import taichi_quad.runtime as runtime

    runtime.init = functools.partial(runtime.init, frontend_memo=memo)  # what the runner's main calls
    from taichi_quad.rl.runner import main

    main(["--envs", "512", "--seed", "0", "--progress", "false", "--total-steps", str(512 * 24 * iterations),
          "--select-every", str(iterations), "--checkpoint-every", str(iterations), "--out-dir", out,
          "--run-name", "run"])
    rows = [json.loads(line) for line in (Path(out) / "run" / "metrics.jsonl").read_text().splitlines()]
    child_result(dict(first_iteration_wall_s=rows[0]["wall_s"], select_s=rows[-1]["select_s"],
                      end_wall_s=rows[-1]["wall_s"], iteration_s=[x["collect_s"] + x["update_s"] for x in rows]))


KEYS = ("first_iteration_wall_s", "select_s", "end_wall_s")  # the table's rows


def _labels(iterations):
    return ("first iteration done (from the process start)", "first selection (its envs built)",
            f"end of {iterations} iterations")


def train_child(memo, iterations, tree=None):
    """One training run in a fresh process (``tree``: the checkout whose taichi_quad it imports)."""
    env = None if tree is None else dict(os.environ, PYTHONPATH=str(tree))
    with tempfile.TemporaryDirectory(prefix="tq_startup_") as out:
        return run_child([sys.executable, __file__, "--child", str(int(memo)), out, str(iterations)], timeout=3600,
                         env=env)


def main():
    ap = bench_parser(__doc__, "bench/results/trainer_startup.json")
    ap.add_argument("--iterations", type=int, default=5)
    ap.add_argument("--rounds", type=int, default=2)
    ap.add_argument("--baseline", default=None, help="another checkout: compare it with this one (memo on)")
    args = ap.parse_args()
    if args.arch != "cpu":
        ap.error("--arch: this bench times CPU start-up only")
    if args.baseline:
        return compare_trees(args)
    res = dict(provenance(arch="cpu"), iterations=args.iterations, rounds=args.rounds, runs=[])
    print("[trainer_startup] priming the kernel cache", flush=True)
    train_child(True, args.iterations)
    for r in range(args.rounds):
        for memo in ((True, False) if r % 2 == 0 else (False, True)):
            s0 = cpu_times()
            out = train_child(memo, args.iterations)
            out.update(round=r, memo=memo, cpu_steal=steal_fraction(s0))
            res["runs"].append(out)
            print(f"[trainer_startup] round {r} memo={'on ' if memo else 'off'}: first iteration at "
                  f"{out['first_iteration_wall_s']:.1f} s, selection {out['select_s']:.1f} s, "
                  f"end {out['end_wall_s']:.1f} s", flush=True)
    med = {m: {k: statistics.median(x[k] for x in res["runs"] if x["memo"] == m) for k in KEYS} for m in (True, False)}
    steady = {m: statistics.median(t for x in res["runs"] if x["memo"] == m for t in x["iteration_s"][1:])
              for m in (True, False)}
    res["summary"] = dict(memo_on=med[True], memo_off=med[False], steady_iteration_s=dict(on=steady[True], off=steady[False]))
    rows = [f"| {label} | {med[False][k]:.1f} | {med[True][k]:.1f} | {med[False][k] - med[True][k]:.1f} |"
            for k, label in zip(KEYS, _labels(args.iterations))]
    md = "\n".join([
        f"Trainer start-up, `python bench/trainer_startup.py --iterations {args.iterations} --rounds {args.rounds}`; "
        f"{res['machine']}, commit {res['commit']}, {res['date']}. Medians of {args.rounds} runs per arm, seconds; "
        f"later iterations took {steady[False]:.2f} s (memo off) and {steady[True]:.2f} s (on).", "",
        "| | memo off | memo on | saved |", "|---|---:|---:|---:|", *rows])
    write_report(args.out, res, md + "\n")


def compare_trees(args):
    """This checkout against ``args.baseline``, arms alternating, each primed once first."""
    here = Path(__file__).resolve().parents[1]
    trees = dict(this=here, baseline=Path(args.baseline).resolve())
    commits = {k: git_commit(root=t) for k, t in trees.items()}
    res = dict(provenance(arch="cpu"), iterations=args.iterations, rounds=args.rounds, trees=commits, runs=[])
    for k, t in trees.items():
        print(f"[trainer_startup] priming the kernel cache ({k})", flush=True)
        train_child(True, args.iterations, t)
    for r in range(args.rounds):
        for k in (("this", "baseline") if r % 2 == 0 else ("baseline", "this")):
            s0 = cpu_times()
            out = train_child(True, args.iterations, trees[k])
            out.update(round=r, tree=k, cpu_steal=steal_fraction(s0))
            res["runs"].append(out)
            print(f"[trainer_startup] round {r} {k}: first iteration at {out['first_iteration_wall_s']:.1f} s, "
                  f"selection {out['select_s']:.1f} s, end {out['end_wall_s']:.1f} s", flush=True)
    med = {t: {k: statistics.median(x[k] for x in res["runs"] if x["tree"] == t) for k in KEYS} for t in trees}
    res["summary"] = med
    rows = [f"| {label} | {med['baseline'][k]:.1f} | {med['this'][k]:.1f} |"
            for k, label in zip(KEYS, _labels(args.iterations))]
    md = "\n".join([
        f"Trainer start-up, `python bench/trainer_startup.py --iterations {args.iterations} --rounds {args.rounds} "
        f"--baseline ...`; {res['machine']}, {res['date']}; this checkout (commit {commits['this']}) against "
        f"commit {commits['baseline']}. Medians of {args.rounds} runs per arm, seconds, warm kernel cache.", "",
        f"| | {commits['baseline']} | {commits['this']} |", "|---|---:|---:|", *rows])
    write_report(args.out, res, md + "\n")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2] == "1", sys.argv[3], int(sys.argv[4]))
    else:
        main()
