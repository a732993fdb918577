"""What the sweep figures (``analysis/plot_levels.py``, ``plot_obstacles.py``, ``plot_gait_map.py``)
share: reading a sweep's ``summary.json`` with a clear error, merging several sweeps' summaries,
and the provenance footer and saving."""
import json
from pathlib import Path

DPI = 150


def read_summary(ap, path, has, missing: str) -> dict:
    """The summary at ``path``, or ``ap.error`` (exit 2) if there is none or ``has(summary)`` is
    false (``missing``: what the message says is absent)."""
    p = Path(path)
    if not p.is_file():
        ap.error(f"{p}: no such summary")
    summary = json.loads(p.read_text())
    if not has(summary):
        ap.error(f"{p}: {missing}")
    return summary


def save(fig, out, summary: dict, command: str) -> Path:
    """The footer (the command, the sweep's commit, machine and date; "PARTIAL" while trials are
    unfinished), then ``out`` as a PNG."""
    import matplotlib.pyplot as plt

    import textwrap

    partial = "" if summary.get("complete", True) else " | PARTIAL: some trials unfinished"
    foot = textwrap.wrap(f"{command} | commit {summary['commit']} | {summary['machine']} | {summary['date'][:10]}"
                         f"{partial}", 220)
    fig.text(0.01, 0.005, "\n".join(foot), fontsize=6, color="0.4")
    fig.tight_layout(rect=(0, 0.02 + 0.018 * len(foot), 1, 0.95))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI)
    plt.close(fig)
    return out


def merge(summaries: list) -> dict:
    """One summary of the rows of several sweeps' summaries, keyed ``<sweep>/<experiment>``;
    where an experiment stands in more than one, its label names its training length.  The
    provenance fields join those of every sweep."""
    if len(summaries) == 1:
        return summaries[0]
    count = {}
    for s in summaries:
        for name in s["rows"]:
            count[name] = count.get(name, 0) + 1
    rows = {}
    for s in summaries:
        for name, r in s["rows"].items():
            r = dict(r)
            steps = (r.get("global_step") or {}).get("mean")
            if count[name] > 1 and steps:
                r["label"] = f"{r['label']}, {steps / 1e6:.0f} M steps"
            rows[f"{s['sweep']}/{name}"] = r

    def joined(key):
        out = []
        for s in summaries:
            for v in str(s.get(key, "")).split(", "):
                if v and v not in out:
                    out.append(v)
        return ", ".join(out)

    return dict(summaries[0], rows=rows, sweep=" + ".join(s["sweep"] for s in summaries), commit=joined("commit"),
                machine=joined("machine"), date=max(s["date"] for s in summaries),
                complete=all(s.get("complete", True) for s in summaries))
