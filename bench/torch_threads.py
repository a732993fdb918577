"""Torch threads: PPO iterations with the rollout and the update on 1 or 2 torch threads, side by side.

The rollout alternates Taichi kernels (the simulator, on Taichi's own threads) with small torch
forward passes (512 x [obs, 128, 128, out]).  torch's OpenMP runtime (libgomp) keeps its worker
threads spinning for a while after each parallel region, and Taichi's workers and the Python
thread want the same two cores; this bench measures what that costs.  One trainer (the default
command's config) runs ``--warmup`` iterations, then rounds of ``--iterations`` iterations,
cycling through ``--combos``: torch threads for the rollout and for the update (the default
config is 1, 2).  A second part times the mechanism alone: a Taichi
kernel, then 6 tanh of (512, 128), with 1 and 2 torch threads.

    python bench/torch_threads.py [--envs 512] [--combos 1,2 2,2 1,1] [--rounds 3] [--iterations 8] [--out FILE]

Writes JSON (default bench/results/torch_threads.json) and prints a Markdown table.
"""
import statistics
import time

import torch

from taichi_quad.provenance import bench_parser, bench_start, cpu_times, steal_fraction, write_json


def trainer_rounds(envs, combos, rounds, iterations, warmup, seed):
    from taichi_quad.rl.cli import parse_config
    from taichi_quad.rl.runner import Trainer

    cfg = parse_config(["--envs", str(envs), "--seed", str(seed), "--progress", "false", "--select-every", "0"])
    tr = Trainer(cfg)
    for _ in range(warmup):  # compile, and past the first iterations' very short episodes
        tr.update(tr.collect()[0])
    rows = []
    for r in range(rounds):
        for nt, nu in combos:
            tr.collect_threads = nt
            torch.set_num_threads(nu)
            c = u = 0.0
            s0 = cpu_times()
            for _ in range(iterations):
                t0 = time.perf_counter()
                buf, _terms = tr.collect()
                t1 = time.perf_counter()
                tr.update(buf)
                t2 = time.perf_counter()
                c += t1 - t0
                u += t2 - t1
            steal = steal_fraction(s0)
            rows.append(dict(round=r, collect_threads=nt, update_threads=nu, collect_s=c / iterations, update_s=u / iterations,
                             iteration_s=(c + u) / iterations, cpu_steal=steal))
            print(f"round {r} threads collect {nt} / update {nu}: collect {c / iterations:.3f} s, update {u / iterations:.3f} s, "
                  f"CPU steal {steal if steal is None else round(steal, 3)}")
    return rows


def mechanism(threads, reps=300):
    import taichi as ti

    n = 4096
    f = ti.field(ti.f32, n)

    @ti.kernel
    def work():
        for i in range(n):
            s = 0.0
            for j in range(200):
                s += ti.sin(i * 0.001 + j)
            f[i] = s

    x = torch.randn(512, 128)
    work()
    ti.sync()
    rows = []
    for nt in list(threads) * 2:
        torch.set_num_threads(nt)
        tk = tt = 0.0
        s0 = cpu_times()
        for _ in range(reps):
            t0 = time.perf_counter()
            work()
            ti.sync()
            t1 = time.perf_counter()
            with torch.no_grad():
                for _ in range(6):
                    torch.tanh(x)
            tk += t1 - t0
            tt += time.perf_counter() - t1
        with torch.no_grad():  # the same tanh with no Taichi kernel in between
            t0 = time.perf_counter()
            for _ in range(reps):
                for _ in range(6):
                    torch.tanh(x)
            alone = (time.perf_counter() - t0) / reps
        rows.append(dict(torch_threads=nt, kernel_ms=1e3 * tk / reps, tanh6_after_kernel_ms=1e3 * tt / reps,
                         tanh6_alone_ms=1e3 * alone, cpu_steal=steal_fraction(s0)))
    return rows


def main():
    p = bench_parser(__doc__, "bench/results/torch_threads.json")
    p.add_argument("--envs", type=int, default=512)
    p.add_argument("--combos", nargs="+", default=["1,2", "2,2", "1,1"],
                   help="torch threads as COLLECT,UPDATE pairs (default: 1,2 2,2 1,1; the first is the default config)")
    p.add_argument("--rounds", type=int, default=3)
    p.add_argument("--iterations", type=int, default=8)
    p.add_argument("--warmup", type=int, default=30)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    meta = bench_start(args)
    combos = [tuple(int(x) for x in c.split(",")) for c in args.combos]
    if any(len(c) != 2 or min(c) < 1 for c in combos):
        p.error(f"--combos: COLLECT,UPDATE pairs of thread counts >= 1, got {args.combos}")
    rows = trainer_rounds(args.envs, combos, args.rounds, args.iterations, args.warmup, args.seed)
    mech = mechanism(sorted({n for c in combos for n in c}))
    summary = {}
    for nt, nu in combos:
        mine = [r for r in rows if (r["collect_threads"], r["update_threads"]) == (nt, nu)]
        key = f"{nt},{nu}"
        summary[key] = {k: statistics.median(r[k] for r in mine) for k in ("collect_s", "update_s", "iteration_s")}
        steals = [r["cpu_steal"] for r in mine if r["cpu_steal"] is not None]
        summary[key]["cpu_steal"] = statistics.median(steals) if steals else None
    write_json(args.out, dict(meta, envs=args.envs, iterations_per_round=args.iterations, rounds=rows,
                              median=summary, mechanism=mech))
    print(f"\n| torch threads: collect, update | collect s/iter (median of {args.rounds}) | update s/iter | "
          "iteration s | CPU steal |")
    print("|---|---:|---:|---:|---:|")
    for key, s in summary.items():
        steal = "n/a" if s["cpu_steal"] is None else f"{100 * s['cpu_steal']:.0f} %"
        print(f"| {key} | {s['collect_s']:.3f} | {s['update_s']:.3f} | {s['iteration_s']:.3f} | {steal} |")
    print("\n| torch threads | Taichi kernel ms | 6 x tanh(512x128) after it, ms | the same alone, ms |")
    print("|---:|---:|---:|---:|")
    for m in mech:
        print(f"| {m['torch_threads']} | {m['kernel_ms']:.2f} | {m['tanh6_after_kernel_ms']:.3f} | {m['tanh6_alone_ms']:.3f} |")
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
