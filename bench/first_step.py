"""How long a new simulator takes to its first step: the real ``Simulator`` (physics and LiDAR
on random courses), in fresh processes, each with its own kernel-cache folder.

Cases (N = the first env count, then a new one):

* ``cold``: an empty cache, N envs;
* ``warm, same N``: the cache primed by a process that ran N;
* ``warm, new N``: the same cache, another N (the case compile-once is for);
* ``second in process``: a second simulator of the new N in the process after the first
  (cold cache).

A first step is construction, random courses, the state set, one policy step and one LiDAR
scan.  ``--baseline DIR`` also runs each case with the ``taichi_quad`` of another checkout
(e.g. a ``git worktree`` of an earlier commit), side by side in the same run.

    python bench/first_step.py [--envs 512 777] [--baseline DIR] [--out FILE]

Writes JSON (default bench/results/first_step.json) and prints a Markdown table.
"""
import os
import sys
import tempfile
import time
from pathlib import Path

from taichi_quad.provenance import bench_parser, child_result, git_commit, provenance, run_child, write_report


def child(cache: str, sizes):
    import numpy as np

    t0 = time.perf_counter()
    import taichi_quad as tq

    tq.init("cpu", offline_cache_file_path=cache)
    out = []
    for n in sizes:
        t1 = time.perf_counter()
        sim = tq.Simulator(n)
        sim.random_courses(np.random.default_rng(0))
        sim.set_state(np.tile(sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.0, x=5.0), (n, 1)))
        sim.step()
        sim.lidar()
        out.append(dict(n_envs=n, first_step_s=time.perf_counter() - t1))
    return dict(import_init_s=t1 - t0 - sum(o["first_step_s"] for o in out[:-1]), sizes=out)


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child_result(child(sys.argv[2], [int(s) for s in sys.argv[3].split(",")]))
        return
    ap = bench_parser(__doc__, "bench/results/first_step.json")
    ap.add_argument("--envs", type=int, nargs=2, default=[512, 777], help="the first N, and the new N")
    ap.add_argument("--baseline", default=None, help="another checkout to run side by side")
    args = ap.parse_args()
    a, b = args.envs
    here = Path(__file__).resolve().parents[1]
    trees = {"this": here}
    if args.baseline:
        trees["baseline"] = Path(args.baseline).resolve()
    res = provenance(envs=[a, b], trees={k: dict(path=str(v), commit=git_commit(root=v)) for k, v in trees.items()}, cases={})

    def run(tree, cache, sizes):
        # the child imports the taichi_quad of ``tree`` (PYTHONPATH comes before the installed one)
        env = dict(os.environ, PYTHONPATH=str(tree))
        return run_child([sys.executable, str(Path(__file__).resolve()), "--child", cache, ",".join(map(str, sizes))],
                         timeout=1800, env=env)

    for name, tree in trees.items():
        cases = {}
        with tempfile.TemporaryDirectory() as c1:
            cases["cold"] = run(tree, c1, [a])["sizes"][0]["first_step_s"]
            cases["warm, same N"] = run(tree, c1, [a])["sizes"][0]["first_step_s"]
            cases["warm, new N"] = run(tree, c1, [b])["sizes"][0]["first_step_s"]
        with tempfile.TemporaryDirectory() as c2:
            cases["second in process"] = run(tree, c2, [a, b])["sizes"][1]["first_step_s"]
        res["cases"][name] = cases
        print(name, {k: round(v, 2) for k, v in cases.items()}, flush=True)
    names = list(trees)
    lines = [f"Machine: {res['machine']}; " + ", ".join(f"{k}: commit {res['trees'][k]['commit']}" for k in names) +
             f"; first step of a new `Simulator` (N = {a}, then N = {b}), s", "",
             "| case | " + " | ".join(names) + " |", "|---|" + "---:|" * len(names)]
    for k in res["cases"][names[0]]:
        lines.append(f"| {k} | " + " | ".join(f"{res['cases'][n][k]:.2f}" for n in names) + " |")
    write_report(args.out, res, "\n".join(lines))


if __name__ == "__main__":
    main()
