"""What the sweep figures (``analysis/plot_levels.py``, ``plot_obstacles.py``, ``plot_gait_map.py``)
share: reading a sweep's ``summary.json`` with a clear error, and the provenance footer and
saving."""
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
