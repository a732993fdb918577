"""Would averaging a run's last checkpoints steady its deterministic policy? For each seed of a
experiments/time_to_success.py run folder and each ``--at`` time: the uniform average of the weights
of the last ``--last`` checkpoints written by then (the newest one's observation normaliser),
evaluated like that bench's thresholds (500 rough + 500 flat validation courses).

    python experiments/checkpoint_average.py --work runs/time_to_success --seeds 0 1 2 --last 4

Compare with the single newest checkpoint in that run's bench/results/time_to_success*.json.
"""
import argparse
import json
import sys
from pathlib import Path

import torch

from taichi_quad.lab import time_to_success as tts


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--work", required=True, help="a experiments/time_to_success.py --work folder (seed<S>/ runs)")
    ap.add_argument("--seeds", type=int, nargs="+", required=True)
    ap.add_argument("--last", type=int, default=4, help="how many checkpoints to average")
    ap.add_argument("--at", type=float, nargs="+", default=[2.5, 5.0], help="minutes")
    ap.add_argument("--episodes", type=int, default=500)
    ap.add_argument("--out", default="", help="result JSON (default: print only)")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    args = ap.parse_args(argv)
    if args.last < 1 or args.episodes < 1:
        ap.error("--last and --episodes must be >= 1")
    import taichi_quad as tq
    from taichi_quad.provenance import provenance
    from taichi_quad.rl.evaluate import load_policy

    tq.init(args.arch)
    out = dict(provenance(), argv=" ".join(sys.argv[1:] if argv is None else argv), rows=[])
    for seed in args.seeds:
        ckpts = tts.checkpoints(Path(args.work) / f"seed{seed}")
        for mins in args.at:
            use = [c for c in ckpts if c[1] <= 60 * mins][-args.last:]
            if not use:
                print(f"seed {seed}: no checkpoint by {mins} min")
                continue
            cfg, model, norm = load_policy(use[-1][3])
            sds = [torch.load(c[3], map_location="cpu", weights_only=False)["model"] for c in use]
            model.load_state_dict({k: sum(sd[k].float() for sd in sds) / len(sds) for k in sds[0]})
            row = dict(seed=seed, at_minutes=mins, iterations=[c[0] for c in use],
                       **tts.evaluate_model(cfg, model, norm, args.episodes))
            out["rows"].append(row)
            print(json.dumps(row), flush=True)
    if args.out:
        Path(args.out).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
