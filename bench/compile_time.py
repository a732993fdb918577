"""Kernel build time: a new Simulator's first step (its step kernel built) and first LiDAR scan,
with tq.init's frontend memo on and off (``taichi_quad.runtime.memoise_frontend``), cold (no
kernel cache) and warm (Taichi's on-disk kernel cache primed by an earlier process).

Each measurement is a fresh process that builds Simulators with N = --envs in turn (the suite and
the trainer build several per process; each new one builds its kernels again) and times their
first ``step()`` and ``scan()``. The memo's two arms alternate within each round, so both see the
same box. The warm arms share one cache folder, primed once before the rounds: the memo leaves
the kernels, hence the cache's keys, unchanged, so either arm's entries serve the other.

    python bench/compile_time.py [--envs 8 512] [--rounds 3] [--modes warm cold] [--out FILE]

Writes JSON (default bench/results/compile_time.json) and prints a Markdown table.
"""
import statistics
import sys
import tempfile
import time

from taichi_quad.provenance import (bench_parser, child_result, cpu_times, provenance, run_child, steal_fraction,
                                    write_report)


def child(memo: bool, cache: str, envs):
    import numpy as np

    import taichi_quad as tq

    t0 = time.perf_counter()
    kw = dict(offline_cache=False) if cache == "off" else dict(offline_cache_file_path=cache)
    tq.init(arch="cpu", frontend_memo=memo, **kw)
    out = dict(step_s=[], scan_s=[])
    course = tq.CourseConfig()
    for n in envs:
        sim = tq.Simulator(n, tq.ModelConfig(), lidar=tq.LidarConfig(), terrain_samples=course.n_samples)
        sim.random_courses(tq.CoursePool(np.random.default_rng(0), cfg=course, size=8))
        t = time.perf_counter()
        sim.step()
        out["step_s"].append(time.perf_counter() - t)
        t = time.perf_counter()
        sim.scan()
        out["scan_s"].append(time.perf_counter() - t)
    out["process_s"] = time.perf_counter() - t0  # tq.init and the builds (not Python's start-up)
    child_result(out)


def build_child(memo, cache, envs):
    return run_child([sys.executable, __file__, "--child", str(int(memo)), cache, *map(str, envs)], timeout=1800)


def main():
    ap = bench_parser(__doc__, "bench/results/compile_time.json")
    ap.add_argument("--envs", type=int, nargs="+", default=[8, 512])
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=["warm", "cold"], choices=["warm", "cold"])
    args = ap.parse_args()
    if args.arch != "cpu":
        ap.error("--arch: this bench times CPU builds only")
    res = dict(provenance(arch="cpu"), envs=args.envs, rounds=args.rounds, runs=[])
    with tempfile.TemporaryDirectory(prefix="tq_kernel_cache_") as cache_dir:
        if "warm" in args.modes:
            print("[compile_time] priming the kernel cache", flush=True)
            build_child(True, cache_dir, args.envs)
        for r in range(args.rounds):
            for mode in args.modes:
                for memo in ((True, False) if r % 2 == 0 else (False, True)):
                    s0 = cpu_times()
                    out = build_child(memo, cache_dir if mode == "warm" else "off", args.envs)
                    out.update(round=r, mode=mode, memo=memo, cpu_steal=steal_fraction(s0))
                    res["runs"].append(out)
                    print(f"[compile_time] round {r} {mode:4s} memo={'on ' if memo else 'off'} "
                          f"steps {[round(x, 2) for x in out['step_s']]} s, process {out['process_s']:.1f} s",
                          flush=True)
    rows, summary = [], {}
    for mode in args.modes:
        med = {}
        for memo in (True, False):
            runs = [x for x in res["runs"] if x["mode"] == mode and x["memo"] == memo]
            med[memo] = dict(process_s=statistics.median(x["process_s"] for x in runs),
                             first_step_s=statistics.median(x["step_s"][0] for x in runs))
        ratio = statistics.median(a["process_s"] / b["process_s"] for a, b in zip(
            [x for x in res["runs"] if x["mode"] == mode and not x["memo"]],
            [x for x in res["runs"] if x["mode"] == mode and x["memo"]]))
        summary[mode] = dict(memo_on=med[True], memo_off=med[False], speedup_median=ratio)
        rows.append(f"| {mode} | {med[False]['process_s']:.1f} | {med[True]['process_s']:.1f} | {ratio:.2f}x "
                    f"| {med[False]['first_step_s']:.1f} | {med[True]['first_step_s']:.1f} |")
    res["summary"] = summary
    md = "\n".join([
        f"Kernel build time, `python bench/compile_time.py --envs {' '.join(map(str, args.envs))} "
        f"--rounds {args.rounds}`; {res['machine']}, commit {res['commit']}, {res['date']}. Medians over rounds; "
        f"a process builds Simulators with N = {args.envs} in turn.", "",
        "| kernel cache | process s, memo off | memo on | speed-up (median of rounds) "
        "| first step s, memo off | memo on |",
        "|---|---:|---:|---:|---:|---:|", *rows])
    write_report(args.out, res, md + "\n")


if __name__ == "__main__":
    if len(sys.argv) > 1 and sys.argv[1] == "--child":
        child(sys.argv[2] == "1", sys.argv[3], [int(x) for x in sys.argv[4:]])
    else:
        main()
