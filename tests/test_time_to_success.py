"""taichi_quad.lab.time_to_success's bookkeeping (python experiments/time_to_success.py): which checkpoint counts at a time, and the goals."""
import json

from taichi_quad.lab import time_to_success as tts


def test_checkpoint_at_a_time_is_the_newest_written_by_then(tmp_path):
    run = tmp_path / "seed0"
    (run / "checkpoints").mkdir(parents=True)
    rows = [dict(iteration=i, wall_s=10.0 * i, global_step=1000 * i) for i in range(1, 31)]
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n{torn")
    for i in (10, 20, 30):
        (run / "checkpoints" / f"iter_{i:05d}.pt").write_bytes(b"")
    (run / "checkpoints" / "last.pt").write_bytes(b"")  # not an iter_ checkpoint
    ck = tts.checkpoints(run)
    assert [(c[0], c[1], c[2]) for c in ck] == [(10, 100.0, 10000), (20, 200.0, 20000), (30, 300.0, 30000)]
    assert tts.at_time(ck, 99.0) is None
    assert tts.at_time(ck, 250.0)[0] == 20 and tts.at_time(ck, 300.0)[0] == 30


def test_goals_need_both_terrains_and_summary_takes_the_worse_one():
    good = dict(rough_success_rate=0.96, rough_fall_rate=0.02, flat_success_rate=0.95, flat_fall_rate=0.03)
    assert tts.meets(good, tts.GOALS[5.0])
    assert not tts.meets(dict(good, flat_fall_rate=0.04), tts.GOALS[5.0])
    assert not tts.meets(dict(good, rough_success_rate=0.94), tts.GOALS[5.0])
    assert tts.meets(dict(good, rough_success_rate=0.91, flat_fall_rate=0.07), tts.GOALS[2.5])
    per = {"0": dict(at={"5.0": dict(good, met=True)}), "1": dict(at={"5.0": dict(good, flat_success_rate=0.80, met=False)}),
           "2": dict(at={"5.0": dict(met=False)})}  # seed 2 wrote no checkpoint by then
    s = tts.summarise(per, [5.0])["5.0"]
    assert s == dict(seeds=2, met=1, median_success=(0.95 + 0.80) / 2, worst_success=0.80)


def test_training_steal_is_the_median_of_the_rows_and_the_report_names_it(tmp_path):
    run = tmp_path / "seed0"
    run.mkdir()
    rows = [dict(iteration=i, wall_s=float(i), cpu_steal=v) for i, v in enumerate((0.1, 0.3, None, 0.2), 1)]
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    assert abs(tts.training_steal(run) - 0.2) < 1e-12
    (run / "metrics.jsonl").write_text(json.dumps(dict(iteration=1, wall_s=1.0)) + "\n")  # an older run
    assert tts.training_steal(run) is None
    res = dict(argv="", machine="m", commit="abc1234", episodes=10, summary={},
               seeds={"0": dict(at={}, trained_at_commit="abc1234", training_cpu_steal=0.25),
                      "1": dict(at={}, trained_at_commit="abc1234", training_cpu_steal=None)})
    assert "seed 0 25 %, seed 1 n/a" in tts.markdown(res)
    res["seeds"]["0"]["training_cpu_steal"] = None
    assert "stolen" not in tts.markdown(res)


def test_evaluate_only_needs_the_runs(tmp_path, capsys):
    import pytest

    with pytest.raises(SystemExit):
        tts.main(["--evaluate-only", "--seeds", "0", "--work", str(tmp_path)])
    assert "no training run in" in capsys.readouterr().err


def test_training_into_a_work_folder_that_holds_a_run_is_refused_before_any_training(tmp_path, capsys, monkeypatch):
    import pytest

    (tmp_path / "seed1").mkdir()
    (tmp_path / "seed1" / "metrics.jsonl").write_text('{"iteration": 1}\n')
    trained = []
    monkeypatch.setattr(tts, "train", lambda seed, *a: trained.append(seed))
    with pytest.raises(SystemExit):
        tts.main(["--seeds", "0", "1", "--work", str(tmp_path)])
    assert "already hold(s) a training run" in capsys.readouterr().err and trained == []


def test_best_at_a_time_is_the_best_known_by_then(tmp_path):
    run = tmp_path / "seed0"
    (run / "checkpoints").mkdir(parents=True)
    rows = [dict(iteration=i, wall_s=10.0 * i, global_step=1000 * i) for i in range(1, 31)]
    for i, best in ((10, 10), (20, 10), (30, 30)):  # selection at 10, 20, 30; 20 was no better than 10
        rows[i - 1].update(select_score=0.9, best_iteration=best)
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    assert tts.selects(run) and tts.best_at_time(run, 99.0) is None
    it, wall, steps, p = tts.best_at_time(run, 250.0)
    assert (it, wall, steps, p.name) == (10, 200.0, 10000, "iter_00010.pt")  # chosen at 200 s
    assert tts.best_at_time(run, 300.0)[0] == 30
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(dict(iteration=i, wall_s=i, global_step=i)) for i in (1, 2)))
    assert not tts.selects(run)


def test_selection_replay_charges_the_evaluations_and_picks_the_best(tmp_path):
    from taichi_quad.lab import checkpoint_selection as cs

    def row(s, f=0.01):
        return dict(rough_success_rate=s, flat_success_rate=s + 0.01, rough_fall_rate=f, flat_fall_rate=f)

    sel = [dict(iteration=50 * k, wall_s=30.0 * k, **row(s)) for k, s in ((1, 0.5), (2, 0.95), (3, 0.8), (4, 0.95))]
    val = [dict(iteration=50 * k, wall_s=30.0 * k, **row(s)) for k, s in ((1, 0.4), (2, 0.92), (3, 0.7), (4, 0.91))]
    res = dict(seeds={"0": dict(selection=sel, validation_all=val)})
    (tmp_path / "r.json").write_text(json.dumps(res))
    # by 2 min (120 s): without charge the newest is iteration 200, the best 200 (a tie goes to the newer)
    rows = {(r["rule"]): r for r in cs.replay(tmp_path / "r.json", 0.0, [2.0])}
    assert rows["newest"]["picks"] == {"0": 200} and rows["best"]["picks"] == {"0": 200}
    # charged 10 s per evaluation, iteration 200 is known only at 160 s: the best by then is 100
    rows = {(r["rule"]): r for r in cs.replay(tmp_path / "r.json", 10.0, [2.0])}
    assert rows["best"]["picks"] == {"0": 100} and rows["newest"]["picks"] == {"0": 200}
    assert rows["best"]["worst"] == 0.92 and rows["newest"]["worst"] == 0.91


def test_newest_unselected_takes_the_selection_time_off_the_clock(tmp_path):
    run = tmp_path / "seed0"
    (run / "checkpoints").mkdir(parents=True)
    rows = [dict(iteration=i, wall_s=10.0 * i, global_step=1000 * i) for i in range(1, 31)]
    rows[9].update(select_s=25.0, best_iteration=10)  # iteration 10's row includes a 25 s evaluation
    rows[19].update(select_s=15.0, best_iteration=20)
    (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    for i in (10, 20, 30):
        (run / "checkpoints" / f"iter_{i:05d}.pt").write_bytes(b"")
    ck = tts.checkpoints(run)
    # without the evaluations iteration 20 would have been written at 200 - 40 = 160 s, 30 at 260 s
    assert tts.at_time(ck, 170.0)[0] == 10 and tts.at_time_unselected(run, ck, 170.0)[:2] == (20, 160.0)
    assert tts.at_time_unselected(run, ck, 260.0)[0] == 30 and tts.at_time_unselected(run, ck, 74.0) is None


def test_compare_runs_pairs_selection_scores_by_seed_and_iteration(tmp_path):
    """experiments/compare_runs.py: B - A at the iterations both runs selected at (from the given
    one on), per seed, and the iteration time relative to each run's own update."""
    import pytest

    from taichi_quad.lab import compare_runs as cmp
    for name, offset, collect in (("a", 0.0, 0.3), ("b", -0.1, 0.2)):
        for seed in (0, 1):
            run = tmp_path / name / f"seed{seed}"
            run.mkdir(parents=True)
            rows = [dict(iteration=i, wall_s=float(i), collect_s=collect, update_s=0.2) for i in range(1, 121)]
            for r in rows:
                if r["iteration"] % 50 == 0 and not (name == "b" and r["iteration"] == 100):
                    r["select_score"] = 0.5 + 0.001 * r["iteration"] + offset + 0.05 * seed * (name == "b")
            (run / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    res = cmp.compare(tmp_path / "a", tmp_path / "b", [0, 1], 50)
    assert res["per_seed"]["0"]["iterations"] == [50]  # b has no selection at 100
    assert res["per_seed"]["0"]["mean_difference"] == pytest.approx(-0.1)
    assert res["per_seed"]["1"]["mean_difference"] == pytest.approx(-0.05)
    assert res["mean_difference"]["mean"] == pytest.approx(-0.075) and res["mean_difference"]["n"] == 2
    assert res["iteration_time_ratio_b_over_a"]["mean"] == pytest.approx((0.4 / 0.2) / (0.5 / 0.2))
    with pytest.raises(ValueError, match="no common selection"):
        cmp.compare(tmp_path / "a", tmp_path / "b", [0], 200)
    with pytest.raises(FileNotFoundError):
        cmp.compare(tmp_path / "a", tmp_path / "b", [3], 50)
    # an arm of that output stands in for its runs: the same comparison against run folder a
    out = tmp_path / "res.json"
    out.write_text(json.dumps(res))
    again = cmp.compare(tmp_path / "a", f"{out}:b", [0, 1], 50)
    assert again["per_seed"] == res["per_seed"] and again["mean_difference"] == res["mean_difference"]
    assert cmp.compare(f"{out}:b", tmp_path / "a", [1], 50)["per_seed"]["1"]["mean_difference"] == pytest.approx(0.05)
    with pytest.raises(ValueError, match="no seed 3"):
        cmp.compare(f"{out}:a", tmp_path / "b", [3], 50)
