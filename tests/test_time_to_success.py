"""bench/time_to_success.py's bookkeeping: which checkpoint counts at a time, and the goals."""
import importlib.util
import json
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("tts", ROOT / "bench" / "time_to_success.py")
tts = importlib.util.module_from_spec(spec)
spec.loader.exec_module(tts)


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


def test_evaluate_only_needs_the_runs(tmp_path, capsys):
    import pytest

    with pytest.raises(SystemExit):
        tts.main(["--evaluate-only", "--seeds", "0", "--work", str(tmp_path)])
    assert "no training run in" in capsys.readouterr().err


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
