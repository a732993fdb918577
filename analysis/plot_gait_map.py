"""The gait map of a sweep over target speeds: the dominant gait against the Froude number,
cost of transport against speed, and duty factor against speed, one series per group of
experiments (the gait map's ``gait_v<speed>_<weight>``: one series per energy weight).

    python analysis/plot_gait_map.py experiments/sweeps/gait_map/summary.json --out figures/gait_map.png

Reads the sweep's ``summary.json`` (``rows[*]["gait"]``: per terrain the means over seeds, with
t intervals, of each trial's median speed, Froude number, cost of transport, duty factor and
stride CV on its test courses, and the dominant gait over seeds) and writes a 150 dpi PNG with
four panels, rough courses (the fourth: stride-period CV against speed, dashed at 0.2, the
regular-gait bound).  Dashed lines at Froude 0.5 and 2.5 mark the animal walk-trot and
trot-gallop transitions.  The footer names the sweep, its commit and machine, and the command.
``--reference LABEL=EVAL.json`` (repeatable) adds an evaluated policy (``rl/evaluate.py --out``)
as a star on each panel, e.g. the shipped DRS policy, to compare costs at equal speed.
"""
import argparse
import json
import sys
from pathlib import Path

from taichi_quad.analysis.gait import map_series as series
from taichi_quad.analysis.gait import reference_point
from taichi_quad.analysis.sweep_figure import read_summary, save


def plot(summary: dict, out, command: str = "", references=()) -> Path:
    """The figure; ``references``: (label, :func:`reference_point`) pairs drawn as stars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ser = series(summary)
    gaits = sorted({p["gait"] for pts in ser.values() for p in pts} | {r["gait"] for _, r in references})
    fig, axes = plt.subplots(1, 4, figsize=(20, 4.8))
    colors = plt.get_cmap("tab10")
    for i, (grp, pts) in enumerate(ser.items()):
        c = colors(i % 10)
        fr = [p["froude"] for p in pts]
        axes[0].scatter(fr, [gaits.index(p["gait"]) + 0.08 * i for p in pts], color=c, s=[30 + 20 * p["seeds_with_it"] for p in pts],
                        label=grp, alpha=0.8)
        sp = [p["speed"] for p in pts]
        axes[1].errorbar(sp, [p["cot"] for p in pts], yerr=[p["cot_ci"] for p in pts], color=c, marker="o", ms=4,
                         capsize=3, label=grp)
        axes[2].errorbar(sp, [p["duty"] for p in pts], yerr=[p["duty_ci"] for p in pts], color=c, marker="o", ms=4,
                         capsize=3, label=grp)
        axes[3].errorbar(sp, [p["cv"] for p in pts], yerr=[p["cv_ci"] for p in pts], color=c, marker="o", ms=4,
                         capsize=3, label=grp)
    for j, (label, r) in enumerate(references):
        c = plt.get_cmap("Dark2")(j % 8)
        axes[0].scatter([r["froude"]], [gaits.index(r["gait"]) - 0.08 * (j + 1)], marker="*", s=120, color=c, label=label)
        axes[1].scatter([r["speed"]], [r["cot"]], marker="*", s=120, color=c, label=label, zorder=3)
        axes[2].scatter([r["speed"]], [r["duty"]], marker="*", s=120, color=c, label=label, zorder=3)
        axes[3].scatter([r["speed"]], [r["cv"]], marker="*", s=120, color=c, label=label, zorder=3)
    axes[0].set_yticks(range(len(gaits)))
    axes[0].set_yticklabels(gaits, fontsize=7)
    for x in (0.5, 2.5):
        axes[0].axvline(x, color="0.5", ls="--", lw=0.8)
    axes[0].set_xlabel("Froude number v^2 / (g L)")
    axes[0].set_title("dominant gait (marker size: seeds that share it)", fontsize=9)
    axes[1].set_xlabel("speed (m/s)")
    axes[1].set_ylabel("cost of transport (95 % t over seeds)")
    axes[2].set_xlabel("speed (m/s)")
    axes[2].set_ylabel("mean duty factor (95 % t over seeds)")
    axes[3].axhline(0.2, color="0.5", ls="--", lw=0.8)  # the regular-gait bound of docs/gait.md
    axes[3].set_xlabel("speed (m/s)")
    axes[3].set_ylabel("stride-period CV (95 % t over seeds)")
    axes[3].set_ylim(bottom=0)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=7)
    fig.suptitle(f"Gait map, rough test courses, sweep {summary['sweep']}")
    return save(fig, out, summary, command or "python analysis/plot_gait_map.py")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("summary", help="a sweep's summary.json whose trials' evaluations carry the gait")
    ap.add_argument("--out", default="figures/gait_map.png")
    ap.add_argument("--reference", action="append", default=[], metavar="LABEL=EVAL.json",
                    help="an evaluated policy (rl/evaluate.py --out) drawn as a star; repeatable")
    args = ap.parse_args(argv)
    refs = []
    for item in args.reference:
        label, sep, path = item.partition("=")
        if not sep or not label or not path:
            ap.error(f"--reference: expected LABEL=EVAL.json, got {item!r}")
        try:
            refs.append((label, reference_point(json.loads(Path(path).read_text()))))
        except (OSError, ValueError) as exc:
            ap.error(f"--reference {item}: {exc}")
    summary = read_summary(ap, args.summary, series,
                           "no gait in its rows (its trials were evaluated before evaluations measured the gait)")
    cmd = " ".join(["python analysis/plot_gait_map.py", *(sys.argv[1:] if argv is None else argv)])
    print(f"wrote {plot(summary, args.out, cmd, refs)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
