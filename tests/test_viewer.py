"""The live viewer, headless: SDL's dummy video driver draws off-screen.  analysis/play.py with
scripted keys (pause, one step, new course, LiDAR fan, policy switch) and a screenshot checked
for the robot's and the rays' pixels; render_mode="human" on the Gymnasium env; the one-line
hint without a display."""
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from taichi_quad.envs.render import BODY, RAY_HIT
from taichi_quad.envs.viewer import ViewerUnavailable, Window

ROOT = Path(__file__).resolve().parents[1]
pytest.importorskip("pygame")
pytestmark = pytest.mark.usefixtures("f32")


def _count(img, color):
    return int(np.all(img[..., :3] == color, axis=-1).sum())


def _no_display_env():
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}
    return env


def test_play_runs_headless_with_keys_and_a_screenshot(tmp_path):
    shot = tmp_path / "shot.png"
    env = dict(_no_display_env(), SDL_VIDEODRIVER="dummy")
    # every policy in policies/, drs first: p cycles through them and back to drs
    names = ["drs"] + sorted(f.stem for f in (ROOT / "policies").glob("*.pt") if f.stem != "drs")
    cycle = ",".join(f"{40 + i}:p" for i in range(len(names) - 1))
    frames = 40 + len(names) + 10
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "play.py"), "--max-frames", str(frames), "--fps", "0",
                        "--script", f"5:l,8:space,10:right,12:space,20:p,30:r,35:l,{cycle}", "--screenshot", str(shot)],
                       capture_output=True, text=True, timeout=300, cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    log = r.stdout
    for line in (f"policies: {', '.join(names)}", "lidar fan off", "paused", "one step", "running",
                 f"policy {names[1]}", "new course (seed 1)", "lidar fan on",
                 *(f"policy {n}" for n in names[2:]), "policy drs", f"{frames} frames"):
        assert line in log, (line, log)
    assert log.index(f"policy {names[-1]}") < log.rindex("policy drs")  # back to drs at the end
    import pygame

    img = pygame.surfarray.array3d(pygame.image.load(str(shot))).swapaxes(0, 1)
    assert img.shape == (450, 800, 3)
    assert _count(img, BODY) > 500  # the body, drawn in its colour
    assert _count(img, RAY_HIT) > 100  # the LiDAR fan is on again at the end


def test_play_runs_a_gait_prior_policy_on_its_prior():
    from taichi_quad.analysis.play import Player

    pl = Player([ROOT / "policies" / "drs.pt", ROOT / "policies" / "gait_gallop.pt"], rough=True, seed=0)
    assert pl.env.config.gait_prior == ""
    pl.press("p")
    assert pl.policy["name"] == "gait_gallop" and pl.env.config.gait_prior == "transverse_gallop"
    assert pl.env.config.course == pl.policies[0]["env"].config.course  # the first policy's course
    for _ in range(75):
        pl.advance()
    # on its prior it runs 19.5 m in 3 s at commit time; its residual taken as whole targets, 14.7 m
    assert pl.outcome == "" and pl.env.state()["q"][0, 0] > 17.0
    # the prior policy first: the others get envs without its prior (and without its reward's
    # touchdown term, which needs one)
    pl2 = Player([ROOT / "policies" / "gait_gallop.pt", ROOT / "policies" / "drs.pt"], rough=True, seed=0)
    pl2.press("p")
    assert pl2.policy["name"] == "drs" and pl2.env.config.gait_prior == "" and pl2.env.config.reward.touchdown_weight == 0


def test_play_without_display_gives_a_one_line_hint(tmp_path):
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "play.py")], capture_output=True, text=True,
                       timeout=120, cwd=tmp_path, env=_no_display_env())
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "analysis/video.py" in lines[0] and "display" in lines[0]
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "play.py"), "--script", "3:x"], capture_output=True,
                       text=True, timeout=120, cwd=tmp_path, env=_no_display_env())
    assert r.returncode == 2 and "--script" in r.stderr


def test_human_render_mode_shows_the_env(monkeypatch):
    monkeypatch.setenv("SDL_VIDEODRIVER", "dummy")
    env = gym.make("TaichiQuad-v0", render_mode="human", render_size=(320, 200))
    env.reset(seed=0)
    for _ in range(3):
        assert env.step(env.action_space.sample())[0].shape == (44,)
    win = env.unwrapped._vec._window
    assert win is not None and _count(win.pixels(), BODY) > 50
    env.close()
    monkeypatch.delenv("SDL_VIDEODRIVER")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    with pytest.raises(ViewerUnavailable, match="analysis/video.py"):
        Window(100, 100)
