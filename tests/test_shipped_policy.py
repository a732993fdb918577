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

