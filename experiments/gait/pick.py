"""Which gait-map policy to ship, chosen on the selection (validation) courses only: per
experiment of a sweep, each finished trial's selected checkpoint (its ``eval.json``'s
``selected`` iteration) and that training-log row's selection-course gait
(``select_gait_stride_cv``, ``select_gait_cost_of_transport``, ...); then the experiment with
the lowest mean stride CV over its seeds among those whose every seed crossed at least
``--min-success`` of the rough selection courses, and in it the seed with the best selection
score.  Reads each trial's ``metrics.jsonl``, which stays beside the checkpoints on the machine
that ran the sweep (out of git).

    python experiments/gait/pick.py experiments/sweeps/gait_map --seeds 3 --copy policies/gait_energy.pt
"""
import argparse
import json
import shutil
import statistics
from pathlib import Path

KEYS = ("select_gait_stride_cv", "select_gait_cost_of_transport", "select_gait_at_limit_max",
        "select_gait_froude", "select_rough_success_rate")


def selected_rows(sweep: Path) -> dict:
    """{experiment: {seed: row}}: each finished trial's training-log row at its selected
    iteration, with its checkpoint and selection score (the originals, as the sweep's records
    name them: :func:`taichi_quad.sweep.finished_trials`)."""
    from taichi_quad.sweep import finished_trials

    out = {}
    for key, t in finished_trials(sweep).items():
        d = sweep / t["folder"]
        if not (d / "eval.json").is_file() or not (d / "metrics.jsonl").is_file():
            continue
        name, seed = key.rsplit(":", 1)
        sel = json.loads((d / "eval.json").read_text()).get("selected") or {}
        rows = [json.loads(line) for line in (d / "metrics.jsonl").read_text().splitlines()]
        row = next((r for r in rows if r.get("iteration") == sel.get("iteration")), None)
        if row is None or "select_gait_stride_cv" not in row:
            continue
        out.setdefault(name, {})[int(seed)] = dict(
            {k: row.get(k) for k in KEYS}, score=sel["score"], iteration=sel["iteration"], checkpoint=str(d / "best.pt"))
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sweep", help="a sweep folder (experiments/sweeps/<name>)")
    ap.add_argument("--prefix", default="gait_v", help="only experiments whose name starts so")
    ap.add_argument("--seeds", type=int, default=3, help="experiments with fewer finished seeds are left out")
    ap.add_argument("--min-success", type=float, default=0.9, help="rough selection-course success every seed needs")
    ap.add_argument("--copy", default="", help="copy the chosen checkpoint here")
    args = ap.parse_args(argv)
    sweep = Path(args.sweep)
    if not sweep.is_dir():
        ap.error(f"{sweep}: no sweep folder")
    table = {n: s for n, s in selected_rows(sweep).items() if n.startswith(args.prefix) and len(s) >= args.seeds}
    if not table:
        ap.error(f"{sweep}: no experiment with {args.seeds} finished seeds and their training logs here")
    print("| experiment | seeds | selection stride CV (mean, per seed) | cost of transport | worst joint at a limit % "
          "| min rough success % |")
    print("|---|---:|---|---:|---:|---:|")
    ok = {}
    for n, s in sorted(table.items(), key=lambda kv: statistics.mean(r["select_gait_stride_cv"] for r in kv[1].values())):
        cv = [s[k]["select_gait_stride_cv"] for k in sorted(s)]
        succ = min(r["select_rough_success_rate"] for r in s.values())
        print(f"| {n} | {len(s)} | {statistics.mean(cv):.2f} ({', '.join(f'{c:.2f}' for c in cv)}) | "
              f"{statistics.mean(r['select_gait_cost_of_transport'] for r in s.values()):.2f} | "
              f"{100 * statistics.mean(r['select_gait_at_limit_max'] for r in s.values()):.0f} | {100 * succ:.1f} |")
        if succ >= args.min_success:
            ok[n] = statistics.mean(cv)
    if not ok:
        print(f"no experiment crosses {100 * args.min_success:.0f} % of the selection courses on every seed")
        return
    name = min(ok, key=ok.get)
    seed, row = max(table[name].items(), key=lambda kv: kv[1]["score"])
    print(f"chosen: {name}, seed {seed} (selection score {row['score']:.3f} at iteration {row['iteration']}): "
          f"{row['checkpoint']}")
    if args.copy:
        Path(args.copy).parent.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(row["checkpoint"], args.copy)
        print(f"wrote {args.copy}")


if __name__ == "__main__":
    main()
