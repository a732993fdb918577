"""The custom-terrain example runs headless and writes its figure."""
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_custom_terrain_example_runs(tmp_path):
    out = tmp_path / "scene.png"
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "custom_terrain.py"), "--out", str(out)],
                       capture_output=True, text=True, timeout=300, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "env 0 (primitives)" in r.stdout and "env 1 (arrays)" in r.stdout
    assert out.stat().st_size > 20_000


def test_record_video_writes_mp4_and_gif(tmp_path):
    mp4, gif = tmp_path / "run.mp4", tmp_path / "run.gif"
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "record_video.py"), "--steps", "12", "--policy", "random",
                        "--mp4", str(mp4), "--gif", str(gif)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    import imageio.v2 as imageio

    frames = imageio.mimread(str(gif))
    assert len(frames) >= 5 and frames[0].shape[:2] == (400, 600)
    assert mp4.stat().st_size > 5_000


def test_diff_sysid_example_reduces_the_loss(tmp_path):
    out = tmp_path / "sysid.png"
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, str(ROOT / "examples" / "diff_sysid.py"), "--robots", "2", "--substeps", "200",
                        "--iterations", "8", "--out", str(out)], capture_output=True, text=True, timeout=600, env=env,
                       cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    losses = [float(line.split("loss")[1].split()[0]) for line in r.stdout.splitlines() if line.startswith("iter")]
    assert len(losses) >= 2 and losses[-1] < 0.5 * losses[0], r.stdout
    assert out.stat().st_size > 20_000
