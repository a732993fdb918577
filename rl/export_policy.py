"""Export a policy from a training checkpoint (or an exported policy file).

    python rl/export_policy.py runs/drs_long/checkpoints/last.pt policies/drs.pt \\
        [--eval experiments/drs_long/eval.json]              # taichi_quad's own format
    python rl/export_policy.py policies/drs.pt drs.onnx --format onnx
    python rl/export_policy.py policies/drs.pt drs_ts.pt --format torchscript

``--format pt`` (default): config, networks and observation normaliser (~0.6 MB instead of ~5 MB
with optimiser and env state); ``rl/evaluate.py``, ``analysis/*`` and
``tests/test_shipped_policy.py`` load it like a checkpoint; ``--resume`` refuses it. ``--eval``
stores that evaluation's JSON in its metadata.

``--format onnx`` / ``torchscript``: the deterministic policy for deployment, the observation
normaliser folded in: input ``obs`` (batch, 44) float32 raw observations, output ``action``
(batch, 8) float32 in [-1, 1]; ONNX opset 18 in one file (needs ``pip install -e '.[export]'``).
See ``taichi_quad/rl/export.py`` and docs/training.md.
"""
import argparse
import json
from pathlib import Path

from taichi_quad.rl.export import FORMATS, export


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("out")
    ap.add_argument("--format", default="pt", choices=FORMATS)
    ap.add_argument("--eval", default="", help="evaluation JSON to store with the policy (--format pt)")
    args = ap.parse_args(argv)
    meta = {}
    if args.eval:
        if args.format != "pt":
            ap.error("--eval is stored only in --format pt files")
        meta["evaluation"] = json.loads(Path(args.eval).read_text())
    out = export(args.checkpoint, args.out, args.format, **meta)
    print(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB, format {args.format})")


if __name__ == "__main__":
    main()
