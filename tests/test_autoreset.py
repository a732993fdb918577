"""Gymnasium 1.x autoreset modes (NEXT_STEP, SAME_STEP, DISABLED) with Gymnasium's own vector
wrappers stacked on QuadVecEnv: episodes, final observations and resets against each mode's
contract.  Env 0 is made to fall at the first step (its body pushed into the ground), the
others run into a 3-step time limit, so episodes end at different steps."""
import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode
from gymnasium.wrappers import vector as vw

import taichi_quad as tq

pytestmark = pytest.mark.usefixtures("f32")
N, T = 4, 3


def _sink_env0(env):
    """Put env 0's body on the ground of the flat start pad (height 0): a fall at the next step."""
    q, qd = env.sim.get_state()
    q[0, 1] = 0.2
    env.sim.set_state(q, qd)


def _at_start(env, obs, i):
    """obs[i] is a first observation: joint angles of the start stance, at rest."""
    return np.allclose(obs[i, 4:20:2], env.stance[3:], atol=1e-5) and np.allclose(obs[i, 5:20:2], 0.0, atol=1e-5)


def _actions(rng):
    return rng.uniform(-3, 3, (N, 8)).astype(np.float32)  # out of range: ClipAction and the env clip


def test_next_step_is_the_default_and_gymnasiums_wrappers_stack():
    env = gym.make_vec("TaichiQuad-v0", num_envs=N, max_episode_steps=T)
    raw = env.unwrapped
    assert raw.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    vec = vw.NormalizeReward(vw.NormalizeObservation(vw.RecordEpisodeStatistics(vw.ClipAction(env))))
    rng = np.random.default_rng(0)
    vec.reset(seed=1)
    _sink_env0(raw)
    obs, r, term, trunc, info = vec.step(_actions(rng))  # step 1: env 0 falls
    assert term.tolist() == [True, False, False, False] and not trunc.any()
    assert info["_episode"].tolist() == [True, False, False, False] and info["episode"]["l"][0] == 1
    assert "final_obs" not in info and not _at_start(raw, raw._obs, 0)  # the true last observation
    last0 = raw._obs[0].copy()
    obs, r, term, trunc, info = vec.step(_actions(rng))  # step 2: env 0 is reset, not stepped
    assert r[0] == 0.0 and not term[0] and not trunc[0]
    assert not info["fell"][0] and not info["_fell"][0] and info["_fell"][1:].all()  # env 0 was not stepped
    assert _at_start(raw, raw._obs, 0) and not np.allclose(raw._obs[0], last0)
    assert raw.state()["episode_step"][0] == 0 and (raw.state()["episode_step"][1:] == 2).all()
    obs, r, term, trunc, info = vec.step(_actions(rng))  # step 3: envs 1-3 hit the time limit
    assert trunc.tolist() == [False, True, True, True] and not term.any()
    assert info["_episode"].tolist() == [False, True, True, True] and (info["episode"]["l"][1:] == T).all()
    assert (info["episode_length"][1:] == T).all() and info["_episode_length"].tolist() == [False, True, True, True]
    for _ in range(2):
        obs, r, term, trunc, info = vec.step(_actions(rng))  # step 4: 1-3 reset; step 5: env 0 truncates
    assert trunc.tolist() == [True, False, False, False]
    assert np.all(np.isfinite(obs)) and obs.shape == (N, 44)
    # the vector_kwargs route is refused by Gymnasium for native vector envs; kwargs reach the env
    with pytest.raises(gym.error.Error, match="vector_kwargs"):
        gym.make_vec("TaichiQuad-v0", num_envs=N, vector_kwargs=dict(autoreset_mode=AutoresetMode.SAME_STEP))
    with pytest.raises(ValueError, match="autoreset_mode"):
        gym.make_vec("TaichiQuad-v0", num_envs=N, autoreset_mode="sometimes")


def test_same_step_gives_final_obs_and_resets_in_the_step():
    env = gym.make_vec("TaichiQuad-v0", num_envs=N, max_episode_steps=T, autoreset_mode="same_step")
    raw = env.unwrapped
    assert raw.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    assert type(raw).metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP  # per instance, not per class
    with pytest.raises((ValueError, AssertionError)):  # Gymnasium's own rule for this wrapper (an assert in 1.1)
        vw.NormalizeObservation(env)
    vec = vw.NormalizeReward(vw.RecordEpisodeStatistics(vw.ClipAction(env)))
    rng = np.random.default_rng(0)
    vec.reset(seed=1)
    _sink_env0(raw)
    obs, r, term, trunc, info = vec.step(_actions(rng))
    assert term.tolist() == [True, False, False, False]
    assert info["_final_obs"].tolist() == [True, False, False, False]
    assert _at_start(raw, obs, 0) and not _at_start(raw, info["final_obs"], 0)
    assert info["final_info"]["fell"][0] and info["final_info"]["episode_length"][0] == 1
    assert info["_episode"][0] and info["episode"]["l"][0] == 1
    for step in (2, 3):
        obs, r, term, trunc, info = vec.step(_actions(rng))
    assert trunc.tolist() == [False, True, True, True]
    assert info["_final_obs"].tolist() == [False, True, True, True]
    assert all(_at_start(raw, obs, i) for i in (1, 2, 3))
    assert (info["episode"]["l"][1:] == T).all() and raw.state()["episode_step"][0] == 2


def test_disabled_needs_masked_resets():
    env = tq.QuadVecEnv(num_envs=N, max_episode_steps=T, autoreset_mode=AutoresetMode.DISABLED)
    vec = vw.NormalizeReward(vw.RecordEpisodeStatistics(env))
    rng = np.random.default_rng(0)
    vec.reset(seed=1)
    _sink_env0(env)
    obs, r, term, trunc, info = vec.step(_actions(rng))
    assert term.tolist() == [True, False, False, False] and "final_obs" not in info
    assert info["_episode_return"].tolist() == [True, False, False, False]
    assert info["episode_return"][0] == pytest.approx(info["episode"]["r"][0])  # the env's and the wrapper's
    with pytest.raises(RuntimeError, match="reset_mask"):
        vec.step(_actions(rng))
    assert env.needs_reset.tolist() == [True, False, False, False]
    before = obs.copy()
    mask = np.array([True, False, False, False])
    obs, info = vec.reset(options=dict(reset_mask=mask))
    assert not env.needs_reset.any()
    assert _at_start(env, env._obs, 0) and info["_x"].tolist() == mask.tolist()
    assert np.array_equal(obs[1:], before[1:]) and env.state()["episode_step"].tolist() == [0, 1, 1, 1]
    for _ in range(2):
        obs, r, term, trunc, info = vec.step(_actions(rng))
    assert trunc.tolist() == [False, True, True, True]
    assert not _at_start(env, env._obs, 1)  # not reset: DISABLED leaves the last observation
    with pytest.raises(ValueError, match="reset_mask"):
        env.reset(options=dict(reset_mask=np.ones(N)))
    with pytest.raises(ValueError, match="unknown options"):
        env.reset(options=dict(rest_mask=mask))
    obs, info = env.reset(options=dict(reset_mask=~mask))
    assert all(_at_start(env, obs, i) for i in (1, 2, 3))
