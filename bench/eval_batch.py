"""Rough and flat evaluation courses side by side in one batch, against one terrain after the other.

``taichi_quad.rl.evaluate.run_terrains`` (every evaluation: the trainer's checkpoint selection,
``rl/evaluate.py``, the benches, the sweeps' test evaluations) runs its ``E`` rough and ``E``
flat episodes in one env of 2 E envs; before, it ran ``run_episodes`` on each terrain in its own
env of E. This bench times both in one process, alternating within each round, on the same
policy and courses, and checks that the two give the same numbers. The first call of each arm
builds its envs (compiles their kernels) and is reported apart.

    python bench/eval_batch.py [--policy policies/drs.pt] [--episodes 128 500] [--rounds 2] [--out FILE]

Writes JSON (default bench/results/eval_batch.json) and prints a Markdown table.
"""
import statistics
import time

from taichi_quad.provenance import bench_parser, bench_start, cpu_times, steal_fraction, write_report

SEED_BASE = 2**21  # the selection courses (rough, flat = + 1)


def main():
    ap = bench_parser(__doc__, "bench/results/eval_batch.json")
    ap.add_argument("--policy", default="policies/drs.pt")
    ap.add_argument("--episodes", type=int, nargs="+", default=[128, 500])
    ap.add_argument("--rounds", type=int, default=2)
    args = ap.parse_args()
    if args.rounds < 1 or min(args.episodes) < 1:
        ap.error("--rounds and --episodes must be >= 1")
    res = dict(bench_start(args), policy=args.policy, episodes=args.episodes, rounds=args.rounds, seed_base=SEED_BASE,
               runs=[], first_calls=[])
    from taichi_quad.rl.evaluate import load_policy, make_eval_env, run_episodes, run_terrains

    cfg, model, norm = load_policy(args.policy)

    def separate(E, envs):
        return {name: run_episodes(cfg, model, norm, rough, E, SEED_BASE + k, env=envs[rough])
                for k, (name, rough) in enumerate((("rough", True), ("flat", False)))}

    def together(E, envs):
        return run_terrains(cfg, model, norm, E, SEED_BASE, envs=envs)

    rows = []
    for E in args.episodes:
        arms = {"one after the other": (separate, {}), "side by side": (together, {})}
        ref = {}
        for name, (fn, envs) in arms.items():  # first calls: env builds (kernel compiles) included
            t = time.perf_counter()
            if fn is separate:
                envs.update({rough: make_eval_env(cfg, rough, E) for rough in (True, False)})
            ref[name] = fn(E, envs)
            res["first_calls"].append(dict(episodes=E, arm=name, s=time.perf_counter() - t))
            print(f"[eval_batch] E = {E}: first call, {name}: {res['first_calls'][-1]['s']:.1f} s", flush=True)
        same = ref["one after the other"] == ref["side by side"]
        for r in range(args.rounds):
            order = list(arms) if r % 2 == 0 else list(arms)[::-1]
            for name in order:
                fn, envs = arms[name]
                s0, t = cpu_times(), time.perf_counter()
                out = fn(E, envs)
                run = dict(episodes=E, round=r, arm=name, s=time.perf_counter() - t, cpu_steal=steal_fraction(s0))
                same = same and out == ref["side by side"]
                res["runs"].append(run)
                print(f"[eval_batch] E = {E}, round {r}, {name}: {run['s']:.2f} s", flush=True)
        med = {name: statistics.median(x["s"] for x in res["runs"] if x["episodes"] == E and x["arm"] == name)
               for name in arms}
        first = {x["arm"]: x["s"] for x in res["first_calls"] if x["episodes"] == E}
        res.setdefault("summary", {})[str(E)] = dict(median_s=med, first_call_s=first, identical=same,
                                                     success=ref["side by side"]["rough"]["success_rate"])
        rows.append(f"| {E} + {E} | {med['one after the other']:.2f} | {med['side by side']:.2f} "
                    f"| {med['side by side'] / med['one after the other']:.2f} | {first['one after the other']:.1f} "
                    f"| {first['side by side']:.1f} | {'yes' if same else 'NO'} |")
    md = "\n".join([
        f"Evaluation, rough and flat courses side by side in one batch against one after the other, "
        f"`python bench/eval_batch.py --episodes {' '.join(map(str, args.episodes))} --rounds {args.rounds}` "
        f"(policy `{args.policy}`); {res['machine']}, commit {res['commit']}, {res['date']}. Seconds per evaluation, "
        f"median of the rounds (the two arms alternate); the first call builds the arm's envs.", "",
        "| courses | one after the other, s | side by side, s | ratio | first call, one after the other | "
        "first call, side by side | same numbers |",
        "|---|---:|---:|---:|---:|---:|---|", *rows])
    write_report(args.out, res, md + "\n")
    if not all(v["identical"] for v in res["summary"].values()):
        raise SystemExit("the two arms gave different numbers")


if __name__ == "__main__":
    main()
