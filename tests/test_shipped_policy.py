"""Regression test: the shipped DRS policy still crosses courses on fresh seeds (neither
training nor the README's evaluation used them), so a physics or env change that breaks it is
caught."""
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "rl"))
from evaluate import load_policy  # noqa: E402
from ppo import quad_env_kwargs  # noqa: E402

import taichi_quad as tq  # noqa: E402

pytestmark = pytest.mark.usefixtures("f32")
POLICY = ROOT / "policies" / "drs.pt"
FRESH_SEED = 2**21 + 12345  # not a training seed (< 2**20) and not the evaluation seeds (2**20, 2**20 + 1)


def _episodes(rough: bool, n: int, seed: int):
    cfg, model, norm = load_policy(POLICY)
    env = tq.QuadVecEnv(num_envs=n, rough=rough, **quad_env_kwargs(cfg))
    obs, _ = env.reset(seed=seed)
    done = np.zeros(n, bool)
    success, fell = np.zeros(n, bool), np.zeros(n, bool)
    while not done.all():
        with torch.no_grad():
            a, *_ = model.act(torch.as_tensor(norm(obs)), deterministic=True)
        obs, _, term, trunc, info = env.step(a.numpy())
        ended = (term | trunc) & ~done
        if ended.any():
            success[ended] = info["final_info"]["success"][ended]
            fell[ended] = info["final_info"]["fell"][ended]
            done |= ended
    return success, fell


@pytest.mark.parametrize("rough", [True, False], ids=["rough", "flat"])
def test_shipped_policy_crosses_fresh_courses(rough):
    assert POLICY.is_file(), f"{POLICY} is missing: the repo ships a trained policy"
    success, fell = _episodes(rough, 16, FRESH_SEED + int(rough))
    # 16 deterministic episodes; the policy crosses >= 90 % in the 100-episode evaluation
    assert success.sum() >= 12, f"only {success.sum()} / 16 crossed ({fell.sum()} fell)"
    assert fell.sum() <= 3, f"{fell.sum()} / 16 fell"
