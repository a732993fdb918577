"""The Ray Tune sweep, tiny (two trials of a few PPO iterations of a small config on a local
Ray cluster, one per module): it completes, writes the aggregate table, a trial that raises is
retried once and then marked failed while the other finishes, and a second invocation resumes
without rerunning anything."""
import json

import pytest

ray = pytest.importorskip("ray")

from taichi_quad.sweep import markdown, read_sweep, run_sweep, summarise, t_interval  # noqa: E402

TINY = ["--envs", "8", "--rollout-steps", "8", "--hidden", "32", "32", "--checkpoint-every", "1",
        "--select-every", "3", "--select-episodes", "2"]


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
    ev = json.loads((trial_good / "eval.json").read_text())
    assert ev["rough"]["episodes"] == 2
    # the checkpoint tested is the one chosen on the selection courses (at iteration 3, the only
    # selection), kept beside the records; and the per-obstacle pass counts are there
    assert ev["checkpoint"].endswith("best.pt") and ev["selected"]["iteration"] == 3 and (trial_good / "best.pt").is_file()
    assert set(ev["rough"]["obstacles"]) == {"gap", "stump"} and sum(ev["rough"]["obstacles"]["gap"]["met"]) >= 0
    summary = json.loads((path / "summary.json").read_text())
    assert summary["rows"]["exp5_drs"]["seeds"] == [0]
    # the commit the trials trained at, from their config.json
    assert summary["commit"] == json.loads((trial_good / "config.json").read_text())["git_commit"][:7]
    md = (path / "summary.md").read_text()
    assert "`exp5_drs`" in md and "1 failed" in md
    # the same command again: restored, nothing rerun
    s2 = run_sweep(**kw)
    assert s2["rows"]["exp5_drs"]["trials"] == good["trials"]
    assert len(_attempts(path, "exp5_drs")[0]) == 1 and len(_attempts(path, "exp4_static_vx4")[0]) == 2
    # --summarise: the same summary read from the folder, without training
    s3 = read_sweep("tiny", tmp_path, write=False)
    assert s3["complete"] and s3["rows"]["exp5_drs"]["trials"] == good["trials"]
    assert len(s3["rows"]["exp4_static_vx4"]["failed"]) == 1 and not s3["rows"]["exp4_static_vx4"]["unfinished"]
    with pytest.raises(ValueError, match="no sweep there"):
        read_sweep("no_such_sweep", tmp_path)
    # what git keeps of a trial: its record and a thinned learning curve
    rec = json.loads((trial_good / "trial.json").read_text())
    assert rec["config"]["name"] == "exp5_drs" and rec["metrics"]["done_training"] == 1 and rec["machine"]
    curve = (trial_good / "curve.csv").read_text().splitlines()
    assert curve[0].startswith("iteration,global_step") and [int(r.split(",")[0]) for r in curve[1:]] == [1, 2, 3]
    # a new machine: Ray's state is gone, the trial folders' small files remain
    for f in path.iterdir():
        if f.is_file() and not f.name.startswith("summary"):
            f.unlink()
    for f in path.glob("trial_*/metrics.jsonl"):
        f.unlink()
    s4 = read_sweep("tiny", tmp_path, write=False)  # summarised from the records alone
    assert s4["rows"]["exp5_drs"]["trials"] == good["trials"]
    assert len(s4["rows"]["exp4_static_vx4"]["failed"]) == 1
    with pytest.raises(ValueError, match="no Ray state"):
        read_sweep("tiny", tmp_path, source="ray")
    # and run again there: the finished trial is reported from its record, not trained again
    s5 = run_sweep(**dict(kw, names=["exp5_drs"]))
    assert s5["rows"]["exp5_drs"]["trials"] == good["trials"]
    # its summary is the folder's: the kept trial's commit (from the original's config.json),
    # and the trial outside this run's grid
    assert s5["commit"] == summary["commit"] and len(s5["rows"]["exp4_static_vx4"]["failed"]) == 1
    originals = [d for d in path.glob("trial_*name=exp5_drs*") if not (d / "prior.txt").is_file()]
    assert len(originals) == 1 and len((originals[0] / "attempts.txt").read_text().splitlines()) == 1
    assert read_sweep("tiny", tmp_path, write=False, source="trials")["rows"]["exp5_drs"]["trials"] == good["trials"]
    # a longer sweep that trains on from this one's finished trial (its last checkpoint): only
    # iterations 4 and 5 are new, and the log runs on from the first three
    kw6 = dict(kw, names=["exp5_drs"], sweep_name="tiny_long", total_steps=5 * 64, fail=None, extend="tiny")
    with pytest.raises(ValueError, match="no finished trial for exp4_static_vx4:0"):
        run_sweep(**dict(kw6, names=["exp5_drs", "exp4_static_vx4"]))
    with pytest.raises(ValueError, match="needs --total-steps"):
        run_sweep(**dict(kw6, total_steps=None))
    s6 = run_sweep(**kw6)
    assert s6["rows"]["exp5_drs"]["seeds"] == [0] and s6["rows"]["exp5_drs"]["global_step"]["mean"] == 5 * 64
    (longer,) = (tmp_path / "tiny_long").glob("trial_*name=exp5_drs*")
    assert [json.loads(line)["iteration"] for line in (longer / "metrics.jsonl").read_text().splitlines()] == [1, 2, 3, 4, 5]
    assert json.loads((longer / "trial.json").read_text())["config"]["extends"] == f"tiny/{originals[0].name}"
    # more seeds asked of a sweep whose Ray state is here: the new seed trains, the finished
    # trial is kept (Ray's restore alone would run the old grid and drop the new seed)
    s7 = run_sweep(**dict(kw, names=["exp5_drs"], seeds=[0, 1], fail=None))
    assert s7["rows"]["exp5_drs"]["seeds"] == [0, 1]
    assert len((originals[0] / "attempts.txt").read_text().splitlines()) == 1
    assert json.loads((path / "grid.json").read_text())["trials"] == ["exp5_drs:0", "exp5_drs:1"]
    # other settings than its trials ran with: refused, naming the difference
    with pytest.raises(ValueError, match="total_steps = 192"):
        run_sweep(**dict(kw, names=["exp5_drs"], total_steps=4 * 64))
    with pytest.raises(ValueError, match="eval_episodes"):
        run_sweep(**dict(kw, names=["exp5_drs"], eval_episodes=3))


def test_summary_of_a_sweep_in_progress():
    from types import SimpleNamespace as R

    done = dict(done_training=1, iteration=9, global_step=900, train_wall_s=60.0, eval_rough_success_rate=0.9,
                eval_flat_success_rate=0.8, eval_rough_fall_rate=0.1, eval_flat_fall_rate=0.0,
                eval_rough_mean_speed=3.0, eval_flat_mean_speed=3.1)
    grid = [R(config=dict(name="exp5_drs", seed=0), metrics=done, error=None, path="/x/t0"),
            R(config=dict(name="exp5_drs", seed=1), metrics=dict(iteration=4, global_step=400), error=None,
              path="/x/t1"),  # running
            R(config=None, metrics=None, error=None,
              path="/x/trial_f633a_00002_2_name=exp5_drs,seed=2_2026-12-16_14-21-19"),  # pending: no config yet
            R(config=dict(name="baseline", seed=0), metrics={}, error=RuntimeError("boom\nlast line"), path="/x/t3")]
    s = summarise(grid, "live")
    assert not s["complete"] and list(s["rows"]) == ["baseline", "exp5_drs"]  # the registry's order
    drs = s["rows"]["exp5_drs"]
    assert drs["seeds"] == [0] and drs["rough_success_rate"]["mean"] == 0.9 and drs["rough_success_rate"]["n"] == 1
    assert drs["unfinished"] == [dict(seed=1, iteration=4, global_step=400),
                                 dict(seed=2, iteration=None, global_step=None)]
    assert s["rows"]["baseline"]["failed"] == [dict(seed=0, error="last line")]
    md = markdown(s)
    assert "Partial" in md and "| 1 (2 unfinished) |" in md and "| 0 (1 failed) |" in md
    with pytest.raises(ValueError, match="cannot tell"):
        summarise([R(config=None, metrics=None, error=None, path="/x/odd")], "live")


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


def test_levels_are_summarised_per_difficulty_and_tabled():
    from types import SimpleNamespace as R

    def done(seed, s0, s1):
        m = dict(done_training=1, iteration=9, global_step=900, train_wall_s=60.0, eval_rough_success_rate=0.9,
                 eval_flat_success_rate=0.8, eval_rough_fall_rate=0.1, eval_flat_fall_rate=0.0,
                 eval_rough_mean_speed=3.0, eval_flat_mean_speed=3.1)
        for d, sr in (("0", s0), ("1.2", s1)):
            for t in ("rough", "flat"):
                m |= {f"eval_d{d}_{t}_success_rate": sr, f"eval_d{d}_{t}_fall_rate": 1 - sr, f"eval_d{d}_{t}_mean_speed": 3.0}
        return R(config=dict(name="vision_seeing", seed=seed), metrics=m, error=None, path=f"/x/t{seed}")

    s = summarise([done(0, 1.0, 0.4), done(1, 0.9, 0.2), done(2, 0.95, 0.3)], "levels")
    lv = s["rows"]["vision_seeing"]["levels"]
    assert list(lv) == ["0", "1.2"] and lv["1.2"]["rough_success_rate"]["mean"] == pytest.approx(0.3)
    assert lv["1.2"]["rough_success_rate"]["ci95"] == pytest.approx(4.303 * 0.1 / 3 ** 0.5)
    md = markdown(s)
    assert "| d = 0 | d = 1.2 |" in md and "30.0 ± 24.8 / 70.0 ± 24.8" in md
    with pytest.raises(SystemExit):
        from taichi_quad.sweep import main
        main(["vision_seeing", "--eval-levels", "-1", "--name", "x", "--storage", "/tmp/unused_levels"])


def test_a_policy_is_evaluated_at_each_difficulty_of_its_course_family():
    import taichi_quad as tq
    from taichi_quad.rl.config import PPOConfig
    from taichi_quad.rl.networks import ActorCritic
    from taichi_quad.sweep import evaluate_levels

    tq.init("cpu")
    cfg = PPOConfig(course="vision", reward="baseline", hidden=(8, 8))
    model = ActorCritic(44, 8, (8, 8), False, -1.0)
    envs = {}
    out = evaluate_levels(cfg, model, None, 3, 1 << 20, [0.0, 1.2], envs=envs)
    assert list(out) == ["0", "1.2"] and all(out[d]["rough"]["episodes"] == 3 for d in out)
    assert len(envs) == 1  # one env (one compilation) served both levels
    # the levels draw different obstacles on the same seeds
    assert out["0"]["rough"]["mean_progress"] != out["1.2"]["rough"]["mean_progress"]
    # and give what an env of their own gives, to the bit
    from taichi_quad.courses import course_config
    from taichi_quad.rl.evaluate import run_terrains

    alone = run_terrains(cfg, model, None, 3, 1 << 20, course=course_config("vision", difficulty=1.2))
    assert json.dumps(alone, sort_keys=True) == json.dumps(out["1.2"], sort_keys=True)


def test_experiment_patterns_expand_in_the_registry_order():
    from taichi_quad.experiments import EXPERIMENTS
    from taichi_quad.sweep import expand_names

    gait = expand_names(["gait_*"])
    assert gait == [n for n in EXPERIMENTS if n.startswith("gait_")] and len(gait) == 15  # 7 speeds x 2 weights, DRS
    assert expand_names(["vision_seeing", "vision_*_curriculum", "vision_seeing"])[:2] == ["vision_seeing",
                                                                                          "vision_seeing_curriculum"]
    assert expand_names(["nothing_*"]) == ["nothing_*"]  # then refused by name, as an unknown experiment
