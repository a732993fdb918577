"""taichi_quad.lab.readme_tables (python experiments/readme_tables.py): the seeded tables in README.md and docs/ are generated from the
sweeps' summaries, and stay in step with them."""
import json
import subprocess
import sys
from pathlib import Path

import pytest

from taichi_quad.stats import t_interval

from taichi_quad.lab import readme_tables as rt

ROOT = Path(__file__).resolve().parents[1]


def _summary(sweep, rows):
    def stat(xs):
        import numpy as np

        return dict(mean=float(np.mean(xs)), ci95=0.05, n=len(xs))

    out = {}
    for name, succ in rows.items():
        trials = [dict(seed=i, eval_rough_success_rate=s, eval_flat_success_rate=s / 2) for i, s in enumerate(succ)]
        out[name] = dict(label=f"label of {name}", seeds=list(range(len(succ))), failed=[], trials=trials,
                         rough_success_rate=stat(succ), rough_fall_rate=stat([0.1] * len(succ)),
                         flat_success_rate=stat([s / 2 for s in succ]), flat_fall_rate=stat([0.2] * len(succ)),
                         rough_mean_speed=stat([3.0] * len(succ)), global_step=stat([2e6] * len(succ)),
                         train_wall_s=stat([120.0] * len(succ)))
    return dict(machine="test box", commit="abc1234", date="2026-12-16 10:00:00", sweep=sweep,
                interval="two-sided 95 % Student t over training seeds", rows=out)


def test_block_is_rewritten_from_the_summaries(tmp_path):
    for sweep, rows in (("a", {"x": [0.5, 0.7], "y": [0.1, 0.3]}), ("b", {"z": [0.9, 0.8, 0.7]})):
        (tmp_path / sweep).mkdir()
        (tmp_path / sweep / "summary.json").write_text(json.dumps(_summary(sweep, rows)))
    text = 'intro\n<!-- sweep-table sweeps="a b" rows="z x" -->\nstale\n<!-- /sweep-table -->\nafter\n'
    new = rt.update_text(text, tmp_path)
    assert new.startswith("intro\n<!-- sweep-table") and new.endswith("<!-- /sweep-table -->\nafter\n")
    assert "stale" not in new and "`y`" not in new  # only the rows asked for
    body = new.splitlines()
    zi, xi = [i for i, ln in enumerate(body) if "(`z`)" in ln or "(`x`)" in ln]
    assert zi < xi  # in the marker's order
    assert "| 2.0 M steps, 2.0 min |" in body[zi]
    assert "| 80.0 ± 5.0 |" in body[zi] and "90.0 / 45.0, 80.0 / 40.0, 70.0 / 35.0" in body[zi]
    assert "| 60.0 ± 5.0 |" in body[xi] and "`a` (commit abc1234" in new and "`b` (commit abc1234" in new
    assert rt.update_text(new, tmp_path) == new  # idempotent


def test_paper_columns_come_from_the_registry(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "summary.json").write_text(json.dumps(_summary("a", {"exp5_drs": [0.9, 0.8], "baseline": [0.5]})))
    new = rt.update_text('<!-- sweep-table sweeps="a" rows="exp5_drs baseline" paper="yes" -->\n<!-- /sweep-table -->',
                         tmp_path)
    head, rule, drs, base = new.splitlines()[1:5]
    assert "paper rough success / falls % | paper flat success / falls %" in head
    assert head.count("|") == rule.count("|") == drs.count("|") == base.count("|")
    assert "| 91 / 7 | 92 / 5 |" in drs  # the paper's Table 1, exp. 5
    assert "| 0 / 0 | - |" in base  # the paper gives no flat figure for its baseline
    plain = rt.update_text('<!-- sweep-table sweeps="a" rows="exp5_drs" -->\n<!-- /sweep-table -->', tmp_path)
    assert "paper" not in plain and "91 / 7" not in plain


def test_bad_markers_and_missing_sweeps_are_clear_errors(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "summary.json").write_text(json.dumps(_summary("a", {"x": [0.5]})))
    with pytest.raises(FileNotFoundError, match="no summary for sweep 'nope'"):
        rt.update_text('<!-- sweep-table sweeps="nope" -->\n<!-- /sweep-table -->', tmp_path)
    with pytest.raises(KeyError, match="missing_row"):
        rt.update_text('<!-- sweep-table sweeps="a" rows="missing_row" -->\n<!-- /sweep-table -->', tmp_path)
    with pytest.raises(ValueError, match="unknown key"):
        rt.update_text('<!-- sweep-table sweeps="a" colour="red" -->\n<!-- /sweep-table -->', tmp_path)
    with pytest.raises(ValueError, match='paper="yes" or paper="no"'):
        rt.update_text('<!-- sweep-table sweeps="a" paper="maybe" -->\n<!-- /sweep-table -->', tmp_path)


def test_repository_tables_are_up_to_date():
    r = subprocess.run([sys.executable, str(ROOT / "experiments" / "readme_tables.py"), "--check"],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr


def _close(a, b):
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_close(a[k], b[k]) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_close(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float):
        return a == pytest.approx(b, rel=1e-12, abs=1e-15)
    return a == b


def _committed_sweeps() -> list:
    """The sweep folders whose summary git tracks (a sweep running in the checkout rewrites its
    own untracked summary as it goes); every one with a summary where git cannot say."""
    on_disk = sorted(p.name for p in (ROOT / "experiments" / "sweeps").iterdir() if (p / "summary.json").is_file())
    try:
        out = subprocess.run(["git", "ls-files", "experiments/sweeps/*/summary.json"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        return on_disk
    tracked = {Path(f).parent.name for f in out}
    return [s for s in on_disk if s in tracked] if tracked else on_disk


@pytest.mark.parametrize("sweep", _committed_sweeps())
def test_each_committed_summary_is_what_its_trial_records_give(sweep):
    """A sweep's summary.json is a product of its trials' records (trial.json), which is all git
    keeps of them: summarised afresh, without Ray's state, it gives the same rows and commits."""
    from taichi_quad.sweep import read_sweep

    committed = json.loads((ROOT / "experiments" / "sweeps" / sweep / "summary.json").read_text())
    fresh = read_sweep(sweep, ROOT / "experiments" / "sweeps", write=False, source="trials")
    key = lambda r: sorted(r, key=lambda t: t["seed"])  # noqa: E731
    for name, row in committed["rows"].items():
        got = fresh["rows"][name]
        assert _close({k: v for k, v in row.items() if k != "trials"}, {k: v for k, v in got.items() if k != "trials"})
        assert _close(key(row["trials"]), key(got["trials"]))
    assert set(fresh["rows"]) == set(committed["rows"])
    assert fresh["commit"] == committed["commit"] and fresh["machine"] == committed["machine"]


def test_the_readme_fits_a_screen_and_its_layout_map_is_true():
    text = (ROOT / "README.md").read_text()
    lines = text.splitlines()
    assert len(lines) <= 200, len(lines)
    at = lines.index("## Layout")
    assert at < 80
    start = lines.index("```", at) + 1
    end = lines.index("```", start)
    parent = None
    for line in lines[start:end]:
        names = line.split("  ")[0].strip() if not line.startswith("  ") else line.strip().split("  ")[0]
        top = not line.startswith("  ")
        for name in [n.strip() for n in names.split(",")]:
            path = (ROOT / name) if top else (ROOT / parent / name)
            assert path.exists(), f"the layout map names {name!r}, which does not exist"
        if top and names.endswith("/") and "," not in names:
            parent = names
    assert rt.loose_tables(text) == []  # every table is generated from its files


def test_level_and_obstacle_tables_come_from_a_sweep_with_levels(tmp_path):
    s = _summary("vision_x", {"vision_seeing": [0.9, 0.95, 1.0], "vision_blind": [0.3, 0.4, 0.5]})
    for name, base in (("vision_seeing", 0.9), ("vision_blind", 0.2)):
        st = lambda m: dict(mean=m, ci95=0.05, n=3)  # noqa: E731
        s["rows"][name]["levels"] = {d: {f"{t}_{k}": st(base - 0.1 * float(d)) for t in ("rough", "flat")
                                         for k in ("success_rate", "fall_rate", "mean_speed")} for d in ("0", "1")}
    (tmp_path / "vision_x").mkdir()
    (tmp_path / "vision_x" / "summary.json").write_text(json.dumps(s))
    text = '<!-- sweep-table sweeps="vision_x" table="levels" rows="vision_blind" -->\n<!-- /sweep-table -->\n'
    out = rt.update_text(text, root=tmp_path)
    assert "| d = 0 | d = 1 |" in out and "`vision_blind`" in out and "`vision_seeing`" not in out
    assert "20.0 ± 5.0 / 20.0 ± 5.0 | 10.0 ± 5.0 / 10.0 ± 5.0" in out and "flat courses" in out
    with pytest.raises(ValueError, match="no obstacles"):
        rt.update_text(text.replace('table="levels"', 'table="obstacles"'), root=tmp_path)
    with pytest.raises(ValueError, match="table= one of"):
        rt.update_text(text.replace('table="levels"', 'table="bars"'), root=tmp_path)
    # two sweeps with a row of the same name: sweep:name keeps both apart, terrain= one table
    t = _summary("vision_y", {"vision_seeing": [0.5, 0.6, 0.7]})
    t["rows"]["vision_seeing"]["levels"] = {"0": {f"{g}_{k}": dict(mean=0.5, ci95=0.1, n=3) for g in ("rough", "flat")
                                                  for k in ("success_rate", "fall_rate", "mean_speed")}}
    (tmp_path / "vision_y").mkdir()
    (tmp_path / "vision_y" / "summary.json").write_text(json.dumps(t))
    both = ('<!-- sweep-table sweeps="vision_x vision_y" rows="vision_x:vision_seeing vision_y:vision_seeing" '
            'table="levels" terrain="rough" -->\n<!-- /sweep-table -->\n')
    out = rt.update_text(both, root=tmp_path)
    assert "90.0 ± 5.0 / 90.0 ± 5.0" in out and "50.0 ± 10.0 / 50.0 ± 10.0 | - |" in out
    assert "flat courses" not in out and "Sweeps `vision_x`" in out and "`vision_y`" in out
    assert out.count("(`vision_seeing`)") == 2
    with pytest.raises(KeyError, match="not among"):
        rt.update_text(both.replace("vision_y:", "vision_z:"), root=tmp_path)
    with pytest.raises(ValueError, match="terrain="):
        rt.update_text(both.replace('table="levels" ', ""), root=tmp_path)


def test_gait_tables_come_from_the_rows_gait(tmp_path):
    s = _summary("gait_x", {"gait_v4_w1": [0.6, 0.7], "gait_v8_w1": [0.9]})
    st = lambda m, h=None: dict(mean=m, ci95=h, n=2)  # noqa: E731
    for name, (cv, h) in (("gait_v4_w1", (0.5, 0.1)), ("gait_v8_w1", (0.45, None))):
        s["rows"][name]["gait"] = {t: dict(stride_cv_median=st(cv, h), duty_mean_median=st(0.3), speed_median=st(3.6),
                                           froude_median=st(0.27), cost_of_transport_median=st(1.51),
                                           at_limit_max_median=st(0.68), dominant_share=st(0.47),
                                           dominant_gait="irregular, half-bound-like", seeds_with_it=2)
                                   for t in ("rough", "flat")}
    (tmp_path / "gait_x").mkdir()
    (tmp_path / "gait_x" / "summary.json").write_text(json.dumps(s))
    text = '<!-- sweep-table sweeps="gait_x" table="gait" -->\n<!-- /sweep-table -->\n'
    out = rt.update_text(text, root=tmp_path)
    assert "| label of gait_v4_w1 (`gait_v4_w1`) | 2 | 3.60 | 0.27 | 0.50 ± 0.10 | 0.30 | 1.51 | 68 | " \
           "irregular, half-bound-like (2) | 47 |" in out
    assert "| 0.45 | " in out and "rough test courses" in out and "flat" not in out
    assert "flat test courses" in rt.update_text(text.replace('table="gait"', 'table="gait" terrain="flat"'), root=tmp_path)
    del s["rows"]["gait_v4_w1"]["gait"], s["rows"]["gait_v8_w1"]["gait"]
    (tmp_path / "gait_x" / "summary.json").write_text(json.dumps(s))
    with pytest.raises(ValueError, match="measured no gait"):
        rt.update_text(text, root=tmp_path)


def test_gait_tables_of_evaluations(tmp_path):
    g = dict(speed_median=6.18, froude_median=0.78, stride_cv_median=0.458, duty_mean_median=0.23,
             cost_of_transport_median=3.18, at_limit_max_median=0.116, dominant_gait="irregular, transverse gallop-like",
             dominant_share=0.99)
    ev = dict(seed_base=1048576, commit="abc1234", machine="test box",
              rough=dict(episodes=100, success_rate=0.97, fall_rate=0.0, gait=g),
              flat=dict(episodes=100, success_rate=0.99, fall_rate=0.01, gait=g))
    (tmp_path / "e.json").write_text(json.dumps(ev))
    text = '<!-- gait-table files="e.json" labels="DRS-v6, prior" -->\n<!-- /gait-table -->\n'
    out = rt.update_text(text, root=tmp_path, repo=tmp_path)
    assert "| DRS-v6, prior | 97.0 / 99.0 | 0.0 / 1.0 | 6.18 | 0.78 | 0.46 | 0.23 | 3.18 | 12 | " \
           "irregular, transverse gallop-like (99) |" in out and "commit abc1234" in out
    assert rt.loose_tables(out) == []
    with pytest.raises(ValueError, match="labels for"):
        rt.update_text(text.replace('labels="DRS-v6, prior"', 'labels="a|b"'), root=tmp_path, repo=tmp_path)
    with pytest.raises(FileNotFoundError):
        rt.update_text(text.replace("e.json", "nope.json"), root=tmp_path, repo=tmp_path)
    with pytest.raises(ValueError, match="required"):
        rt.update_text('<!-- gait-table files="e.json" -->\n<!-- /gait-table -->\n', root=tmp_path, repo=tmp_path)
    # an experiments/evaluate_seeds.py file: one row over its seeds, means ± t half-widths
    from taichi_quad.sweep import gait_summary

    g1 = dict(g, episodes=500)
    g2 = dict(g1, stride_cv_median=0.358, cost_of_transport_median=3.38, dominant_gait="irregular, half-bound-like")
    rate = lambda xs: dict(zip(("mean", "ci95_half", "n"), t_interval(xs)))
    seeds = dict(seed_base=1048576, episodes=500, commit="def5678", machine="test box",
                 checkpoints=[dict(checkpoint="a.pt"), dict(checkpoint="b.pt")],
                 summary=dict(rough_success_rate=rate([0.9, 1.0]), flat_success_rate=rate([0.95, 0.95]),
                              rough_fall_rate=rate([0.02, 0.0]), flat_fall_rate=rate([0.0, 0.0])),
                 gait=gait_summary({0: dict(rough=g1), 1: dict(rough=g2)}))
    (tmp_path / "s.json").write_text(json.dumps(seeds))
    out = rt.update_text('<!-- gait-table files="s.json e.json" labels="W3|P" -->\n<!-- /gait-table -->\n',
                         root=tmp_path, repo=tmp_path)
    assert "| W3 (2 seeds) | 95.0 ± 63.5 / 95.0 ± 0.0 | 1.0 ± 12.7 / 0.0 ± 0.0 | 6.18 ± 0.00 | 0.78 ± 0.00 | " \
           "0.41 ± 0.64 | 0.23 ± 0.00 | 3.28 ± 1.27 | 12 ± 0 | irregular, half-bound-like (1 of 2 seeds; 99 ± 0) |" in out
    assert "W3: 2 training seeds, 500 + 500 courses each" in out and "| P | 97.0 / 99.0 |" in out
    flat = rt.update_text('<!-- gait-table files="e.json" labels="P" terrain="flat" -->\n<!-- /gait-table -->\n',
                          root=tmp_path, repo=tmp_path)
    assert "medians over the flat episodes" in flat and "| P | 97.0 / 99.0 |" in flat
    with pytest.raises(ValueError, match="no gait in its flat"):  # the seeds file's gait is of rough courses only
        rt.render_gait_evals([tmp_path / "s.json"], ["W3"], "flat")
    with pytest.raises(ValueError, match='terrain="rough" or "flat"'):
        rt.update_text('<!-- gait-table files="e.json" labels="P" terrain="sand" -->\n<!-- /gait-table -->\n',
                       root=tmp_path, repo=tmp_path)
    del seeds["gait"]
    (tmp_path / "s.json").write_text(json.dumps(seeds))
    with pytest.raises(ValueError, match="no gait in its rough evaluations"):
        rt.update_text('<!-- gait-table files="s.json" labels="W3" -->\n<!-- /gait-table -->\n', root=tmp_path, repo=tmp_path)
