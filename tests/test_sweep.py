"""The Ray Tune sweep, tiny (two trials of a few PPO iterations of a small config on a local
Ray cluster, one per module): it completes, writes the aggregate table, a trial that raises is
retried once and then marked failed while the other finishes, and a second invocation resumes
without rerunning anything."""
import json

import pytest

ray = pytest.importorskip("ray")

from taichi_quad.sweep import markdown, run_sweep, t_interval  # noqa: E402

TINY = ["--envs", "8", "--rollout-steps", "8", "--hidden", "32", "32", "--checkpoint-every", "1"]


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield
    ray.shutdown()


def _attempts(path, name):
    (trial,) = [d for d in path.iterdir() if d.is_dir() and f"name={name}" in d.name]
    return (trial / "attempts.txt").read_text().splitlines(), trial


def test_tiny_sweep_retries_a_failing_trial_and_resumes(local_ray, tmp_path):
    kw = dict(names=["exp5_drs", "exp4_static_vx4"], seeds=[0], sweep_name="tiny", storage=tmp_path, cpus_per_trial=1,
              total_steps=3 * 64, extra=TINY, eval_episodes=2, fail={"exp4_static_vx4": 2}, verbose=0)
    s = run_sweep(**kw)
    good, bad = s["rows"]["exp5_drs"], s["rows"]["exp4_static_vx4"]
    assert good["seeds"] == [0] and not good["failed"]
    assert good["global_step"]["mean"] == 3 * 64 and 0.0 <= good["rough_success_rate"]["mean"] <= 1.0
    assert bad["seeds"] == [] and len(bad["failed"]) == 1 and "injected failure" in bad["failed"][0]["error"]
    path = tmp_path / "tiny"
    lines, trial = _attempts(path, "exp4_static_vx4")
    assert len(lines) == 2  # the first try and one retry
    lines_good, trial_good = _attempts(path, "exp5_drs")
    assert len(lines_good) == 1
    rows = [json.loads(line) for line in (trial_good / "metrics.jsonl").read_text().splitlines()]
    assert [r["iteration"] for r in rows] == [1, 2, 3]
    assert json.loads((trial_good / "eval.json").read_text())["rough"]["episodes"] == 2
    summary = json.loads((path / "summary.json").read_text())
    assert summary["rows"]["exp5_drs"]["seeds"] == [0] and "commit" in summary
    md = (path / "summary.md").read_text()
    assert "`exp5_drs`" in md and "1 failed" in md
    # the same command again: restored, nothing rerun
    s2 = run_sweep(**kw)
    assert s2["rows"]["exp5_drs"]["trials"] == good["trials"]
    assert len(_attempts(path, "exp5_drs")[0]) == 1 and len(_attempts(path, "exp4_static_vx4")[0]) == 2


def test_t_interval_and_table_rows():
    m, h, n = t_interval([0.9, 0.95, 1.0])
    assert n == 3 and m == pytest.approx(0.95) and h == pytest.approx(4.303 * 0.05 / 3 ** 0.5)
    assert t_interval([0.5]) == (0.5, None, 1) and t_interval([]) == (None, None, 0)
    with pytest.raises(ValueError, match="unknown experiment"):
        run_sweep(["nope"], [0], "x", "/tmp/unused")
    empty = dict(mean=None, ci95=None, n=0)
    row = {f"{t}_{k}": empty for t in ("rough", "flat") for k in ("success_rate", "fall_rate", "mean_speed")}
    md = markdown(dict(sweep="s", interval="t", machine="m", commit="c",
                       rows={"a": dict(label="A", seeds=[], failed=[], global_step=empty, train_wall_s=empty, **row)}))
    assert "| A (`a`) | 0 | - |" in md
