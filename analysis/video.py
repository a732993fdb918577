"""Video of a policy run through the env's renderer: mp4 and/or gif (imageio).

    python analysis/video.py                                  # the shipped DRS policy, rough course
    python analysis/video.py --policy runs/x/checkpoints/last.pt --seed 4 --flat --gif ''
    python analysis/video.py --policy random --steps 100

``--policy``: an exported policy, a checkpoint, or ``random`` / ``stand``.  The course is the first
from ``--seed`` upwards with a gap and a stump (``--any-course`` to take it as it comes).  The
episode runs until it ends (success, fall, time limit) or for ``--steps``.
"""
import argparse
import sys
from pathlib import Path


ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "analysis"))
import rollout as ro  # noqa: E402


def record(policy, seed=0, rough=True, steps=0, size=(600, 400), any_course=False):
    """Frames (list of (H, W, 3) uint8) and the outcome of one deterministic episode."""
    ctl = ro.Controller(policy, seed)
    env, obs, s = ro.open_course(ctl, seed, rough, any_course, render_mode="rgb_array", render_size=tuple(size))
    frames = [env.render()]
    outcome = "stopped"
    for _ in range(steps or env.config.max_episode_steps):
        obs, r, term, trunc, info = env.step(ctl.act(obs))
        frames.append(env.render())
        if term[0] or trunc[0]:
            outcome = "fell" if info["fell"][0] else "success" if info["success"][0] else "time limit"
            break
    env.close()
    return frames, outcome, s


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default=str(ro.SHIPPED))
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--flat", action="store_true")
    ap.add_argument("--any-course", action="store_true")
    ap.add_argument("--steps", type=int, default=0, help="at most this many steps (0: until the episode ends)")
    ap.add_argument("--size", type=int, nargs=2, default=[600, 400], metavar=("W", "H"))
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    ap.add_argument("--mp4", default="figures/policy.mp4", help="'' to skip")
    ap.add_argument("--gif", default="figures/policy.gif", help="'' to skip")
    args = ap.parse_args(argv)
    if args.steps < 0:
        ap.error("--steps must be >= 0")
    if args.policy not in ro.BUILTIN and not Path(args.policy).exists():
        ap.error(f"policy file {args.policy} does not exist")
    import taichi_quad as tq

    tq.init(args.arch)
    frames, outcome, seed = record(args.policy, args.seed, not args.flat, args.steps, args.size, args.any_course)
    print(f"{len(frames)} frames (course seed {seed}): {outcome}")
    write(frames, args.mp4, args.gif, gif_half_size=True)


def write(frames, mp4="", gif="", gif_half_size=False):
    """Write 25 fps frames as mp4 and/or gif (every 2nd frame: 12.5 fps; optionally half size)."""
    import imageio.v2 as imageio

    if mp4:
        Path(mp4).parent.mkdir(parents=True, exist_ok=True)
        imageio.mimwrite(mp4, frames, fps=25, macro_block_size=8)
        print(f"wrote {mp4}")
    if gif:
        Path(gif).parent.mkdir(parents=True, exist_ok=True)
        imageio.mimwrite(gif, [f[::2, ::2] if gif_half_size else f for f in frames[::2]], duration=80, loop=0)
        print(f"wrote {gif}")


if __name__ == "__main__":
    main()
