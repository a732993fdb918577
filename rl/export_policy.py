"""Export the inference part of a training checkpoint (config, networks, observation
normaliser; ~0.6 MB instead of ~5 MB with optimiser and env state) for shipping.

    python rl/export_policy.py runs/drs_long/checkpoints/last.pt policies/drs.pt \\
        [--eval experiments/drs_long/eval.json]

``rl/evaluate.py``, ``analysis/*`` and ``tests/test_shipped_policy.py`` load the result like a
checkpoint; ``--resume`` refuses it (no optimiser state).  ``--eval`` stores that evaluation's
JSON in the file's metadata.
"""
import argparse
import json
from pathlib import Path

from taichi_quad.rl.checkpoint import export_policy


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("out")
    ap.add_argument("--eval", default="", help="evaluation JSON to store with the policy")
    args = ap.parse_args(argv)
    meta = {}
    if args.eval:
        meta["evaluation"] = json.loads(Path(args.eval).read_text())
    out = export_policy(args.checkpoint, args.out, **meta)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
