"""Anticipation, shown: does a policy change its gait before an obstacle it sees?

    python analysis/anticipation.py policies/hard_drs.pt policies/hard_blind.pt --labels seeing blind

Runs ``--episodes`` deterministic episodes of each policy on fresh validation courses (seed
``--seed``, not the test set) of ``--course`` (default: challenging) and draws
``figures/anticipation.png``: the pass rate per gap width and per stump height (95 % Wilson
intervals), the take-off distance before a gap against its width (filled: crossed, hollow:
fell), and the mean stride against the distance of the footfall to the next gap and stump.
Writes the numbers, with the gait statistics (stride-period CV, duty factors, time within
0.05 rad of a joint limit), to ``--json`` (default figures/anticipation.json).
"""
import argparse
import json
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from taichi_quad.analysis import anticipation as an

COLORS = ("tab:blue", "tab:red", "tab:green", "tab:purple")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--labels", nargs="*", default=None)
    ap.add_argument("--course", default="challenging")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed", type=int, default=2**20 + 5000, help="course seed (validation range by default)")
    ap.add_argument("--flat", action="store_true")
    ap.add_argument("--out", default="figures/anticipation.png")
    ap.add_argument("--json", default="figures/anticipation.json")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    args = ap.parse_args(argv)
    labels = args.labels or [Path(p).stem for p in args.policies]
    if len(labels) != len(args.policies):
        ap.error("--labels: one per policy")
    for p in args.policies:
        if not Path(p).is_file():
            ap.error(f"policy file {p} does not exist")
    import taichi_quad as tq

    tq.init(args.arch)
    batches = []
    for p, lab in zip(args.policies, labels):
        print(f"{lab}: {args.episodes} episodes on {args.course} ...", flush=True)
        batches.append(an.collect(p, args.episodes, args.seed, not args.flat, args.course, label=lab))
    from taichi_quad.provenance import git_commit, machine

    command = "python analysis/anticipation.py " + " ".join(sys.argv[1:] if argv is None else argv)
    out = draw(batches, Path(args.out), args.course,
               footer=f"{command} | commit {git_commit()} | {machine()} | {time.strftime('%Y-%m-%d')}")
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, indent=1))
    for lab, o in out["policies"].items():
        g = o["gait"]
        print(f"{lab}: success {o['success_rate']:.2f}, falls {o['fall_rate']:.2f}; stride CV {g.get('stride_cv_median')}, "
              f"duty {np.round(g.get('duty_median', []), 2).tolist()}, max time at a limit {g.get('at_limit_max')}")
    print(f"wrote {args.out} and {args.json}")


def span(edges, sizes, max_bins: int = 10) -> np.ndarray:
    """The bin edges of ``edges`` from the last one at or below min(sizes) to the first at or
    above max(sizes), every k-th so that at most ``max_bins`` bins remain."""
    e = np.asarray(edges, float)
    if not len(sizes):
        return e[:2]
    lo = max(0, int(np.searchsorted(e, min(sizes), side="right")) - 1)
    hi = min(len(e) - 1, int(np.searchsorted(e, max(sizes), side="left")))
    e = e[lo:max(hi, lo + 1) + 1]
    k = int(np.ceil((len(e) - 1) / max_bins))
    return e[::k] if (len(e) - 1) % k == 0 else np.append(e[::k], e[::k][-1] + k * (e[1] - e[0]))


def draw(batches, path: Path, course: str, footer: str = "") -> dict:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(12, 8.5))
    res = dict(course=course, policies={})
    records = [an.obstacle_records(b) for b in batches]
    # bins of an.GAP_EDGES / STUMP_EDGES, spanning the obstacles met (any course preset)
    gap_edges, stump_edges = (span(edges, [r["size"] for recs in records for r in recs if r["kind"] == kind])
                              for kind, edges in (("gap", an.GAP_EDGES), ("stump", an.STUMP_EDGES)))
    for j, (b, recs) in enumerate(zip(batches, records)):
        col = COLORS[j % len(COLORS)]
        ff = an.footfalls(b)
        info = dict(episodes=len(b.terrains), success_rate=float(b.success.mean()), fall_rate=float(b.fell.mean()),
                    gait=an.gait_summary(b))
        for ax, kind, edges in ((axes[0, 0], "gap", gap_edges), (axes[0, 1], "stump", stump_edges)):
            rows = an.pass_rates(recs, kind, edges)
            info[f"{kind}_pass"] = rows
            mid = np.array([0.5 * (r["lo"] + r["hi"]) for r in rows])
            rate = np.array([r["rate"] for r in rows])
            lo = np.array([r["ci"][0] for r in rows])
            hi = np.array([r["ci"][1] for r in rows])
            off = (j - 0.5 * (len(batches) - 1)) * 0.04 * (edges[1] - edges[0]) / 0.5
            m = np.array([r["met"] > 0 for r in rows])
            ax.errorbar(mid[m] + off, 100 * rate[m], yerr=[100 * np.maximum(rate - lo, 0)[m], 100 * np.maximum(hi - rate, 0)[m]],
                        fmt="o-", color=col, capsize=3, label=b.label)
        gaps = [r for r in recs if r["kind"] == "gap" and np.isfinite(r["takeoff"])]
        ax = axes[1, 0]
        for passed, mk in ((True, "o"), (False, "x")):
            sel = [r for r in gaps if r["passed"] == passed]
            ax.scatter([r["size"] for r in sel], [r["takeoff"] for r in sel], s=12, marker=mk, color=col, alpha=0.6,
                       label=f"{b.label}, {'crossed' if passed else 'fell'}")
        info["takeoff"] = [dict(size=r["size"], takeoff=r["takeoff"], landing=r["landing"], passed=r["passed"])
                           for r in gaps]
        ax = axes[1, 1]
        bins = np.arange(-1.0, 16.01, 1.0)
        for kind, ls in (("gap", "-"), ("stump", "--")):
            sel = [f for f in ff if f["kind"] == kind]
            d = np.array([f["to_obstacle"] for f in sel])
            s = np.array([f["stride"] for f in sel])
            means = [float(s[(d >= a) & (d < c)].mean()) if ((d >= a) & (d < c)).sum() >= 10 else np.nan
                     for a, c in zip(bins[:-1], bins[1:])]
            info[f"stride_before_{kind}"] = dict(bins=bins.tolist(), mean_stride=means)
            ax.plot(0.5 * (bins[:-1] + bins[1:]), means, ls, color=col, marker=".", label=f"{b.label}, before a {kind}")
        res["policies"][b.label] = info
    axes[0, 0].set(xlabel="gap width (m)", ylabel="gaps crossed (%)", ylim=(-3, 103),
                   title="Gaps met that the robot got past (95 % Wilson interval)")
    axes[0, 1].set(xlabel="stump height (m)", ylabel="stumps crossed (%)", ylim=(-3, 103),
                   title="Stumps met that the robot got past")
    axes[1, 0].set(xlabel="gap width (m)", ylabel="take-off distance (m)",
                   title="Front feet's last contact before a gap: distance to its edge")
    axes[1, 1].set(xlabel="distance of the footfall to the obstacle's near edge (m)", ylabel="mean stride (m)",
                   title="Stride (same foot) approaching an obstacle")
    axes[1, 1].invert_xaxis()
    for ax in axes.flat:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(f"Anticipation on the {course} course ({len(batches[0].terrains)} validation courses per policy)")
    fig.tight_layout(rect=(0, 0.035, 1, 1))
    if footer:
        fig.text(0.01, 0.004, "\n".join(textwrap.wrap(footer, 190)), fontsize=7, color="0.35")
    res["footer"] = footer
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return res


if __name__ == "__main__":
    main()
