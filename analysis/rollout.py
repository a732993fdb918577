"""Collect one episode of a policy on a course and save it as ``.npz`` (plots read these files,
so collecting and plotting are separate and rollouts are reused).

    python analysis/rollout.py [--policy policies/drs.pt|random|stand] [--seed 0] [--flat]
                               [--out figures/rollouts/drs_seed0.npz]

``--policy``: an exported policy (``policies/*.pt``) or a training checkpoint
(``runs/<name>/checkpoints/*.pt``), or a built-in ``random`` / ``stand`` controller.  The
course is the first one from ``--seed`` upwards that holds at least one gap and one stump
(``--any-course`` to take the first course as it comes).  The arrays in the file are listed in
``taichi_quad.analysis.rollout``.
"""
import argparse
from pathlib import Path

from taichi_quad.analysis.rollout import add_episode_args, collect, save


def main(argv=None):
    ap = add_episode_args(argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter))
    ap.add_argument("--out", default="")
    args = ap.parse_args(argv)
    import taichi_quad as tq

    tq.init(args.arch)
    res = collect(args.policy, args.seed, not args.flat, args.any_course, args.steps, course=args.course)
    out = args.out or f"figures/rollouts/{Path(args.policy).stem}_seed{res['seed']}.npz"
    save(res, out)
    print(f"{res['outcome']} after {len(res['action'])} steps, x = {res['q'][-1, 0]:.1f} m; wrote {out}")


if __name__ == "__main__":
    main()
