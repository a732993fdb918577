"""Success against difficulty: one line per experiment of a sweep run with ``--eval-levels``,
with its 95 % t band over the training seeds (the vision benchmark's figure).

    python analysis/plot_levels.py experiments/sweeps/vision_d/summary.json --out figures/vision_levels.png
    python analysis/plot_levels.py experiments/sweeps/vision_d/summary.json \
        experiments/sweeps/vision_d16/summary.json --out figures/vision_levels.png   # several sweeps

Reads each sweep's ``summary.json`` (its ``levels``: mean and t half-width per difficulty) and
writes a 150 dpi PNG with two panels, success and falls, rough courses solid and flat dashed.
With several sweeps, every row is drawn; rows of one experiment in two sweeps are told apart
by their training length (env steps) in the legend.  The figure's footer names the sweeps,
their commits and machines, and the command.
"""
import argparse
import sys
from pathlib import Path

from taichi_quad.analysis.sweep_figure import merge, read_summary, save


def series(summary: dict, key: str):
    """{experiment: (d, mean, lo, hi)} of ``key`` (e.g. "rough_success_rate") over the levels."""
    out = {}
    for name, r in summary["rows"].items():
        lv = r.get("levels") or {}
        ds = sorted(lv, key=float)
        pts = [(float(d), lv[d][key]["mean"], lv[d][key]["ci95"]) for d in ds if lv[d][key]["mean"] is not None]
        if pts:
            d, m, h = zip(*pts)
            h = [0.0 if x is None else x for x in h]
            out[name] = (list(d), list(m), [a - b for a, b in zip(m, h)], [a + b for a, b in zip(m, h)])
    return out


def plot(summary: dict, out, command: str = "") -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4.6), sharex=True)
    colors = plt.get_cmap("tab10")
    names = list(summary["rows"])
    for ax, what, title in ((axes[0], "success_rate", "success"), (axes[1], "fall_rate", "falls")):
        for terrain, style in (("rough", "-"), ("flat", "--")):
            for name, (d, m, lo, hi) in series(summary, f"{terrain}_{what}").items():
                c = colors(names.index(name) % 10)
                # one legend entry per experiment (its rough line); flat is the same colour, dashed
                label = (f"{summary['rows'][name]['label']} ({len(summary['rows'][name]['seeds'])} seeds)"
                         if terrain == "rough" else None)
                ax.plot(d, [100 * x for x in m], style, color=c, marker="o", ms=3, label=label)
                if terrain == "rough":
                    ax.fill_between(d, [100 * x for x in lo], [100 * x for x in hi], color=c, alpha=0.15, lw=0)
        ax.set_xlabel("course difficulty d")
        ax.set_ylabel(f"{title} % (band: 95 % t over seeds)")
        ax.set_ylim(-2, 102)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, loc="lower left")
    sweeps = summary["sweep"].split(" + ")
    which = f"sweep {sweeps[0]}" if len(sweeps) == 1 else f"{len(sweeps)} sweeps (named below)"
    fig.suptitle(f"Success against difficulty, {which} (rough courses solid, flat dashed)")
    return save(fig, out, summary, command or "python analysis/plot_levels.py")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("summary", nargs="+", help="sweeps' summary.json files (run with --eval-levels)")
    ap.add_argument("--out", default="figures/levels.png")
    args = ap.parse_args(argv)
    summary = merge([read_summary(ap, p, lambda s: any(r.get("levels") for r in s.get("rows", {}).values()),
                                  "its trials were not evaluated per difficulty (run the sweep with --eval-levels)")
                     for p in args.summary])
    cmd = " ".join(["python analysis/plot_levels.py", *(sys.argv[1:] if argv is None else argv)])
    print(f"wrote {plot(summary, args.out, cmd)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
