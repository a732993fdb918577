"""Record a video of one env through the env's renderer (mp4 and/or gif, via imageio).

    python examples/record_video.py [--steps 250] [--policy random|stand|sine] [--flat]
                                    [--mp4 videos/run.mp4] [--gif videos/run.gif] [--seed 0]

This example drives the env API directly with simple built-in controllers; for a trained
policy (checkpoint or ``policies/*.pt``) use ``python analysis/video.py --policy ...``.
"""
import argparse
import time

import numpy as np

import taichi_quad as tq
from taichi_quad.analysis.video import write


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    ap.add_argument("--steps", type=int, default=250)
    ap.add_argument("--policy", default="sine", choices=["random", "stand", "sine"])
    ap.add_argument("--flat", action="store_true", help="flat course instead of rough")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--size", type=int, nargs=2, default=[600, 400], metavar=("W", "H"))
    ap.add_argument("--mp4", default="videos/run.mp4", help="'' to skip")
    ap.add_argument("--gif", default="videos/run.gif", help="'' to skip")
    args = ap.parse_args()
    if args.steps < 1:
        ap.error("--steps must be >= 1")

    tq.init(args.arch)
    env = tq.QuadVecEnv(num_envs=1, rough=not args.flat, render_mode="rgb_array", render_size=tuple(args.size),
                        autoreset=False)
    env.reset(seed=args.seed)
    rng = np.random.default_rng(args.seed)
    stance = env.stance_action
    frames = [env.frame(0)]
    t_render = 0.0
    for t in range(args.steps):
        if args.policy == "random":
            a = rng.uniform(-1, 1, tq.N_JOINTS)
        elif args.policy == "stand":
            a = stance
        else:  # a crude 2 Hz bound
            ph = 2 * np.pi * 2.0 * t * 0.04
            a = stance.copy()
            a[0::2] += 0.35 * np.array([np.sin(ph), np.sin(ph), np.sin(ph + np.pi), np.sin(ph + np.pi)])
            a[1::2] += 0.25 * np.array([np.cos(ph), np.cos(ph), np.cos(ph + np.pi), np.cos(ph + np.pi)])
        _, r, term, trunc, info = env.step(np.clip(a, -1, 1)[None].astype(np.float32))
        t0 = time.perf_counter()
        frames.append(env.frame(0))
        t_render += time.perf_counter() - t0
        if term[0] or trunc[0]:
            why = "fell" if info["fell"][0] else "success" if info["success"][0] else "time limit"
            print(f"episode ended at step {t + 1}: {why}, x = {info['x'][0]:.1f} m")
            break
    print(f"{len(frames)} frames, render {len(frames) / max(t_render, 1e-9):.0f} frames/s")
    write(frames, args.mp4, args.gif)  # gif at 12.5 frames/s keeps it small


if __name__ == "__main__":
    main()
