"""Video of an episode through the env's renderer, and the one mp4 / gif writer (imageio)."""
from pathlib import Path

from . import rollout as ro


def record(policy, seed=0, rough=True, steps=0, size=(600, 400), any_course=False, course=""):
    """Frames (list of (H, W, 3) uint8), the outcome and the course seed of one deterministic
    episode of ``policy`` (a checkpoint, an exported policy, or ``random`` / ``stand``)."""
    ctl = ro.Controller(policy, seed)
    env, obs, s = ro.open_course(ctl, seed, rough, any_course, course=course, render_mode="rgb_array",
                                 render_size=tuple(size))
    frames = [env.frame(0)]
    outcome = "stopped"
    for _ in range(steps or env.config.max_episode_steps):
        obs, r, term, trunc, info = env.step(ctl.act(obs))
        frames.append(env.frame(0))
        if term[0] or trunc[0]:
            outcome = "fell" if info["fell"][0] else "success" if info["success"][0] else "time limit"
            break
    env.close()
    return frames, outcome, s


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
