"""Simulator throughput of this checkout against another, side by side in one run: the loop of
``bench/sim_throughput.py`` (``taichi_quad.lab.simbench.bench_sim``: all-in policy steps and
physics only) in fresh processes that import each checkout's ``taichi_quad`` in turn, the two
arms alternating over rounds so that drift on a shared machine falls on both.

    python bench/sim_ab.py --baseline DIR [--envs 1 64 512 4096] [--seconds 3] [--rounds 2] [--out FILE]

``DIR`` is another checkout (e.g. ``git worktree add ../base <commit>``).  Writes JSON (default
bench/results/sim_ab.json) and prints a Markdown table of medians and their ratios.
"""
import os
import statistics
import sys
from pathlib import Path

from taichi_quad.provenance import (bench_parser, child_result, cpu_times, git_commit, provenance, run_child,
                                    steal_fraction, write_report)


def child(sizes, seconds):
    import numpy as np

    import taichi_quad as tq
    from taichi_quad.lab.simbench import bench_sim

    tq.init("cpu")
    return [bench_sim(n, seconds, np.random.default_rng(n)) for n in sizes]


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child_result(dict(rows=child([int(s) for s in sys.argv[2].split(",")], float(sys.argv[3]))))
        return
    ap = bench_parser(__doc__, "bench/results/sim_ab.json")
    ap.add_argument("--baseline", required=True, help="the other checkout")
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 64, 512, 4096])
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    if args.arch != "cpu":
        ap.error("--arch: this bench compares CPU runs")
    trees = dict(this=Path(__file__).resolve().parents[1], baseline=Path(args.baseline).resolve())
    commits = {k: git_commit(root=t) for k, t in trees.items()}
    res = dict(provenance(arch="cpu"), trees=commits, envs=args.envs, seconds=args.seconds, rounds=args.rounds, runs=[])
    sizes = ",".join(map(str, args.envs))
    for k, t in trees.items():  # compile (and fill each one's kernel cache) before timing
        run_child([sys.executable, __file__, "--child", "1", "0.2"], timeout=3600, env=dict(os.environ, PYTHONPATH=str(t)))
    for r in range(args.rounds):
        for k in (("this", "baseline") if r % 2 == 0 else ("baseline", "this")):
            s0 = cpu_times()
            out = run_child([sys.executable, __file__, "--child", sizes, str(args.seconds)], timeout=3600,
                            env=dict(os.environ, PYTHONPATH=str(trees[k])))
            res["runs"].append(dict(tree=k, round=r, rows=out["rows"], cpu_steal=steal_fraction(s0)))
            print(f"[sim_ab] round {r} {k}: " + ", ".join(
                f"N={x['n_envs']} {x['policy_steps_per_s']:,.0f}/{x['physics_only_policy_steps_per_s']:,.0f}"
                for x in out["rows"]), flush=True)
    keys = ("policy_steps_per_s", "physics_only_policy_steps_per_s")
    med = {t: {n: {k: statistics.median(x[k] for run in res["runs"] if run["tree"] == t for x in run["rows"]
                                        if x["n_envs"] == n) for k in keys} for n in args.envs} for t in trees}
    res["summary"] = med
    lines = [f"`python bench/sim_ab.py --baseline ... --envs {' '.join(map(str, args.envs))} --seconds {args.seconds:g} "
             f"--rounds {args.rounds}`; {res['machine']}, {res['date']}; this checkout (commit {commits['this']}) "
             f"against commit {commits['baseline']}, arms alternating; medians, policy steps/s.", "",
             f"| N envs | all in, {commits['baseline']} | all in, {commits['this']} | ratio | physics only, "
             f"{commits['baseline']} | physics only, {commits['this']} | ratio |", "|---:|---:|---:|---:|---:|---:|---:|"]
    for n in args.envs:
        b, t = med["baseline"][n], med["this"][n]
        lines.append(f"| {n} | {b[keys[0]]:,.0f} | {t[keys[0]]:,.0f} | {t[keys[0]] / b[keys[0]]:.2f} | "
                     f"{b[keys[1]]:,.0f} | {t[keys[1]]:,.0f} | {t[keys[1]] / b[keys[1]]:.2f} |")
    write_report(args.out, res, "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
