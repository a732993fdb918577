"""Video of a policy run through the env's renderer: mp4 and/or gif (imageio).

    python analysis/video.py                                  # the shipped DRS policy, rough course
    python analysis/video.py --policy runs/x/checkpoints/last.pt --seed 4 --flat --gif ''
    python analysis/video.py --policy random --steps 100

``--policy``: an exported policy, a checkpoint, or ``random`` / ``stand``.  The course is the first
from ``--seed`` upwards with a gap and a stump (``--any-course`` to take it as it comes).  The
episode runs until it ends (success, fall, time limit) or for ``--steps``.
"""
import argparse
from pathlib import Path

from taichi_quad.analysis.rollout import BUILTIN, add_episode_args
from taichi_quad.analysis.video import record, write


def main(argv=None):
    ap = add_episode_args(argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter),
                          steps_help="at most this many steps (0: until the episode ends)")
    ap.add_argument("--size", type=int, nargs=2, default=[600, 400], metavar=("W", "H"))
    ap.add_argument("--mp4", default="figures/policy.mp4", help="'' to skip")
    ap.add_argument("--gif", default="figures/policy.gif", help="'' to skip")
    args = ap.parse_args(argv)
    if args.steps < 0:
        ap.error("--steps must be >= 0")
    if args.policy not in BUILTIN and not Path(args.policy).exists():
        ap.error(f"policy file {args.policy} does not exist")
    import taichi_quad as tq

    tq.init(args.arch)
    frames, outcome, seed = record(args.policy, args.seed, not args.flat, args.steps, args.size, args.any_course,
                                   course=args.course)
    print(f"{len(frames)} frames (course seed {seed}): {outcome}")
    write(frames, args.mp4, args.gif, gif_half_size=True)


if __name__ == "__main__":
    main()
