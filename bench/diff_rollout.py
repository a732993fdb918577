"""Differentiable rollout cost: compile time, forward and backward wall time and memory for a
T-substep rollout, side by side in one process.

    python bench/diff_rollout.py [--substeps 1000] [--envs 1 8] [--out bench/results/diff_rollout.json]
"""
import json
import resource
import time

import numpy as np

import taichi_quad as tq
from taichi_quad.provenance import bench_parser, bench_start, write_json


def main():
    ap = bench_parser(__doc__, "bench/results/diff_rollout.json")
    ap.add_argument("--substeps", type=int, default=1000)
    ap.add_argument("--envs", type=int, nargs="+", default=[1, 8])
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    head = bench_start(args, fp64=True, offline_cache=False)  # a cold compile: no kernel cache
    rows = []
    for i, n in enumerate(args.envs):
        ds = tq.DiffSimulator(n, args.substeps)
        q0 = np.tile(ds.sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.2, x=2.0), (n, 1))
        rng = np.random.default_rng(0)
        tg = q0[None, :, 3:] + rng.normal(size=(ds.n_ticks, n, tq.N_JOINTS)) * 0.2
        t0 = time.perf_counter()
        out = ds.forward(q0, None, tg)
        t1 = time.perf_counter()
        ds.backward(np.ones_like(out["q"]))
        t2 = time.perf_counter()
        fw, bw = [], []
        for _ in range(args.repeats):
            a = time.perf_counter()
            out = ds.forward(q0, None, tg)
            b = time.perf_counter()
            ds.backward(np.ones_like(out["q"]))
            c = time.perf_counter()
            fw.append(b - a)
            bw.append(c - b)
        row = dict(n_envs=n, substeps=args.substeps, first_forward_s=t1 - t0, first_backward_s=t2 - t1,
                   forward_s=min(fw), backward_s=min(bw), backward_over_forward=min(bw) / min(fw),
                   field_bytes=ds.memory_bytes(), max_rss_mb=resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024,
                   contacts=int(out["contacts"].any(-1).sum()), note="first row includes the kernels' compile" if i == 0 else "")
        rows.append(row)
        print(json.dumps(row), flush=True)
    write_json(args.out, dict(head, precision="fp64", rows=rows))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
