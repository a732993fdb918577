"""The soak benchmark, short (256 envs x 80 steps = 2 x 10^4 env-steps of bang-bang, far
out-of-range and random actions): no NaN or inf, no joint-limit violation, every blown-up env
reset to a finite state, and a result JSON.  The long run (10^6 env-steps) is
``python bench/soak.py``, its result in bench/results/soak.json."""
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_short_soak_has_no_nan_and_no_limit_violation(tmp_path):
    out = tmp_path / "soak.json"
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "soak.py"), "--envs", "256", "--steps", "80", "--out",
                        str(out)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(out.read_text())
    c = res["counts"]
    assert res["env_steps"] == 256 * 80 and res["passed"]
    assert c["nonfinite_obs"] == 0 and c["nonfinite_reward"] == 0
    assert c["limit_violations"] == 0 and c["max_limit_excess_rad"] <= res["limit_tol_rad"]
    assert all(b["reset_finite"] for b in res["blowup_events"])
    assert c["fell"] > 0  # the actions are adversarial enough to end episodes
    assert set(res["per_kind"]) == {"bangbang", "extreme", "random"}
    assert res["per_kind"]["extreme"]["episodes"] > 0
    assert res["memory"]["rss_mb_end"] > 0 and "commit" in res and "machine" in res


def test_soak_refuses_bad_arguments():
    r = subprocess.run([sys.executable, str(ROOT / "bench" / "soak.py"), "--envs", "1", "--out", "/dev/null"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2 and "--envs" in r.stderr
