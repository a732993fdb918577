"""Two sets of training runs compared at equal iterations, paired by seed: the selection scores
the runs logged (``--select-every``: the worse of rough and flat success on the run's own 128 +
128 selection courses) at every iteration both have, from ``--from-iteration`` on.

Wall-clock comparisons between runs made on different days mix in this VM's speed, which drifts
by 30 % or more; iterations do not. So this answers "does B learn as well per iteration as A",
and the seconds per iteration (the PPO update's, which no env setting changes, and the whole
iteration's) say what B costs, each relative to the update of its own runs.

    python experiments/compare_runs.py A_WORK B_WORK [--seeds 0 1 2] [--from-iteration 100] [--out FILE]

Each WORK is a folder of seed<S>/metrics.jsonl (experiments/time_to_success.py's --work), or one arm
of an earlier comparison's output, ``RESULT.json:a`` or ``RESULT.json:b``: its per-seed scores and
timings, so that a new arm can be compared with runs that are no longer on disk (those runs'
selection scores are reproducible: the same seed and code give the same training).

    python experiments/compare_runs.py bench/results/compare_substeps6_1217.json:b <scratch>/new --seeds 0 1 2 3 4 5
"""
import argparse
import json
import statistics as st
from pathlib import Path

from taichi_quad.provenance import write_json
from taichi_quad.stats import t_interval


def rows(work: Path, seed: int) -> list:
    path = Path(work) / f"seed{seed}" / "metrics.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"no training run at {path}")
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def scores(rs: list) -> dict:
    return {r["iteration"]: r["select_score"] for r in rs if "select_score" in r}


def timing(rs: list) -> dict:
    """Median collect and update seconds per iteration (iterations after the 5th)."""
    late = [r for r in rs if r["iteration"] > 5 and "collect_s" in r]
    c = st.median(r["collect_s"] for r in late)
    u = st.median(r["update_s"] for r in late)
    return dict(collect_s=c, update_s=u, iteration_over_update=(c + u) / u, last_iteration=rs[-1]["iteration"],
                last_wall_s=rs[-1]["wall_s"])


def arm(work, seed: int):
    """(scores {iteration: score}, timing) of one seed of ``work``: a run folder, or
    ``RESULT.json:a|b`` (an arm of an earlier comparison's output)."""
    spec = str(work)
    if spec.endswith((".json:a", ".json:b")):
        path, side = spec.rsplit(":", 1)
        res = json.loads(Path(path).read_text())
        per = res["per_seed"].get(str(seed))
        if per is None:
            raise ValueError(f"{path} has no seed {seed} (it has {sorted(res['per_seed'])})")
        return dict(zip(per["iterations"], per[side])), per[f"{side}_timing"]
    rs = rows(work, seed)
    return scores(rs), timing(rs)


def compare(a_work, b_work, seeds, from_iteration: int) -> dict:
    per = {}
    for s in seeds:
        (sa, ta), (sb, tb) = arm(a_work, s), arm(b_work, s)
        common = sorted(i for i in sa if i in sb and i >= from_iteration)
        if not common:
            raise ValueError(f"seed {s}: no common selection iterations >= {from_iteration} (trained with --select-every?)")
        diff = [sb[i] - sa[i] for i in common]
        per[str(s)] = dict(iterations=common, a=[sa[i] for i in common], b=[sb[i] for i in common],
                           mean_difference=st.mean(diff), a_timing=ta, b_timing=tb)
    m, h, n = t_interval([p["mean_difference"] for p in per.values()])
    ratio = [p["b_timing"]["iteration_over_update"] / p["a_timing"]["iteration_over_update"] for p in per.values()]
    return dict(seeds=list(seeds), from_iteration=from_iteration, per_seed=per,
                mean_difference=dict(mean=m, ci95_half=h, n=n),
                iteration_time_ratio_b_over_a=dict(mean=st.mean(ratio), per_seed=ratio))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("a_work")
    ap.add_argument("b_work")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--from-iteration", type=int, default=100)
    ap.add_argument("--out", default="")
    args = ap.parse_args(argv)
    try:
        res = compare(args.a_work, args.b_work, args.seeds, args.from_iteration)
    except (FileNotFoundError, ValueError, KeyError) as exc:
        ap.error(str(exc))
    res.update(a_work=args.a_work, b_work=args.b_work)
    for s, p in res["per_seed"].items():
        print(f"seed {s}: B - A = {100 * p['mean_difference']:+.1f} points over iterations {p['iterations'][0]}-"
              f"{p['iterations'][-1]} ({len(p['iterations'])} selections); iteration / update time "
              f"A {p['a_timing']['iteration_over_update']:.2f}, B {p['b_timing']['iteration_over_update']:.2f}")
    md = res["mean_difference"]
    half = f" +- {100 * md['ci95_half']:.1f}" if md["ci95_half"] is not None else ""
    print(f"mean over seeds: {100 * md['mean']:+.1f}{half} points (95 % t); iteration time B / A "
          f"{res['iteration_time_ratio_b_over_a']['mean']:.2f} (each relative to its own update)")
    if args.out:
        write_json(args.out, res)
        print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
