"""Training logs as arrays: a run's per-iteration ``metrics.jsonl`` or ``train.csv``, and
trailing-window smoothing (for ``analysis/plot_training.py`` and the experiment scripts)."""
import csv
import json
from pathlib import Path

import numpy as np


def load_log(path) -> dict:
    """Columns of a run's per-iteration log as float arrays (missing values NaN)."""
    p = Path(path)
    if p.is_dir():
        cand = [p / "metrics.jsonl", p / "train.csv"]
        p = next((c for c in cand if c.exists()), None)
        if p is None:
            raise SystemExit(f"error: {path} holds neither metrics.jsonl nor train.csv")
    if not p.exists():
        raise SystemExit(f"error: {p} does not exist")
    if p.suffix == ".jsonl":
        rows = [json.loads(line) for line in p.read_text().splitlines() if line.strip()]
    else:
        rows = list(csv.DictReader(open(p)))
    if not rows:
        raise SystemExit(f"error: {p} is empty")
    keys = list(dict.fromkeys(k for r in rows for k in r))
    out = {}
    for k in keys:
        vals = []
        for r in rows:
            v = r.get(k)
            try:
                vals.append(float(v) if v not in (None, "") else np.nan)
            except (TypeError, ValueError):
                vals.append(np.nan)
        out[k] = np.array(vals)
    name = p.parent.name
    out["_name"] = name
    return out


def smooth(y, w):
    """Moving average, min and max over a trailing window of ``w`` points (NaNs skipped)."""
    y = np.asarray(y, float)
    n = len(y)
    mean, lo, hi = np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan)
    for i in range(n):
        seg = y[max(0, i - w + 1): i + 1]
        seg = seg[np.isfinite(seg)]
        if len(seg):
            mean[i], lo[i], hi[i] = seg.mean(), seg.min(), seg.max()
    return mean, lo, hi
