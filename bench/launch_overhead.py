"""What one Taichi kernel launch and one host transfer cost, the floor under a policy step at
N = 1.

    python bench/launch_overhead.py [--repeats 3000]

Times, after a warm-up, the mean wall clock of: a trivial kernel (one env, 20 floats) launched
on a Taichi ndarray, the same kernel on a NumPy array (an external array: no copy on the CPU),
``ndarray.to_numpy()`` and ``ndarray.from_numpy()`` of a (1, 20) array. An all-in policy step
of ``Simulator`` at N = 1 makes two kernel launches (the step, the LiDAR scan) and about five
such transfers (targets in; LiDAR, contacts and outputs out; resets), so it cannot be cheaper
than their sum however little physics one env needs (``bench/profile_step.py --envs 1``).
Writes JSON (default bench/results/launch_overhead.json) and prints a Markdown table.
"""
import time

import numpy as np

from taichi_quad.provenance import bench_parser, bench_start, write_json


def main():
    ap = bench_parser(__doc__, "bench/results/launch_overhead.json")
    ap.add_argument("--repeats", type=int, default=3000, help="timed calls per case (after 200 warm-up calls)")
    args = ap.parse_args()
    if args.repeats < 1:
        ap.error("--repeats must be >= 1")
    res = bench_start(args)
    import taichi as ti

    a = ti.ndarray(ti.f32, shape=(1, 20))
    h = np.zeros((1, 20), np.float32)

    @ti.kernel
    def touch(x: ti.types.ndarray()):
        for i in range(x.shape[0]):
            x[i, 0] += 1.0

    cases = {
        "kernel launch on a ti.ndarray": lambda: touch(a),
        "kernel launch on a NumPy array": lambda: touch(h),
        "ndarray.to_numpy, (1, 20)": lambda: a.to_numpy(),
        "ndarray.from_numpy, (1, 20)": lambda: a.from_numpy(h),
    }
    res["repeats"], res["us"] = args.repeats, {}
    for name, call in cases.items():
        for _ in range(200):
            call()
        ti.sync()
        t0 = time.perf_counter()
        for _ in range(args.repeats):
            call()
        ti.sync()
        res["us"][name] = (time.perf_counter() - t0) / args.repeats * 1e6
    out = write_json(args.out, res)
    print(f"Machine: {res['machine']}, arch {args.arch}, commit {res['commit']}")
    print("| call | us each |\n|---|---:|")
    for name, us in res["us"].items():
        print(f"| {name} | {us:.1f} |")
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
