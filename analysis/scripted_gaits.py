"""What a footfall pattern costs this robot, forced open loop: Hildebrand's patterns (walk, trot,
pace, bound, half-bound, transverse and rotary gallop, pronk) as scripted joint targets over a
grid of stride frequencies, duty factors and hip / knee amplitudes, one robot per setting, on
flat ground (taichi_quad/analysis/scripted.py says how the targets are made).

    python analysis/scripted_gaits.py                        # the grid below, ~2 min on 2 cores
    python analysis/scripted_gaits.py --freqs 1 2 --hip-amps 0.3 --knee-amps 0.6 --seconds 6

Each robot is measured as every evaluation measures a policy (speed, Froude number, cost of
transport, stride CV and the gait the classifier names from the footfalls it sees), after
``--settle`` seconds.  Writes ``--json`` (default experiments/scripted_gaits/results.json: per
pattern the runs that stayed up and moved, how many the classifier named as the pattern forced,
the cheapest of those that held it and the cheapest of all; and every run) and ``--out``
(figures/scripted_gaits.png: cost of transport against speed, filled where the footfalls held
the pattern forced, with the shipped progress policy's median for reference).
"""
import argparse
import json
import sys
import textwrap
import time
from pathlib import Path

import numpy as np

from taichi_quad.analysis import scripted as sc
from taichi_quad.analysis.gait import PATTERNS


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--patterns", nargs="+", default=list(PATTERNS), help=f"of: {', '.join(PATTERNS)}")
    ap.add_argument("--freqs", type=float, nargs="+", default=[0.6, 0.9, 1.2, 1.6, 2.0, 2.5, 3.0], help="Hz")
    ap.add_argument("--duties", type=float, nargs="*", default=[0.5],
                    help="stance fractions tried besides each pattern's own")
    ap.add_argument("--hip-amps", type=float, nargs="+", default=[0.15, 0.3, 0.45, 0.6], help="rad")
    ap.add_argument("--knee-amps", type=float, nargs="+", default=[0.3, 0.6, 0.9], help="rad")
    ap.add_argument("--seconds", type=float, default=12.0)
    ap.add_argument("--settle", type=float, default=3.0, help="s left out at the start of every run")
    ap.add_argument("--min-speed", type=float, default=0.5, help="m/s: slower runs do not count as moving")
    ap.add_argument("--fast", type=float, default=4.0, help="m/s: also report the cheapest held run at least this fast")
    ap.add_argument("--reference", default="experiments/vision_controls/hard_baseline.json",
                    help="an evaluation JSON whose d = 0 flat gait median is drawn for reference ('' for none)")
    ap.add_argument("--json", default="experiments/scripted_gaits/results.json")
    ap.add_argument("--out", default="figures/scripted_gaits.png")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    args = ap.parse_args(argv)
    if args.seconds - args.settle < 2.0:
        ap.error("--seconds: must leave at least 2 s after --settle to measure a gait")
    try:
        params = sc.grid(args.patterns, args.freqs, [None] + args.duties, args.hip_amps, args.knee_amps)
    except ValueError as exc:
        ap.error(str(exc))
    import taichi_quad as tq
    from taichi_quad.provenance import git_commit, machine

    tq.init(args.arch)
    n = len(params["freq"])
    print(f"{n} scripted robots, {args.seconds:g} s each ...", flush=True)
    t0 = time.time()

    def progress(t, steps):
        if t % 50 == 0 or t == steps:
            print(f"  step {t}/{steps} ({time.time() - t0:.0f} s)", flush=True)

    res = sc.run(params, seconds=args.seconds, settle_s=args.settle, progress=progress)
    best = sc.best_per_pattern(params, res, min_speed=args.min_speed, fast=args.fast)
    command = "python analysis/scripted_gaits.py " + " ".join(sys.argv[1:] if argv is None else argv)
    ref = reference(args.reference)
    out = dict(command=command.strip(), commit=git_commit(), machine=machine(), date=time.strftime("%Y-%m-%d"),
               seconds=args.seconds, settle_s=args.settle, min_speed=args.min_speed, robots=n,
               mass=res["mass"], leg_length=res["leg_length"], patterns=best, reference=ref,
               runs=[dict(pattern=str(params["pattern"][i]), **{k: float(params[k][i]) for k in sc.KEYS},
                          fell=bool(res["fell"][i]), gait=_scalars(res["gait"][i])) for i in range(n)])
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps(out, default=float) + "\n")
    draw(out, Path(args.out))
    for p, r in best.items():
        line = f"{p:18s} moving {r['moving']:3d}/{r['runs']}, held {r['named_as_forced']:3d}"
        for what, key in (("cheapest held", "best_held"), (f"at >= {args.fast:g} m/s", "best_held_fast")):
            b = r[key]
            line += f"; {what}: " + (f"CoT {b['cost_of_transport']:.2f} at {b['speed']:.2f} m/s (Fr {b['froude']:.2f})"
                                     if b else "none")
        print(line)
    print(f"wrote {args.json} and {args.out} ({time.time() - t0:.0f} s)")
    return 0


def _scalars(g):
    """A run's gait record without its per-leg lists (phases, duties, stride lengths)."""
    return None if g is None else {k: (round(v, 5) if isinstance(v, float) else v) for k, v in g.items()
                                   if not isinstance(v, (list, tuple))}


def reference(path: str):
    """The d = 0 flat-course gait medians of an evaluation JSON (``rl/evaluate.py --levels``), or None."""
    if not path or not Path(path).is_file():
        return None
    d = json.loads(Path(path).read_text())
    g = ((d.get("levels") or {}).get("0") or d).get("flat", {}).get("gait") or {}
    if g.get("speed_median") is None:
        return None
    return dict(source=path, speed=g["speed_median"], cost_of_transport=g["cost_of_transport_median"],
                froude=g.get("froude_median"), gait=g.get("dominant_gait"), stride_cv=g.get("stride_cv_median"))


def draw(out: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (ax, bx) = plt.subplots(1, 2, figsize=(13, 5.2), gridspec_kw=dict(width_ratios=(1.5, 1)))
    cmap = plt.get_cmap("tab10")
    names = list(out["patterns"])
    for j, p in enumerate(names):
        runs = [r for r in out["runs"] if r["pattern"] == p and not r["fell"] and r["gait"]
                and r["gait"]["speed"] >= out["min_speed"] and np.isfinite(r["gait"]["cost_of_transport"])]
        for held in (False, True):
            sel = [r for r in runs if (r["gait"]["gait"] == p) == held]
            ax.scatter([r["gait"]["speed"] for r in sel], [r["gait"]["cost_of_transport"] for r in sel], s=22 if held else 9,
                       color=cmap(j % 10), alpha=0.9 if held else 0.35, marker="o" if held else ".",
                       edgecolors="k" if held else "none", linewidths=0.5,
                       label=f"{p} ({out['patterns'][p]['named_as_forced']} held)" if held else None)
    ref = out.get("reference")
    if ref:
        ax.scatter([ref["speed"]], [ref["cost_of_transport"]], marker="*", s=180, color="k",
                   label=f"policy {Path(ref['source']).stem} (median, flat d = 0)")
    ax.set(xlabel="speed (m/s)", ylabel="cost of transport", yscale="log",
           title="Scripted footfall patterns on flat ground: filled = the footfalls held the pattern")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=7, loc="upper right")
    y = np.arange(len(names))
    moving = [out["patterns"][p]["moving"] / out["patterns"][p]["runs"] for p in names]
    held = [out["patterns"][p]["named_as_forced"] / out["patterns"][p]["runs"] for p in names]
    bx.barh(y + 0.2, [100 * m for m in moving], 0.4, color="0.7", label="stayed up and moved")
    bx.barh(y - 0.2, [100 * h for h in held], 0.4, color=[cmap(j % 10) for j in range(len(names))],
            label="footfalls named as the pattern forced")
    bx.set_yticks(y, names)
    bx.invert_yaxis()
    bx.set(xlabel=f"% of the {out['patterns'][names[0]]['runs']} settings per pattern", xlim=(0, 100),
           title="How often the pattern held")
    bx.legend(fontsize=7, loc="lower right")
    bx.grid(alpha=0.3, axis="x")
    fig.suptitle(f"{out['robots']} scripted robots, {out['seconds']:g} s each, measured after {out['settle_s']:g} s")
    fig.tight_layout(rect=(0, 0.04, 1, 0.96))
    foot = f"{out['command']} | commit {out['commit']} | {out['machine']} | {out['date']}"
    fig.text(0.01, 0.005, "\n".join(textwrap.wrap(foot, 200)), fontsize=6.5, color="0.35")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
