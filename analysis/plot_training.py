"""Training curves of one or more runs, overlaid (the paper's Fig. 5, plus success and falls).

    python analysis/plot_training.py                                   # every experiments/*/train.csv
    python analysis/plot_training.py runs/a experiments/exp5_drs/train.csv --out figures/training.png
    python analysis/plot_training.py --x wall                          # against wall-clock minutes

Each argument is a run folder (with ``metrics.jsonl``), a ``metrics.jsonl`` or a ``train.csv``
(``experiments/run.py`` writes them).  Panels: mean episode return (raw per iteration, a
moving average, and the min-max band over the averaging window), policy entropy, success rate
and fall rate of the episodes finished in the recent window, all against env steps (or
wall-clock).  150 dpi PNG.
"""
import argparse
import sys
from pathlib import Path

import numpy as np

from taichi_quad.analysis.training import load_log, smooth

ROOT = Path(__file__).resolve().parents[1]
DPI = 150


def plot(logs, out, x="steps", window=10):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(13, 8), sharex=True)
    colors = plt.get_cmap("tab10" if len(logs) <= 10 else "tab20")
    for i, L in enumerate(logs):
        c = colors(i % colors.N)
        if x == "wall" and np.isfinite(L.get("wall_s", [np.nan])).any():
            xs, xlabel = L["wall_s"] / 60.0, "wall-clock (min)"
        else:
            xs, xlabel = L["global_step"] / 1e6, "env steps (millions)"
        ret = L.get("episode_return", np.full(len(xs), np.nan))
        m, lo, hi = smooth(ret, window)
        ax = axes[0, 0]
        ax.plot(xs, ret, color=c, lw=0.5, alpha=0.35)
        ax.fill_between(xs, lo, hi, color=c, alpha=0.12, lw=0)
        ax.plot(xs, m, color=c, lw=1.8, label=L["_name"])
        if "entropy" in L:
            axes[0, 1].plot(xs, L["entropy"], color=c, lw=1.5)
        for ax, k in ((axes[1, 0], "success_rate"), (axes[1, 1], "fall_rate")):
            if k in L:
                ax.plot(xs, 100 * smooth(L[k], window)[0], color=c, lw=1.5)
    axes[0, 0].set_ylabel("mean episode return")
    axes[0, 0].set_title(f"Return: raw (thin), {window}-iteration mean (thick), min-max band", fontsize=10)
    axes[0, 0].legend(fontsize=8, loc="lower right")
    axes[0, 1].set_ylabel("policy entropy (nats)")
    axes[0, 1].set_title("Entropy of the action distribution", fontsize=10)
    axes[1, 0].set_ylabel("success rate (%)")
    axes[1, 0].set_title("Training episodes that crossed the course (stochastic policy)", fontsize=10)
    axes[1, 1].set_ylabel("fall rate (%)")
    axes[1, 1].set_title("Training episodes that ended in a fall", fontsize=10)
    for ax in axes.flat:
        ax.grid(alpha=0.3)
    for ax in axes[1]:
        ax.set_xlabel(xlabel)
        ax.set_ylim(-2, 102)
    fig.tight_layout()
    Path(out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    plt.close(fig)
    return Path(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("logs", nargs="*")
    ap.add_argument("--x", choices=["steps", "wall"], default="steps")
    ap.add_argument("--window", type=int, default=10)
    ap.add_argument("--out", default="figures/training.png")
    args = ap.parse_args(argv)
    paths = args.logs or sorted(str(p) for p in (ROOT / "experiments").glob("*/train.csv"))
    if not paths:
        ap.error("no logs given and no experiments/*/train.csv found")
    if args.window < 1:
        ap.error("--window must be >= 1")
    logs = [load_log(p) for p in paths]
    print(f"wrote {plot(logs, args.out, args.x, args.window)} ({len(logs)} runs)")


if __name__ == "__main__":
    sys.exit(main())
