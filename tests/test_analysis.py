"""Analysis scripts: gait naming on synthetic footfall patterns, and each script headless with a
built-in policy and a short horizon writing images of the expected size."""
import csv
import os
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from taichi_quad.analysis import gait as pg
from taichi_quad.analysis import rollout as ro
from taichi_quad.analysis import training as pt

ROOT = Path(__file__).resolve().parents[1]

DT = 0.04


def pattern(phases, duty=0.3, period=0.6, T=300):
    """Foot contacts (T, 4): leg k in stance for ``duty`` of each stride, starting at phases[k]."""
    t = np.arange(T) * DT
    ph = (t[:, None] / period - np.asarray(phases)[None, :]) % 1.0
    return ph < duty


@pytest.mark.parametrize("phases,name", [
    ((0, 0, 0.5, 0.5), "bound"),
    ((0, 0, 0, 0), "pronk"),
    ((0, 0.5, 0.5, 0.0), "trot"),
    ((0, 0.5, 0.0, 0.5), "pace"),
    ((0, 0.2, 0.5, 0.7), "transverse gallop"),
    ((0, 0.2, 0.7, 0.5), "rotary gallop"),
])
def test_gait_names_from_phases(phases, name):
    st = pg.gait_stats(pattern(phases), DT)
    assert st["period"] == pytest.approx(0.6, abs=DT)
    assert np.allclose(st["duty"], 0.3, atol=0.05)
    assert pg.classify_gait(st) == name


def test_irregular_strides_are_flagged():
    rng = np.random.default_rng(0)
    t, c = 0.0, np.zeros((400, 4), bool)
    while t < 400 * DT - 1:  # a bound whose stride length jumps between 0.3 s and 1.5 s
        i = int(t / DT)
        c[i:i + 3, :2] = True
        c[i + 5:i + 8, 2:] = True
        t += rng.choice([0.3, 1.5])
    st = pg.gait_stats(c, DT)
    assert st["stride_cv"] > 0.35 and pg.classify_gait(st) == "irregular, bound-like"
    assert pg.gait_stats(pattern((0, 0, 0.5, 0.5)), DT)["stride_cv"] < 0.05


def test_gait_stats_without_strides():
    st = pg.gait_stats(np.zeros((100, 4), bool), DT)
    assert np.isnan(st["period"]) and pg.classify_gait(st) == "no periodic gait"


def test_stance_intervals():
    t = np.arange(6) * 0.5
    assert pg.stance_intervals([0, 1, 1, 0, 1, 1], t) == [(0.5, 1.5), (2.0, 3.0)]


def _png_size(path):
    from PIL import Image

    with Image.open(path) as im:
        return im.size


def test_plot_gaits_headless(tmp_path):
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "plot_gaits.py"), "--policy", "random", "--compare",
                        "stand", "--steps", "60", "--out", str(tmp_path)], capture_output=True, text=True, timeout=600,
                       env=env, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    expected = {"gait.png": (1650, 825), "joints.png": (1800, 2100), "velocity.png": (1650, 900),
                "torque_acc.png": (1800, 1050)}
    for name, size in expected.items():
        assert _png_size(tmp_path / name) == size, name
        assert (tmp_path / name).stat().st_size > 20_000
    rolls = sorted((tmp_path / "rollouts").glob("*.npz"))
    assert [p.name.split("_seed")[0] for p in rolls] == ["random", "stand"]
    # the rollouts are reused: plotting a saved one needs no simulation
    d = ro.load(rolls[0])
    assert d["action"].shape[1] == 8 and len(d["q"]) == len(d["action"]) + 1 <= 61
    assert np.all(np.isfinite(d["q"])) and d["contact_frac"].min() >= 0 and d["contact_frac"].max() <= 1
    out2 = tmp_path / "again"
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "plot_gaits.py"), "--rollout", str(rolls[0]),
                        "--compare-rollout", str(rolls[1]), "--out", str(out2)], capture_output=True, text=True,
                       timeout=300, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Starting on arch" not in r.stdout + r.stderr  # Taichi was never initialised
    assert _png_size(out2 / "gait.png") == (1650, 825)


def test_plot_gaits_on_a_course_with_keys(tmp_path):
    from taichi_quad.analysis.gait import obstacle_spans

    env = dict(os.environ, MPLBACKEND="Agg")
    cmd = [sys.executable, str(ROOT / "analysis" / "plot_gaits.py"), "--policy", "stand", "--compare", "", "--steps", "20",
           "--flat", "--out", str(tmp_path)]
    r = subprocess.run(cmd + ["--course-kw", "n_obstacles=0"], capture_output=True, text=True, timeout=600, env=env, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    (roll,) = (tmp_path / "rollouts").glob("*.npz")
    assert roll.name == "stand_seed0_flat_default_n_obstacles_0.npz" and obstacle_spans(ro.load(roll)) == []
    assert _png_size(tmp_path / "gait.png") == (1650, 825)
    bad = subprocess.run(cmd + ["--course-kw", "no_such_key=1"], capture_output=True, text=True, timeout=600, env=env,
                         cwd=ROOT)
    assert bad.returncode == 2 and "no_such_key" in bad.stderr


def test_plot_training_overlays_runs(tmp_path):
    for name, slope in (("a", 1.0), ("b", 2.0)):
        (tmp_path / name).mkdir()
        with open(tmp_path / name / "train.csv", "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["iteration", "global_step", "wall_s", "episode_return", "entropy", "success_rate", "fall_rate"])
            for i in range(30):
                w.writerow([i + 1, 12288 * (i + 1), 2.0 * i, slope * i - 50 + (i % 3), 11 - 0.1 * i, i / 30, 1 - i / 30])
    out = tmp_path / "training.png"
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "plot_training.py"), str(tmp_path / "a"),
                        str(tmp_path / "b" / "train.csv"), "--out", str(out), "--x", "wall"], capture_output=True,
                       text=True, timeout=300, env=dict(os.environ, MPLBACKEND="Agg"), cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    assert _png_size(out) == (1950, 1200) and out.stat().st_size > 30_000
    m, lo, hi = pt.smooth(np.array([1.0, 3.0, np.nan, 5.0]), 2)
    assert np.allclose(m, [1, 2, 3, 5]) and np.allclose(lo, [1, 1, 3, 5]) and np.allclose(hi, [1, 3, 3, 5])
    with pytest.raises(SystemExit):
        pt.load_log(tmp_path / "missing")


def test_video_headless(tmp_path):
    mp4, gif = tmp_path / "p.mp4", tmp_path / "p.gif"
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "video.py"), "--policy", "random", "--steps", "10",
                        "--mp4", str(mp4), "--gif", str(gif)], capture_output=True, text=True, timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    import imageio.v2 as imageio

    frames = imageio.mimread(str(gif))
    assert len(frames) >= 5 and frames[0].shape[:2] == (200, 300)
    assert mp4.stat().st_size > 5_000


def test_plot_levels_draws_a_band_per_experiment(tmp_path):
    from taichi_quad.sweep import summarise
    from types import SimpleNamespace as R

    def trial(name, seed, rates):
        m = dict(done_training=1, iteration=1, global_step=1, train_wall_s=1.0)
        for t in ("rough", "flat"):
            m |= {f"eval_{t}_{k}": 0.5 for k in ("success_rate", "fall_rate", "mean_speed")}
            for d, sr in rates.items():
                m |= {f"eval_d{d}_{t}_success_rate": sr + 0.01 * seed, f"eval_d{d}_{t}_fall_rate": 1 - sr,
                      f"eval_d{d}_{t}_mean_speed": 5.0}
        return R(config=dict(name=name, seed=seed), metrics=m, error=None, path=f"/x/{name}{seed}")

    grid = [trial("vision_seeing", s, {"0": 0.95, "0.6": 0.9, "1.2": 0.6}) for s in range(3)] + \
           [trial("vision_blind", s, {"0": 0.9, "0.6": 0.5, "1.2": 0.1}) for s in range(3)]
    (tmp_path / "summary.json").write_text(json.dumps(summarise(grid, "levels_test")))
    out = tmp_path / "levels.png"
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "plot_levels.py"), str(tmp_path / "summary.json"),
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    import matplotlib.image as mpimg

    img = mpimg.imread(out)
    assert img.shape[0] > 500 and img.shape[1] > 1500 and img[..., :3].std() > 0.05
    # two sweeps, one experiment in both: every row drawn, told apart by training length
    for t in grid[:3]:
        t.metrics["global_step"] = 16_000_000
    (tmp_path / "longer.json").write_text(json.dumps(summarise(grid[:3], "levels_longer")))
    from taichi_quad.analysis.sweep_figure import merge

    merged = merge([json.loads((tmp_path / f).read_text()) for f in ("summary.json", "longer.json")])
    assert sorted(merged["rows"]) == ["levels_longer/vision_seeing", "levels_test/vision_blind",
                                      "levels_test/vision_seeing"]
    assert merged["rows"]["levels_longer/vision_seeing"]["label"].endswith(", 16 M steps")
    assert merged["sweep"] == "levels_test + levels_longer"
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "plot_levels.py"), str(tmp_path / "summary.json"),
                        str(tmp_path / "longer.json"), "--out", str(tmp_path / "two.png")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    (tmp_path / "plain.json").write_text(json.dumps(summarise(grid[:1], "plain") | {"rows": {}}))
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "plot_levels.py"), str(tmp_path / "plain.json")],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "--eval-levels" in r.stderr


def test_obstacle_pass_counts_from_final_positions():
    from taichi_quad.analysis.anticipation import GAP_EDGES, merge_pass_counts, obstacle_outcomes, pass_counts
    from taichi_quad.terrain import Terrain

    # flat ground at y = 0; a 6.2 m gap at 30 m, a 3.1 m stump at 60 m, a 8.7 m gap at 90 m
    terr = Terrain(np.zeros(200), dx=1.0, gaps=[(30.0, 36.2, -8.0), (90.0, 98.7, -8.0)],
                   boxes=[(60.0, 62.0, -1.0, 3.1)], end_x=120.0)
    # ended in the first gap: met it only, not passed
    assert [(k, p) for k, *_rest, p in obstacle_outcomes(terr, 34.0, 34.0, False)] == [("gap", False)]
    # ended before meeting anything (more than 10 m short of the gap)
    assert obstacle_outcomes(terr, 15.0, 15.0, False) == []
    # fell on the stump: the gap passed, the stump met and failed, the far gap never met
    out = obstacle_outcomes(terr, 61.0, 61.0, False)
    assert [(k, round(s, 2), p) for k, s, _a, _b, p in out] == [("gap", 6.2, True), ("stump", 3.1, False)]
    # crossed: all three passed
    assert all(p for *_r, p in obstacle_outcomes(terr, 121.0, 121.0, True))
    c = pass_counts([terr, terr, terr], np.array([34.0, 61.0, 121.0]), np.array([0, 0, 1]))
    j6 = GAP_EDGES.index(6.0)
    assert c["gap"]["met"][j6] == 3 and c["gap"]["passed"][j6] == 2
    j8 = GAP_EDGES.index(8.5)
    assert c["gap"]["met"][j8] == 1 and c["gap"]["passed"][j8] == 1
    assert sum(c["stump"]["met"]) == 2 and sum(c["stump"]["passed"]) == 1
    both = merge_pass_counts([c, c])
    assert both["gap"]["met"][j6] == 6 and both["stump"]["passed"] == [2 * v for v in c["stump"]["passed"]]


def test_sweep_summary_pools_obstacle_counts_and_plot_obstacles_draws_them(tmp_path):
    from types import SimpleNamespace as R

    from taichi_quad.analysis.anticipation import GAP_EDGES, STUMP_EDGES, seed_pass_rates
    from taichi_quad.sweep import summarise

    def counts(gap_pass, n=20):
        # n gaps met in the 6-6.5 m bin and n stumps in the 3-3.25 m bin; gap_pass of the gaps passed
        c = {k: dict(edges=list(e), met=[0] * (len(e) - 1), passed=[0] * (len(e) - 1))
             for k, e in (("gap", GAP_EDGES), ("stump", STUMP_EDGES))}
        c["gap"]["met"][GAP_EDGES.index(6.0)], c["gap"]["passed"][GAP_EDGES.index(6.0)] = n, gap_pass
        c["stump"]["met"][STUMP_EDGES.index(3.0)], c["stump"]["passed"][STUMP_EDGES.index(3.0)] = n, n
        return c

    def trial(name, seed, gap_pass):
        d = tmp_path / f"trial_{name}_{seed}"
        d.mkdir()
        ev = dict(levels={lv: {t: dict(obstacles=counts(gap_pass)) for t in ("rough", "flat")} for lv in ("0", "1")})
        (d / "eval.json").write_text(json.dumps(ev))
        m = dict(done_training=1, iteration=1, global_step=1, train_wall_s=1.0)
        m |= {f"eval_{t}_{k}": 0.5 for t in ("rough", "flat") for k in ("success_rate", "fall_rate", "mean_speed")}
        return R(config=dict(name=name, seed=seed), metrics=m, error=None, path=str(d))

    grid = [trial("vision_seeing", s, 18 + s) for s in range(3)] + [trial("vision_blind", s, 4 + 2 * s) for s in range(3)]
    s = summarise(grid, "obstacles_test")
    ob = s["rows"]["vision_blind"]["obstacles"]
    # per seed: 2 levels x 2 terrains pooled = 80 gaps met in the bin
    assert ob["seeds"]["1"]["gap"]["met"][GAP_EDGES.index(6.0)] == 80
    assert ob["seeds"]["1"]["gap"]["passed"][GAP_EDGES.index(6.0)] == 4 * 6
    assert ob["levels"]["1"]["gap"]["met"][GAP_EDGES.index(6.0)] == 3 * 40
    rows = seed_pass_rates(ob["seeds"], "gap", [0.0, 6.0, 7.0, 12.0])
    assert [r["met"] for r in rows] == [0, 240, 0] and rows[1]["seeds"] == 3
    assert rows[1]["mean"] == pytest.approx((4 + 6 + 8) / 3 / 20) and rows[1]["ci95"] > 0 and rows[0]["mean"] is None
    (tmp_path / "summary.json").write_text(json.dumps(s))
    out = tmp_path / "obstacles.png"
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "plot_obstacles.py"), str(tmp_path / "summary.json"),
                        "--out", str(out)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    import matplotlib.image as mpimg

    assert mpimg.imread(out)[..., :3].std() > 0.05
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "plot_obstacles.py"), str(tmp_path / "summary.json"),
                        "--gap-bin", "0.3"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "multiple of 0.5" in r.stderr
    from taichi_quad.sweep import markdown

    md = markdown(s)
    assert "Passed % of the gaps met, by gap width" in md and "| 6-8 m |" in md
    # blind: (4 + 6 + 8) / 3 of 20 = 30 %, 240 met
    assert "30.0 ± " in md and "(240)" in md


@pytest.mark.parametrize("gait", list(pg.PATTERNS) + ["irregular"])
def test_classifier_names_every_hildebrand_gait_under_noise(gait):
    # 40 synthetic episodes of the gait, touchdowns jittered by 0.05 of a cycle (the irregular
    # class: a bound whose stride lengths vary by a factor exp(N(0, 0.8)))
    c = pg.confusion(n=40, jitter=0.05, irregular_sd=0.8, seed=1)[gait]
    assert c.get(gait, 0) >= (34 if gait == "irregular" else 38), c


def test_leg_metrics_froude_and_cost_of_transport_of_a_known_gait():
    dt, period, v = 0.02, 0.8, 3.0
    c = pg.synthetic_footfalls(pg.PATTERNS["trot"][0], 0.4, period, 500, dt)
    t = np.arange(500) * dt
    foot_x = np.repeat((v * t)[:, None], 4, axis=1)  # a touchdown point that moves with the body
    m = pg.leg_metrics(c, dt, foot_x)
    assert np.allclose(m["duty"], 0.4, atol=0.03) and np.allclose(m["period"], period, atol=dt)
    assert np.all(m["stride_cv"] < 0.05) and np.allclose(m["stride_length"], v * period, atol=v * dt)
    assert pg.froude(v, 4.9) == pytest.approx(9.0 / (9.81 * 4.9))
    assert pg.cost_of_transport(981.0, 10.0, 5.0) == pytest.approx(2.0)
    assert np.isnan(pg.cost_of_transport(1.0, 10.0, 0.0))
    with pytest.raises(ValueError):
        pg.froude(1.0, 0.0)
    joints = np.zeros((500, 8))
    joints[:100, 1] = -0.12  # knee 1 within 0.05 of its upper limit -0.1 for a fifth of the time
    lo, hi = np.full(8, -1.6), np.full(8, -0.1)
    lo[0::2], hi[0::2] = -1.0, 1.0
    joints[:, 1::2] = np.where(joints[:, 1::2] == 0, -0.8, joints[:, 1::2])
    e = pg.episode_gait(c, dt, foot_x=foot_x, joints=joints, limits=(lo, hi), distance=v * 500 * dt,
                        power=np.full(500, 100.0), mass=10.0, leg_length=4.9)
    assert e["gait"] == "trot" and e["speed"] == pytest.approx(v) and e["at_limit"][1] == pytest.approx(0.2)
    assert e["cost_of_transport"] == pytest.approx(100.0 * 500 * dt / (10.0 * 9.81 * v * 500 * dt))
    # too few strides: NaN, not a number that looks measured
    short = pg.leg_metrics(c[:30], dt)
    assert np.all(np.isnan(short["period"])) and np.all(short["strides"] <= 1)


def test_the_docs_gait_confusion_table_is_the_classifiers():
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "gait_confusion.py"), "--check", str(ROOT / "docs" / "gait.md")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr


def test_batch_gait_cuts_each_episode_and_summarises():
    dt, T, n = 0.04, 300, 3
    c = np.zeros((T, n, 4), bool)
    c[:, 0] = pg.synthetic_footfalls(pg.PATTERNS["bound"][0], 0.3, 0.8, T, dt)
    c[:, 1] = pg.synthetic_footfalls(pg.PATTERNS["trot"][0], 0.4, 0.8, T, dt)
    x = np.repeat((3.0 * np.arange(T) * dt)[:, None], n, axis=1)
    joints = np.zeros((T, n, 8))
    power = np.full((T, n), 200.0)
    lim = (np.full(8, -1.0), np.full(8, 1.0))
    per, s = pg.batch_gait(c, x, joints, power, np.array([T, T, 60]), dt, lim, mass=10.0, leg_length=4.9)
    assert per[0]["gait"] == "bound" and per[1]["gait"] == "trot" and per[2] is None  # 60 steps: too short
    assert s["episodes"] == 2 and s["gaits"] == {"bound": 1, "trot": 1} and s["dominant_share"] == 0.5
    assert s["speed_median"] == pytest.approx(3.0, rel=0.01) and s["froude_median"] == pytest.approx(9 / (9.81 * 4.9), rel=0.02)
    assert s["cost_of_transport_median"] == pytest.approx(200.0 / (10.0 * 9.81 * 3.0), rel=0.02)
    assert s["at_limit_mean"] == [0.0] * 8


def test_sweep_summary_carries_the_gait_and_plot_gait_map_draws_it(tmp_path):
    from types import SimpleNamespace as R

    from taichi_quad.sweep import summarise

    def trial(name, seed, speed, gait):
        d = tmp_path / f"trial_{name}_{seed}"
        d.mkdir()
        g = dict(episodes=50, stride_cv_median=0.2 + 0.01 * seed, duty_mean_median=0.6 - 0.04 * speed,
                 speed_median=speed + 0.1 * seed, froude_median=speed ** 2 / (9.81 * 4.9),
                 cost_of_transport_median=1.0 + 0.1 * speed, at_limit_max_median=0.1, dominant_gait=gait,
                 dominant_share=0.9)
        (d / "eval.json").write_text(json.dumps({t: dict(gait=g) for t in ("rough", "flat")}))
        m = dict(done_training=1, iteration=1, global_step=1, train_wall_s=1.0)
        m |= {f"eval_{t}_{k}": 0.9 for t in ("rough", "flat") for k in ("success_rate", "fall_rate", "mean_speed")}
        return R(config=dict(name=name, seed=seed), metrics=m, error=None, path=str(d))

    grid = [trial(f"gait_v{v}_{w}", s, v, "trot" if v < 4 else "bound") for v in (2, 6) for w in ("w1", "w3")
            for s in range(3)]
    s = summarise(grid, "gait_test")
    g = s["rows"]["gait_v6_w3"]["gait"]["rough"]
    assert g["dominant_gait"] == "bound" and g["seeds_with_it"] == 3
    assert g["speed_median"]["mean"] == pytest.approx(6.1) and g["speed_median"]["ci95"] > 0
    (tmp_path / "summary.json").write_text(json.dumps(s))
    out = tmp_path / "map.png"
    ref = dict(rough=dict(gait=dict(speed_median=4.0, froude_median=0.33, cost_of_transport_median=1.3,
                                    duty_mean_median=0.3, stride_cv_median=0.6, dominant_gait="irregular",
                                    dominant_share=0.5)))
    (tmp_path / "ref.json").write_text(json.dumps(ref))
    assert pg.reference_point(ref) == dict(speed=4.0, froude=0.33, cot=1.3, duty=0.3, cv=0.6, gait="irregular", share=0.5)
    with pytest.raises(ValueError, match="no gait"):
        pg.reference_point(dict(rough=dict(success_rate=1.0)))
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "plot_gait_map.py"), str(tmp_path / "summary.json"),
                        "--out", str(out), "--reference", f"DRS={tmp_path / 'ref.json'}"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
    bad = subprocess.run([sys.executable, str(ROOT / "analysis" / "plot_gait_map.py"), str(tmp_path / "summary.json"),
                          "--out", str(out), "--reference", str(tmp_path / "ref.json")], capture_output=True, text=True,
                         timeout=120)
    assert bad.returncode == 2 and "LABEL=EVAL.json" in bad.stderr
    import matplotlib.image as mpimg

    assert mpimg.imread(out)[..., :3].std() > 0.05
    ser = pg.map_series(s)  # two series, w1 and w3, each by speed
    assert set(ser) == {"gait_w1", "gait_w3"} and [p["gait"] for p in ser["gait_w1"]] == ["trot", "bound"]


def test_scripted_gait_targets_follow_the_pattern():
    from taichi_quad.analysis.scripted import grid, pattern_targets
    from taichi_quad.config import DEFAULT_STANCE

    h0, k0 = DEFAULT_STANCE
    ph = np.array([[0.0, 0.5, 0.25, 0.75]])
    # at t = 0 leg 0 touches down: hip forward by the amplitude, knee at its stance angle
    tg = pattern_targets(0.0, ph, [1.0], [0.4], [0.3], [0.5])
    assert tg.shape == (1, 8) and tg[0, 0] == pytest.approx(h0 + 0.3) and tg[0, 1] == pytest.approx(k0)
    # leg 1 (phase 0.5) is mid-swing at t = 0 with duty 0.4 -> theta 0.5, u = 1/6: hip on its way forward,
    # knee bent by amp sin(pi / 6); at theta = 0.7 (mid-swing) the knee is bent by the full amplitude
    assert tg[0, 3] == pytest.approx(k0 - 0.5 * np.sin(np.pi / 6))
    mid = pattern_targets(0.7, np.zeros((1, 4)), [1.0], [0.4], [0.3], [0.5])
    assert mid[0, 1] == pytest.approx(k0 - 0.5) and mid[0, 0] == pytest.approx(h0)
    # end of stance: hip back by the amplitude; one cycle later the same targets
    end = pattern_targets(0.4 - 1e-9, np.zeros((1, 4)), [1.0], [0.4], [0.3], [0.5])
    assert end[0, 0] == pytest.approx(h0 - 0.3, abs=1e-6)
    assert pattern_targets(1.3, ph, [1.0], [0.4], [0.3], [0.5]) == pytest.approx(pattern_targets(0.3, ph, [1.0], [0.4],
                                                                                              [0.3], [0.5]))
    with pytest.raises(ValueError, match="duty"):
        pattern_targets(0.0, ph, [1.0], [1.0], [0.3], [0.5])
    g = grid(["trot", "bound"], [1.0, 2.0], [None, 0.5], [0.3], [0.5])
    assert len(g["freq"]) == 8 and set(g["pattern"]) == {"trot", "bound"} and g["phases"].shape == (8, 4)
    assert sorted(set(g["duty"][g["pattern"] == "trot"])) == [0.4, 0.5]  # the pattern's own, and 0.5
    with pytest.raises(ValueError, match="unknown"):
        grid(["gallop"], [1.0], [None], [0.3], [0.5])


def test_scripted_gaits_script_runs_and_measures(tmp_path):
    out, js = tmp_path / "s.png", tmp_path / "s.json"
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "scripted_gaits.py"), "--patterns", "trot", "bound",
                        "--freqs", "1.2", "--duties", "--hip-amps", "0.3", "--knee-amps", "0.6", "--seconds", "5",
                        "--settle", "2", "--json", str(js), "--out", str(out)], capture_output=True, text=True,
                       timeout=300, cwd=ROOT)
    assert r.returncode == 0, r.stderr[-2000:]
    d = json.loads(js.read_text())
    assert d["robots"] == 2 and set(d["patterns"]) == {"trot", "bound"} and len(d["runs"]) == 2
    for run in d["runs"]:
        assert run["fell"] or np.isfinite(run["gait"]["speed"])  # measured
    assert out.stat().st_size > 10_000
    r = subprocess.run([sys.executable, str(ROOT / "analysis" / "scripted_gaits.py"), "--seconds", "3", "--settle", "2"],
                       capture_output=True, text=True, timeout=120, cwd=ROOT)
    assert r.returncode == 2 and "at least 2 s" in r.stderr
