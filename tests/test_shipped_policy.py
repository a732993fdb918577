"""Regression test: the shipped DRS policy still crosses courses on fresh seeds (neither
training nor the documented evaluation used them), so a physics or env change that breaks it is
caught."""
from pathlib import Path

import pytest

from taichi_quad.rl.evaluate import load_policy, run_episodes

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.usefixtures("f32")
POLICY = ROOT / "policies" / "drs.pt"
FRESH_SEED = 2**21 + 12345  # not a training seed (< 2**20) and not the evaluation seeds (2**20, 2**20 + 1)


@pytest.mark.parametrize("rough", [True, False], ids=["rough", "flat"])
def test_shipped_policy_crosses_fresh_courses(rough):
    assert POLICY.is_file(), f"{POLICY} is missing: the repo ships a trained policy"
    res = run_episodes(*load_policy(POLICY), rough, 16, FRESH_SEED + int(rough))
    crossed, fell = round(16 * res["success_rate"]), round(16 * res["fall_rate"])
    # 16 deterministic episodes; the policy crosses >= 90 % in the 100-episode evaluation
    assert crossed >= 12, f"only {crossed} / 16 crossed ({fell} fell)"
    assert fell <= 3, f"{fell} / 16 fell"


HARD = ROOT / "policies" / "hard_drs.pt"
HARD_BLIND = ROOT / "policies" / "hard_blind.pt"


def test_shipped_challenging_policies_separate_on_fresh_challenging_courses():
    """The challenging course's shipped seeing policy crosses most fresh challenging courses and
    clearly more than the shipped blind one (docs/challenging.md has the 500 + 500 figures)."""
    for p in (HARD, HARD_BLIND):
        assert p.is_file(), f"{p} is missing: the repo ships the challenging course's policies"
    seeing = run_episodes(*load_policy(HARD), True, 24, FRESH_SEED + 7)
    blind = run_episodes(*load_policy(HARD_BLIND), True, 24, FRESH_SEED + 7)
    assert load_policy(HARD)[0].course_name == "challenging" and load_policy(HARD_BLIND)[0].blind
    s, b = round(24 * seeing["success_rate"]), round(24 * blind["success_rate"])
    # measured at commit time on these courses: seeing 19 / 24, blind 15 / 24
    assert s >= 15, f"seeing: only {s} / 24 crossed"
    assert s > b, f"seeing {s} / 24 vs blind {b} / 24: vision no longer pays"


HARD_BASELINE = ROOT / "policies" / "hard_baseline.pt"


def test_shipped_baseline_crosses_challenging_courses_and_needs_its_eyes():
    """The best challenging-course policy (the baseline reward, docs/challenging.md) crosses
    nearly every fresh challenging course, and fails them with its LiDAR zeroed."""
    import dataclasses

    assert HARD_BASELINE.is_file(), f"{HARD_BASELINE} is missing"
    cfg, model, norm = load_policy(HARD_BASELINE)
    assert cfg.course_name == "challenging" and cfg.reward == "baseline" and not cfg.blind
    seeing = run_episodes(cfg, model, norm, True, 24, FRESH_SEED + 7)
    blinded = run_episodes(dataclasses.replace(cfg, blind=True), model, norm, True, 24, FRESH_SEED + 7)
    s, b = round(24 * seeing["success_rate"]), round(24 * blinded["success_rate"])
    # measured at commit time on these courses: 24 / 24 as trained, 0 / 24 blinded
    assert s >= 20, f"only {s} / 24 crossed"
    assert b <= 8, f"with its LiDAR zeroed it still crossed {b} / 24: it no longer uses what it sees"


GALLOP = ROOT / "policies" / "gait_gallop.pt"


def test_shipped_gallop_runs_a_regular_transverse_gallop_on_plain_ground():
    """The shipped gait policy (DRS at 6 m/s on the transverse gallop's prior, with the touchdown
    term; docs/gait.md): on fresh obstacle-free flat courses its footfalls are a regular
    transverse gallop, and it still crosses the default course."""
    from taichi_quad.courses import course_config

    assert GALLOP.is_file(), f"{GALLOP} is missing"
    cfg, model, norm = load_policy(GALLOP)
    assert "gait_prior=transverse_gallop" in cfg.env_kw and cfg.reward == "drs-v6"
    plain = run_episodes(cfg, model, norm, False, 12, FRESH_SEED + 3, course=course_config("default", n_obstacles=0))
    g = plain["gait"]
    # measured at commit time on 500 + 500 test courses (3 seeds): CV 0.11, "transverse gallop" in 100 %
    assert round(12 * plain["success_rate"]) >= 11
    assert g["stride_cv_median"] <= 0.2, g
    assert g["gaits"].get("transverse gallop", 0) >= 9, g["gaits"]
    rough = run_episodes(cfg, model, norm, True, 12, FRESH_SEED + 5)
    assert round(12 * rough["success_rate"]) >= 10, rough["success_rate"]
