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
