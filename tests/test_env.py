"""Gymnasium environments: layout, rewards, termination, autoreset, checker, bad input."""
import os
import subprocess
import sys

import numpy as np
import pytest
import gymnasium as gym

import taichi_quad as tq
from taichi_quad.envs.layout import OBS_DIM, OBS_LAYOUT, OBS_NAMES, obs_index
from taichi_quad.envs.rewards import RewardConfig, make_reward, reward_terms, total

pytestmark = pytest.mark.usefixtures("f32")


def _stance_action(env):
    return np.tile(env.stance_action, (env.num_envs, 1))


# ---------------------------------------------------------------- layout / observation
def test_layout_is_44_named_entries():
    assert OBS_DIM == 44 and len(OBS_NAMES) == 44
    assert [OBS_LAYOUT[k] for k in ("body", "joints", "contacts", "lidar")] == [
        slice(0, 4), slice(4, 20), slice(20, 24), slice(24, 44)]
    assert obs_index("knee3_velocity") == 19 and obs_index("contact0") == 20 and obs_index("lidar19") == 43


def test_observation_matches_state_and_ranges():
    env = tq.QuadVecEnv(num_envs=4, autoreset_mode="same_step")
    obs, _ = env.reset(seed=1)
    for _ in range(10):
        obs, *_ = env.step(env.action_space.sample())
    q, qd = env.sim.get_state()
    assert obs.dtype == np.float32 and obs.shape == (4, 44)
    assert np.allclose(obs[:, 0], q[:, 2]) and np.allclose(obs[:, 1], qd[:, 2])
    assert np.allclose(obs[:, 2], qd[:, 0]) and np.allclose(obs[:, 3], qd[:, 1])
    assert np.allclose(obs[:, 4:20:2], q[:, 3:]) and np.allclose(obs[:, 5:20:2], qd[:, 3:])
    assert set(np.unique(obs[:, 20:24])) <= {0.0, 1.0}
    assert np.all((obs[:, 24:] >= 0) & (obs[:, 24:] <= 1))
    assert np.allclose(obs[:, 24:], env.sim.lidar())
    assert np.all(np.isfinite(obs))
    assert env.observation_space.contains(obs)
    # the read API: a snapshot of what the observation was built from, copies
    st = env.state()
    assert np.allclose(st["q"], q) and np.allclose(st["qd"], qd) and np.allclose(st["lidar"], obs[:, 24:])
    assert st["foot_contacts"].shape == (4, 4) and np.array_equal(st["foot_contacts"], obs[:, 20:24] > 0.5)
    st["q"][:] = 0.0
    assert not np.allclose(env.state()["q"], 0.0)
    a = np.random.default_rng(0).uniform(-1, 1, (4, 8))
    assert np.allclose(env.targets_to_action(env.action_to_targets(a)), a)
    assert np.allclose(env.action_to_targets(env.stance_action), env.stance[3:])
    batch = env.courses()
    assert batch.n == 4 and batch[2].end_x == env.course(2).end_x
    batch.heights[:] = 99.0
    assert env.course(0).heights.max() < 99.0


def test_blind_env_zeroes_lidar():
    env = tq.QuadVecEnv(num_envs=2, blind=True, autoreset_mode="same_step")
    obs, _ = env.reset(seed=0)
    obs, *_ = env.step(env.action_space.sample())
    assert np.all(obs[:, 24:] == 0.0)


@pytest.fixture(scope="module")
def env3(f32):
    """One default 3-env QuadVecEnv for the tests that reset it first (each new env compiles
    its kernels again: about 8 s on 2 cores)."""
    return tq.QuadVecEnv(num_envs=3, autoreset_mode="same_step")


def test_action_maps_affinely_onto_joint_limits(env3):
    env = env3
    env.reset(seed=0)
    a = np.stack([-np.ones(8), np.zeros(8), np.ones(8)]).astype(np.float32)
    env.step(a)
    t = env.sim.targets
    assert np.allclose(t[0], env.joint_lo, atol=1e-6) and np.allclose(t[2], env.joint_hi, atol=1e-6)
    assert np.allclose(t[1], 0.5 * (env.joint_lo + env.joint_hi), atol=1e-6)



def test_gait_prior_targets_are_the_pattern_at_the_episode_time_plus_the_residual():
    """``EnvConfig(gait_prior=...)``: a zero action tracks the pattern's open-loop targets at
    the env's episode time, an action adds ``prior_residual`` of its half range, clipped to the
    limits, and a reset restarts the cycle."""
    from taichi_quad.envs.prior import pattern_targets, prior_pattern

    cfg = tq.EnvConfig(gait_prior="transverse_gallop", prior_freq=2.5, prior_residual=0.3)
    env = tq.QuadVecEnv(num_envs=2, config=cfg, autoreset_mode="disabled")
    env.reset(seed=0)
    phases, duty = prior_pattern("transverse gallop")
    dt, half = cfg.model.step_dt, 0.5 * (env.joint_hi - env.joint_lo)
    a = np.zeros((2, 8), np.float32)
    a[1] = np.linspace(-1.0, 1.0, 8)
    for k in range(5):
        env.step(a)
        base = pattern_targets(k * dt, phases, [2.5], [duty], [cfg.prior_hip_amp], [cfg.prior_knee_amp])[0]
        want = np.clip(base[None] + 0.3 * half * a, env.joint_lo, env.joint_hi)
        assert np.allclose(env.last_targets, want) and np.allclose(env.sim.targets, want, atol=1e-5)
    assert not np.allclose(env.last_targets[0], pattern_targets(0.0, phases, [2.5], [duty], [0.6], [0.9])[0])
    env.reset(seed=1)
    env.step(np.zeros((2, 8), np.float32))
    assert np.allclose(env.last_targets[0], np.clip(pattern_targets(0.0, phases, [2.5], [duty], [0.6], [0.9])[0],
                                                    env.joint_lo, env.joint_hi))


@pytest.mark.parametrize("kw, match", [
    (dict(gait_prior="moonwalk"), "unknown pattern"),
    (dict(gait_prior="trot", prior_freq=0.0), "prior_freq"),
    (dict(gait_prior="trot", prior_duty=1.0), "prior_duty"),
    (dict(gait_prior="trot", prior_residual=float("nan")), "prior_residual"),
    (dict(gait_prior="trot", prior_hip_amp=-0.1), "prior_hip_amp"),
])
def test_bad_gait_prior_settings_are_refused(kw, match):
    with pytest.raises(ValueError, match=match):
        tq.EnvConfig(**kw)

def test_prior_stance_is_where_the_pattern_holds_the_knee_at_its_stance_angle():
    """``pattern_stance`` marks the legs in stance exactly where ``pattern_targets`` keeps the
    knee at its stance angle (the swing bends it), over two cycles of every pattern."""
    from taichi_quad.analysis.gait import PATTERNS
    from taichi_quad.config import DEFAULT_STANCE
    from taichi_quad.envs.prior import pattern_phase, pattern_stance, pattern_targets

    t = np.linspace(0.0, 2.0, 401)
    for name, (phases, duty) in PATTERNS.items():
        n = len(t)
        args = (np.tile(phases, (n, 1)), np.full(n, 1.0))
        st = pattern_stance(t, *args, np.full(n, duty))
        knee = pattern_targets(t, *args, np.full(n, duty), np.full(n, 0.6), np.full(n, 0.9))[:, 1::2]
        theta = pattern_phase(t, *args)
        inner = (theta > 1e-6) & (np.abs(theta - duty) > 1e-6)  # off the switching instants
        assert np.array_equal(st[inner], np.isclose(knee, DEFAULT_STANCE[1])[inner]), name
        assert abs(st.mean() - duty) < 0.02, name  # each leg in stance for its duty of the cycle
    with pytest.raises(ValueError, match="duty"):
        pattern_stance(0.0, PATTERNS["trot"][0], [1.0], [1.0])


def test_phase_reward_counts_the_legs_whose_contact_agrees_with_the_prior():
    cfg = RewardConfig(mode="baseline", phase_weight=0.5)
    stance = np.array([[1, 1, 0, 0], [1, 1, 0, 0]], bool)  # against contacts [[1,1,0,0],[0,0,0,0]]
    t = _terms(cfg, stance=stance)
    assert t["phase"][0] == pytest.approx(0.5) and t["phase"][1] == pytest.approx(0.0)
    assert _terms(cfg, stance=~stance)["phase"][0] == pytest.approx(-0.5)
    assert "phase" not in _terms(RewardConfig(mode="baseline"))  # 0: no such term, presets unchanged
    with pytest.raises(ValueError, match="stance"):
        _terms(cfg)
    with pytest.raises(ValueError, match="phase_weight"):
        RewardConfig(phase_weight=-1.0)


def test_phase_reward_in_the_env_follows_the_prior_and_needs_one():
    from taichi_quad.envs.rewards import make_reward

    with pytest.raises(ValueError, match="gait_prior"):
        tq.EnvConfig(reward=make_reward("baseline", phase_weight=0.5))
    cfg = tq.EnvConfig(reward=make_reward("baseline", phase_weight=0.5), gait_prior="transverse_gallop")
    env = tq.QuadVecEnv(num_envs=4, config=cfg, autoreset_mode="same_step")
    env.reset(seed=0)
    seen = set()
    for _ in range(12):
        info = env.step(np.zeros((4, 8), np.float32))[-1]
        stance = env.prior_stance()
        alive = ~info["fell"]
        want = 0.5 * (2.0 * np.mean(env.last_outputs["foot_contacts"] == stance, axis=1) - 1.0)
        assert np.allclose(info["reward_phase"][alive], want[alive])
        seen |= set(np.round(info["reward_phase"][alive], 3).tolist())
    assert len(seen) > 1  # the term moves with the cycle
    with pytest.raises(ValueError, match="no gait prior"):
        tq.QuadVecEnv(num_envs=1).prior_stance()


def test_touchdown_term_charges_each_prior_stance_window_without_a_touchdown():
    from taichi_quad.envs.rewards import make_reward

    cfg = RewardConfig(mode="baseline", touchdown_weight=2.0)
    t = _terms(cfg, missed=np.array([[1, 0, 0, 0], [1, 1, 1, 0]], bool))
    assert t["touchdown"].tolist() == [-2.0, -6.0]
    assert "touchdown" not in _terms(RewardConfig(mode="baseline"))
    with pytest.raises(ValueError, match="missed"):
        _terms(cfg)
    with pytest.raises(ValueError, match="touchdown_weight"):
        RewardConfig(touchdown_weight=-1.0)
    with pytest.raises(ValueError, match="gait_prior"):
        tq.EnvConfig(reward=make_reward("baseline", touchdown_weight=1.0))
    # in the env, against a count from the prior's stance sequence and the foot contacts: a window
    # (a run of steps in stance) is missed at the step after it if no step of it, nor that one,
    # had the foot down
    n, steps = 8, 40
    env = tq.QuadVecEnv(num_envs=n, config=tq.EnvConfig(reward=make_reward("baseline", touchdown_weight=1.5),
                                                        gait_prior="transverse_gallop"), autoreset_mode="same_step")
    env.reset(seed=1)
    rng = np.random.default_rng(0)
    st, ct, rw, done = [], [], [], np.zeros(n, bool)
    for _ in range(steps):
        info = env.step(rng.uniform(-1, 1, (n, 8)).astype(np.float32))[-1]
        done |= info["fell"] | info["success"]
        st.append(env.prior_stance().copy())
        ct.append(env.last_outputs["foot_contacts"].astype(bool).copy())
        rw.append(info["reward_touchdown"].copy())
    st, ct, rw = np.array(st), np.array(ct), np.array(rw)
    want = np.zeros((steps, n))
    for e in range(n):
        for leg in range(4):
            k = 0
            while k < steps:
                if not st[k, e, leg]:
                    k += 1
                    continue
                a = k
                while k < steps and st[k, e, leg]:
                    k += 1
                if k < steps and not ct[a:k + 1, e, leg].any():
                    want[k, e] -= 1.5
    live = ~done
    assert live.any() and np.allclose(rw[:, live], want[:, live])
    assert (want[:, live] < 0).any() and (want[:, live] == 0).any()  # some windows skipped, some not
    # a saved state carries the open windows
    env2 = tq.QuadVecEnv(num_envs=n, config=env.config, autoreset_mode="same_step")
    env2.set_state_dict(env.get_state_dict())
    a = rng.uniform(-1, 1, (n, 8)).astype(np.float32)
    assert np.array_equal(env.step(a)[-1]["reward_touchdown"], env2.step(a)[-1]["reward_touchdown"])


# ---------------------------------------------------------------- rewards on crafted states
def _terms(cfg, **kw):
    n = 2
    base = dict(vx=np.array([4.0, 1.0]), vy=np.array([0.0, 0.5]), dx=np.array([0.16, 0.04]),
                pitch=np.array([0.1, -0.2]), pitch_prev=np.array([0.0, 0.0]),
                tau_abs=np.full((n, 8), 10.0), tau_max=np.full(8, 400.0), qdd_sq=np.full((n, 8), 100.0),
                contacts=np.array([[1, 1, 0, 0], [0, 0, 0, 0]], bool), fell=np.zeros(n, bool),
                success=np.zeros(n, bool))
    base.update(kw)
    return reward_terms(cfg, **base)


def test_drs_terms_hand_computed_and_coefficients_switch_with_contact():
    cfg = RewardConfig.paper(mode="drs")
    t = _terms(cfg)
    assert t["velocity"][0] == pytest.approx(1.0) and t["velocity"][1] == pytest.approx(1 - 0.5 * 9)
    # env 0: legs 0,1 in contact (4 joints with the text's small coefficients), legs 2,3 swing
    assert t["torque"][0] == pytest.approx(-(4 * 0.00024 * 10 + 4 * 0.00096 * 10))
    assert t["joint_acc"][0] == pytest.approx(-(4 * 0.0012 * 100 + 4 * 0.0024 * 100))
    # env 1: all swing
    assert t["torque"][1] == pytest.approx(-8 * 0.00096 * 10)
    table = _terms(RewardConfig.paper(mode="drs-table"))
    assert table["torque"][0] == pytest.approx(-(4 * 0.00096 * 10 + 4 * 0.00024 * 10))
    assert table["torque"][1] == pytest.approx(-8 * 0.00024 * 10)  # swing uses c5 in the table
    static = _terms(RewardConfig.paper(mode="static"))
    assert static["torque"][0] == pytest.approx(static["torque"][1]) == pytest.approx(-8 * 0.0006 * 10)
    # the text reading penalises swing more than contact, the table reading the reverse
    c1 = _terms(cfg, contacts=np.ones((2, 4), bool))["torque"][0]
    s1 = _terms(cfg, contacts=np.zeros((2, 4), bool))["torque"][0]
    assert c1 > s1


def test_velocity_target_floor_scales_and_fall():
    t = _terms(RewardConfig(mode="drs", target="vxvy", velocity_shape="quadratic"))
    assert t["velocity"][1] == pytest.approx(1 - 0.5 * (9 + 0.25))
    t = _terms(RewardConfig(mode="drs", velocity_floor=0.0, velocity_shape="quadratic"))
    assert t["velocity"][1] == 0.0
    # huber (default, delta 0.5): quadratic within 0.5 m/s of the target, then linear with the
    # same slope (1 - 0.5 * 0.5 * (2 * 3 - 0.5) at 3 m/s below the target), vy likewise
    t = _terms(RewardConfig(mode="drs"), vx=np.array([3.8, 1.0]))
    assert t["velocity"][0] == pytest.approx(1 - 0.5 * 0.04) and t["velocity"][1] == pytest.approx(1 - 0.25 * 5.5)
    t = _terms(RewardConfig(mode="drs", target="vxvy", huber_delta=1.0), vx=np.array([4.0, 4.0]),
               vy=np.array([0.5, 3.0]))
    assert t["velocity"][0] == pytest.approx(1 - 0.5 * 0.25) and t["velocity"][1] == pytest.approx(1 - 0.5 * 5.0)
    v = np.linspace(-2, 10, 121)  # continuous and monotone on each side of the target
    hv = _terms(RewardConfig(mode="drs"), vx=v, vy=np.zeros_like(v), dx=v * 0.04, pitch=np.zeros_like(v),
                pitch_prev=np.zeros_like(v), tau_abs=np.zeros((121, 8)), qdd_sq=np.zeros((121, 8)),
                contacts=np.zeros((121, 4), bool), fell=np.zeros(121, bool), success=np.zeros(121, bool))["velocity"]
    assert np.all(np.diff(hv[v <= 4]) > 0) and np.all(np.diff(hv[v >= 4]) < 0) and np.max(np.abs(np.diff(hv))) < 0.06
    with pytest.raises(ValueError, match="velocity_shape"):
        RewardConfig(velocity_shape="cubic")
    with pytest.raises(ValueError, match="huber_delta"):
        RewardConfig(huber_delta=0.0)
    t = _terms(RewardConfig(mode="drs", acc_scale=0.5, torque_scale=1.0, velocity_floor=None))
    assert t["joint_acc"][1] == pytest.approx(-0.5 * 8 * 0.0024 * 100)
    fell = _terms(RewardConfig(), fell=np.array([True, False]))
    assert total(fell)[0] == -300.0 and fell["velocity"][0] == 0.0 and fell["torque"][0] == 0.0


def test_baseline_reward_is_bipedal_walkers():
    t = _terms(RewardConfig(mode="baseline"))
    assert t["progress"][0] == pytest.approx(130 / 30 * 0.16)
    assert t["angle"][0] == pytest.approx(-5 * 0.1)
    assert t["torque"][0] == pytest.approx(-0.00035 * 80 * 8 * 10 / 400)
    assert total(_terms(RewardConfig(mode="baseline"), fell=np.array([True, True])))[0] == -100.0


def test_energy_reward_terms_hand_computed():
    cfg = RewardConfig(mode="energy", v_target=4.0, energy_weight=0.002, alive_scale=1.0)
    t = _terms(cfg, power=np.array([500.0, 0.0]))
    assert t["velocity"][0] == 0.0 and t["velocity"][1] == pytest.approx(-3.0)
    assert t["energy"][0] == pytest.approx(-1.0) and t["energy"][1] == 0.0
    assert t["alive"][0] == t["alive"][1] == pytest.approx(4.0)
    # standing still without spending energy earns nothing; running at the target earns v*
    assert total(_terms(cfg, vx=np.array([0.0, 4.0]), power=np.zeros(2)))[0] == pytest.approx(0.0)
    fell = _terms(make_reward("energy"), power=np.full(2, 100.0), fell=np.array([True, False]))
    assert total(fell)[0] == -300.0 and fell["energy"][0] == 0.0
    with pytest.raises(ValueError, match="power"):
        _terms(cfg)
    with pytest.raises(ValueError, match="energy_weight"):
        RewardConfig(mode="energy", energy_weight=-1.0)


def test_energy_reward_in_the_env_reports_power_and_does_not_teach_falling():
    env = tq.QuadVecEnv(num_envs=16, reward="energy", autoreset_mode="same_step")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    per_step, powers = {}, {}
    for kind in ("random", "stand"):
        rs = []
        for _ in range(60):
            q0 = env.state()["q"][:, 3:].copy()
            a = rng.uniform(-1, 1, (16, 8)) if kind == "random" else _stance_action(env)
            _, r, term, trunc, info = env.step(a)
            out = env.last_outputs
            alive = ~(term | trunc)
            want = np.sum(out["mean_abs_torques"] * np.abs(out["q"][:, 3:] - q0), axis=1) / env.sim.config.step_dt
            assert np.allclose(info["power"][alive], want[alive], rtol=1e-5) and np.all(info["power"] >= 0)
            assert np.allclose(info["reward_energy"][alive], -0.0008 * info["power"][alive])
            rs.append(r[~info["fell"]])
            powers.setdefault(kind, []).append(info["power"][alive])
        per_step[kind] = float(np.concatenate(rs).mean())
    # random actions draw ~4 kW, standing ~0.4 kW (docs/gait.md): both still beat falling
    assert np.mean(np.concatenate(powers["random"])) > np.mean(np.concatenate(powers["stand"]))
    assert per_step["random"] > -3.0 and per_step["stand"] > -3.0, per_step


def test_reward_modes_selectable_by_name_and_bad_names_rejected():
    for mode in ("drs", "drs-table", "static", "baseline"):
        env = tq.QuadVecEnv(num_envs=2, reward=mode, autoreset_mode="same_step")
        assert env.config.reward.mode == mode
    with pytest.raises(ValueError, match="reward"):
        tq.QuadVecEnv(num_envs=2, reward="nope")
    with pytest.raises(ValueError, match="target"):
        RewardConfig(target="vz")


@pytest.mark.parametrize("mode", ["drs", "drs-table", "static"])
def test_default_reward_does_not_teach_falling(mode):
    """Living must beat falling for untrained (random) and standing behaviour: with gamma 0.99
    the break-even per-step reward is -300 (1 - 0.99) = -3.  The literal paper reward fails."""
    env = tq.QuadVecEnv(num_envs=16, reward=mode, autoreset_mode="same_step")
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    per_step = {}
    for kind in ("random", "stand"):
        rs = []
        for _ in range(60):
            a = rng.uniform(-1, 1, (16, 8)) if kind == "random" else _stance_action(env)
            _, r, term, trunc, info = env.step(a)
            rs.append(r[~info["fell"]])
        per_step[kind] = float(np.concatenate(rs).mean())
    assert per_step["random"] > -3.0 and per_step["stand"] > -3.0, per_step
    paper = tq.QuadVecEnv(num_envs=16, reward=RewardConfig.paper(mode=mode), autoreset_mode="same_step")
    paper.reset(seed=0)
    rs = [paper.step(_stance_action(paper))[1] for _ in range(20)]
    assert np.mean(rs) < -3.0  # standing still under the literal reward: falling is "cheaper"


# ---------------------------------------------------------------- termination
def _env_with_terrain(terrain, **kw):
    env = tq.QuadVecEnv(num_envs=1, **kw, autoreset_mode="same_step")
    env.reset(seed=0)
    env.set_course(terrain)
    assert env.course(0).end_x == terrain.end_x and np.array_equal(env.course(0).gaps, terrain.gaps)
    return env


def test_fall_into_a_gap_terminates_with_p_fall():
    x = 6.0
    # a 4 m pit (the widest course gap) right under the front feet: the front drops in, the body hits
    terrain = tq.Terrain.from_primitives([tq.Flat(0.0), tq.Gap(x + 2.5, x + 6.5, -8.0)], end_x=90.0)
    env = _env_with_terrain(terrain)  # the robot stands at the start pose, x = 6 m
    fell = False
    for _ in range(60):
        obs, r, term, trunc, info = env.step(_stance_action(env))
        if term[0]:
            fell = True
            assert info["fell"][0] and not info["success"][0]
            assert r[0] == -300.0 and info["reward_fall"][0] == -300.0
            assert info["_final_obs"][0] and info["final_info"]["fell"][0]
            break
    assert fell


def test_success_at_the_end_line():
    terrain = tq.Terrain.from_primitives([tq.Flat(0.0)], end_x=6.5)
    env = _env_with_terrain(terrain)
    env.sim.set_body_force(np.array([[300.0, 0.0, 0.0]]))  # shove it over the line
    for _ in range(50):
        obs, r, term, trunc, info = env.step(_stance_action(env))
        if term[0]:
            assert info["success"][0] and not info["fell"][0]
            assert info["final_info"]["success"][0]
            return
    pytest.fail("never crossed the end line")


def test_truncation_at_time_limit_counts_as_failure_not_fall():
    env = tq.QuadVecEnv(num_envs=2, max_episode_steps=5, rough=False, autoreset_mode="same_step")
    env.reset(seed=0)
    for i in range(5):
        obs, r, term, trunc, info = env.step(_stance_action(env))
    assert trunc.all() and not term.any()
    assert not info["fell"].any() and not info["success"].any()
    fi = info["final_info"]
    assert fi["_episode_length"].all() and np.all(fi["episode_length"] == 5)


# ---------------------------------------------------------------- autoreset / API contract
def test_same_step_autoreset_final_obs_and_masks():
    env = tq.QuadVecEnv(num_envs=3, max_episode_steps=4, autoreset_mode="same_step")
    assert env.metadata["autoreset_mode"] == gym.vector.AutoresetMode.SAME_STEP
    obs, _ = env.reset(seed=3)
    for _ in range(3):
        obs, r, term, trunc, info = env.step(_stance_action(env))
        assert "final_obs" not in info
    obs, r, term, trunc, info = env.step(_stance_action(env))
    assert trunc.all()
    assert info["_final_obs"].all() and info["final_obs"].shape == (3, 44)
    # the returned obs is the new episode's first: the robot is back at the start pose
    q, _ = env.sim.get_state()
    assert np.allclose(q[:, 0], env.stance[0], atol=1e-5)
    assert np.allclose(obs[:, 4:20:2], env.stance[3:], atol=1e-5)
    assert not np.allclose(info["final_obs"], obs)
    for k, v in info.items():
        if not k.startswith("_") and k not in ("final_obs", "final_info"):
            assert f"_{k}" in info and v.shape[0] == 3


CHECK_EVERY_ID = """
import warnings
import gymnasium as gym
import taichi_quad as tq
from gymnasium.utils.env_checker import check_env
from taichi_quad.envs.viewer import ViewerWarning

tq.init("cpu")
ids = [i for i in gym.registry if i.startswith("TaichiQuad")]
for env_id in ids:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env = gym.make(env_id)
        check_env(env.unwrapped)  # every check, the render check in both modes included
        env.close()
        env.close()
    msgs = [str(w.message) for w in caught]
    viewer = [m for m, w in zip(msgs, caught) if issubclass(w.category, ViewerWarning)]
    # the human-mode env check_env made drew off-screen, and said so once, with the hint
    assert len(viewer) == 1 and "analysis/video.py" in viewer[0], (env_id, msgs)
    assert not [m for m in msgs if "out of date" in m], (env_id, msgs)
    deprecated = [m for m, w in zip(msgs, caught) if issubclass(w.category, DeprecationWarning) and "TaichiQuad" in m]
    assert bool(deprecated) == (env_id in tq.envs.DEPRECATED_IDS), (env_id, msgs)
print("checked", " ".join(ids))
"""


def test_check_env_passes_on_every_registered_id_without_a_display(tmp_path):
    """Gymnasium's checker re-creates the env in every advertised render mode, "human" too: on a
    machine without a display (no DISPLAY, WAYLAND_DISPLAY or SDL_VIDEODRIVER) it must pass."""
    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY", "SDL_VIDEODRIVER")}
    r = subprocess.run([sys.executable, "-c", CHECK_EVERY_ID], capture_output=True, text=True, timeout=1500,
                       cwd=tmp_path, env=env)
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-3000:]
    checked = r.stdout.strip().splitlines()[-1].split()[1:]
    assert set(checked) == set(tq.envs.ENV_IDS) | set(tq.envs.DEPRECATED_IDS)


def test_registered_ids_and_the_vector_render_contract():
    assert set(tq.envs.ENV_IDS) == {"TaichiQuad-v0", "TaichiQuadFlat-v0", "TaichiQuadChallenging-v0",
                                    "TaichiQuadChallengingFlat-v0", "TaichiQuadVision-v0", "TaichiQuadVisionFlat-v0"}
    assert tq.envs.env_kwargs("TaichiQuad-v1") == tq.envs.env_kwargs("TaichiQuadChallenging-v0")
    env = gym.make("TaichiQuad-v0")
    assert env.unwrapped.config.course.rough
    flat = gym.make("TaichiQuadFlat-v0")
    assert not flat.unwrapped.config.course.rough
    vec = gym.make_vec("TaichiQuad-v0", num_envs=5, render_mode="rgb_array", render_size=(60, 40))
    assert isinstance(vec, tq.QuadVecEnv) and vec.num_envs == 5
    assert vec.render() is None  # nothing to draw before the first reset
    obs, _ = vec.reset(seed=0)
    assert obs.shape == (5, 44)
    frames = vec.render()  # Gymnasium 1.x vector envs: one frame per env, before the first step too
    assert isinstance(frames, tuple) and len(frames) == 5
    assert all(f.shape == (40, 60, 3) and f.dtype == np.uint8 for f in frames)
    assert np.array_equal(frames[3], vec.frame(3)) and not np.array_equal(frames[0], frames[3])
    obs, r, term, trunc, info = vec.step(vec.action_space.sample())
    assert r.shape == (5,) and term.dtype == bool
    with pytest.raises(ValueError, match="i: must be in"):
        vec.frame(5)
    vec.close()
    vec.close()  # safe twice, and without a window


# Gymnasium's vector wrappers (RecordEpisodeStatistics and the others) in each autoreset mode:
# tests/test_autoreset.py


# ---------------------------------------------------------------- bad input, blow-ups, determinism
@pytest.mark.parametrize("bad, match", [
    (np.zeros((3, 7), np.float32), "shape"),
    (np.zeros((2, 3, 8), np.float32), "shape"),
    (np.zeros((3, 8), np.int64), "dtype"),
    (np.full((3, 8), np.nan, np.float32), "non-finite"),
    (np.full((3, 8), np.inf), "non-finite"),
    ([["a"] * 8] * 3, "dtype"),
])
def test_bad_actions_raise_without_state_change(bad, match, env3):
    env = env3
    env.reset(seed=0)
    env.step(env.action_space.sample())
    before = env.sim.get_state()
    t_before = env.state()["episode_step"]
    with pytest.raises(ValueError, match=match):
        env.step(bad)
    after = env.sim.get_state()
    assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])
    assert np.array_equal(t_before, env.state()["episode_step"])


def test_blowup_in_one_env_resets_it_and_flags_it(env3):
    env = env3
    env.reset(seed=0)
    count0 = env.blowup_count
    q, qd = env.sim.get_state()
    qd[1, 2] = 1e5  # sabotage env 1
    env.sim.set_state(q, qd)
    obs, r, term, trunc, info = env.step(_stance_action(env))
    assert info["blowup"].tolist() == [False, True, False]
    assert trunc[1] and not term[1] and r[1] == 0.0
    assert env.blowup_count == count0 + 1
    assert np.all(np.isfinite(obs))
    assert not env.sim.blowup_flags.any()  # env 1 was reset
    obs, r, term, trunc, info = env.step(_stance_action(env))
    assert not info["blowup"].any()


def test_start_conditions_replay_a_seeded_reset(env3):
    """start_conditions(config, seed, n) are the courses and pushes reset(seed=seed) installs, and
    reset(options=dict(courses=..., pushes=...)) replays that reset's trajectory exactly."""
    from taichi_quad.envs import start_conditions

    env = env3
    courses, pushes = start_conditions(env.config, 78, 3)
    rng = np.random.default_rng(3)
    acts = [np.clip(env.stance_action + rng.uniform(-0.2, 0.2, (3, 8)), -1, 1).astype(np.float32) for _ in range(20)]

    def run(**reset_kw):
        obs, _ = env.reset(**reset_kw)
        out = [obs]
        for a in acts:
            obs, r, term, trunc, _ = env.step(a)
            assert not (term | trunc).any()  # no autoreset: it would draw from the env's own pool
            out += [obs, np.repeat(r[:, None], 44, 1).astype(np.float32)]
        return np.stack(out)

    obs, _ = env.reset(seed=78)
    got = env.courses()
    for f in ("heights", "x0", "dx", "n_boxes", "n_gaps", "end_x"):
        assert np.array_equal(getattr(got, f), getattr(courses, f)), f
    assert np.allclose(env.sim.body_forces[:, 0], pushes, rtol=1e-6)
    seeded = run(seed=78)
    assert np.array_equal(run(seed=1, options=dict(courses=courses, pushes=pushes)), seeded)
    assert not np.array_equal(run(seed=1), seeded)
    for bad, match in ((dict(courses=courses.rows(slice(0, 2))), "2 courses for 3 envs"),
                       (dict(courses="flat"), "TerrainBatch"), (dict(pushes=[0.0, np.nan, 0.0]), "finite"),
                       (dict(pushes=np.zeros(2)), "3 finite")):
        with pytest.raises(ValueError, match=match):
            env.reset(options=bad)
    with pytest.raises(ValueError, match="curriculum"):
        start_conditions(env.config.replace(curriculum=True), 78, 3)
    # with a mask: one row per env reset, the others keep their courses
    before = env.courses()
    env.reset(options=dict(reset_mask=np.array([False, True, False]), courses=courses.rows([2]), pushes=[5.0]))
    after = env.courses()
    assert np.array_equal(after.heights[1], courses.heights[2]) and after.end_x[1] == courses.end_x[2]
    assert np.array_equal(after.heights[[0, 2]], before.heights[[0, 2]])
    assert env.sim.body_forces[1, 0] == 5.0


def test_same_seed_same_trajectory():
    """reset(seed) reproduces courses, pushes and trajectories (one env, reset three times)."""
    env = tq.QuadVecEnv(num_envs=4, max_episode_steps=20, autoreset_mode="same_step")

    def run(seed):
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(7)
        out = [obs]
        for _ in range(30):
            obs, r, *_ = env.step(rng.uniform(-1, 1, (4, 8)).astype(np.float32))
            out.append(obs)
            out.append(r[:, None].repeat(44, 1).astype(np.float32))
        return np.stack(out)

    a, c, b = run(5), run(6), run(5)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_single_env_api_and_render():
    env = tq.QuadEnv(render_mode="rgb_array")
    assert env.render() is None  # before the first reset
    obs, info = env.reset(seed=0)
    assert obs.shape == (44,)
    assert env.render().shape == (400, 600, 3)  # a frame before the first step
    obs, r, term, trunc, info = env.step(env.action_space.sample())
    assert isinstance(r, float) and isinstance(info["x"], float)
    frame = env.render()
    assert frame.shape == (400, 600, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) >= 5  # sky, ground, body, legs, rays
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3, np.float32))


def test_privileged_observation_is_the_terrain_height_ahead():
    from taichi_quad.envs.layout import PRIVILEGED_AHEAD

    with pytest.raises(ValueError, match="blind and privileged"):
        tq.envs.EnvConfig(blind=True, privileged=True)
    cfg = tq.envs.EnvConfig(privileged=True)
    env = tq.QuadVecEnv(num_envs=2, config=cfg, autoreset=False)
    env.reset(seed=0)
    lc = cfg.lidar
    q = env.state()["q"]
    front = q[0, 0] + lc.origin[0]
    # flat ground, a 3 m box 4-7 m ahead of the front face, a gap 12-15 m ahead with its floor at -8 m
    t = tq.Terrain.from_primitives([tq.Flat(0.0), tq.Box(front + 4.0, front + 7.0, -2.0, 3.0),
                                    tq.Gap(front + 12.0, front + 15.0, -8.0)])
    env.set_course(t, [0])
    obs, *_ = env.step(np.tile(env.stance_action, (2, 1)).astype(np.float32))
    q = env.state()["q"]
    ahead = q[0, 0] + lc.origin[0] + PRIVILEGED_AHEAD - front  # where the points are now, from the old front
    want = np.where((ahead >= 4.0) & (ahead <= 7.0), 3.0, np.where((ahead >= 12.0) & (ahead <= 15.0), -8.0, 0.0))
    got = obs[0, OBS_LAYOUT["lidar"]]
    assert got == pytest.approx(np.clip((q[0, 1] - want) / lc.max_range, 0, 1), abs=1e-5)
    assert len(np.unique(np.round(got, 4))) == 3  # ground, box top, gap floor all seen
    assert not np.allclose(got, env.state()["lidar"][0])  # not the LiDAR's reading


def test_privileged_points_at_the_lidar_footprint():
    from taichi_quad.envs.layout import privileged_footprint

    with pytest.raises(ValueError, match="privileged_points"):
        tq.envs.EnvConfig(privileged=True, privileged_points="everywhere")
    with pytest.raises(ValueError, match="above the ground"):
        privileged_footprint(tq.LidarConfig(), 0.0)
    # on the flat start pad, level and still, the heights at the footprint are the LiDAR's own
    # distances times the sines of the rays' angles: each point is where a ray lands
    cfg = tq.envs.EnvConfig(privileged=True, privileged_points="lidar")
    env = tq.QuadVecEnv(num_envs=1, config=cfg, autoreset=False)
    env.reset(seed=0)
    lc = cfg.lidar
    t = tq.Terrain.from_primitives([tq.Flat(0.0)])
    env.set_course(t, [0])
    ahead = env.privileged_ahead
    assert ahead[0] == pytest.approx(0.0, abs=1e-9) and np.all(np.diff(ahead) > 0) and ahead[-1] < lc.max_range
    h = env.stance[1] + lc.origin[1]
    down = -np.deg2rad(np.linspace(lc.angle_min, lc.angle_max, lc.n_rays))
    hits = lc.max_range * np.sin(down) >= h
    assert ahead[hits] == pytest.approx(h / np.tan(down[hits]))
    assert 10 <= hits.sum() < lc.n_rays  # the shallowest rays of the fan reach no ground
    scan = env.privileged_scan()[0]
    assert scan == pytest.approx(np.full(lc.n_rays, h / lc.max_range), abs=1e-5)  # level ground everywhere
    assert np.sum(ahead < 6.0) == 12  # as dense near the body as the LiDAR; "uniform" has 6 there



def test_privileged_obstacles_are_the_next_obstacles_exactly():
    from taichi_quad.envs.layout import PRIVILEGED_OBSTACLES, PRIVILEGED_UNDER
    from taichi_quad.terrain import next_obstacles

    cfg = tq.envs.EnvConfig(privileged=True, privileged_points="obstacles")
    env = tq.QuadVecEnv(num_envs=2, config=cfg, autoreset=False)
    env.reset(seed=0)
    assert env.privileged_ahead is None
    lc, half = cfg.lidar, 0.5 * cfg.model.body_length
    q = env.state()["q"]
    hind = q[0, 0] - half
    # a gap that started behind the hind face and ends under the body, a 3 m box ahead, a gap
    # beyond it, a box out of range: listed by near edge, the first one included
    t = tq.Terrain.from_primitives([tq.Flat(0.0), tq.Gap(hind - 3.0, hind + 2.0, -8.0),
                                    tq.Box(hind + 14.0, hind + 17.0, -2.0, 3.0), tq.Gap(hind + 22.0, hind + 26.5, -8.0),
                                    tq.Box(hind + 40.0, hind + 41.0, -2.0, 1.0)])
    env.set_course(t, [0])
    got = env.privileged_scan()[0]
    y = q[0, 1]
    want = [0, 0, 2 / 20, y / 20,  # the gap under the hind legs: near edge clipped to the hind face
            1, 14 / 20, 17 / 20, (y - 3) / 20,
            0, 22 / 20, 26.5 / 20, y / 20,
            1, 1, 1, (y - 1) / 20]  # beyond the range: edges clipped to 1, but a stump
    under_x = q[0, 0] + half * PRIVILEGED_UNDER - hind
    want += [(y + 8) / 20 if u <= 2.0 else y / 20 for u in under_x]  # over the gap: its floor, 8 m down
    assert got == pytest.approx(np.clip(want, 0, 1), abs=1e-5)
    assert len(got) == lc.n_rays == 4 * PRIVILEGED_OBSTACLES + len(PRIVILEGED_UNDER)
    # fewer obstacles than slots: the rest read (0, 1, 1, 1); the observation is what step returns
    env.set_course(tq.Terrain.from_primitives([tq.Flat(0.0), tq.Box(hind + 12.0, hind + 13.0, -2.0, 2.0)]), [1])
    obs, *_ = env.step(np.tile(env.stance_action, (2, 1)).astype(np.float32))
    row = obs[1, OBS_LAYOUT["lidar"]]
    assert row[4:16] == pytest.approx([0, 1, 1, 1] * 3) and row[0] == 1.0
    assert row[1] == pytest.approx((12.0 - (env.state()["q"][1, 0] - half - hind)) / 20, abs=1e-5)
    with pytest.raises(ValueError, match="k: must be"):
        next_obstacles(env._terrain, np.zeros(2), 0)


def test_noisy_lidar_adds_noise_and_dropout_and_refuses_bad_values():
    for bad in (dict(lidar_noise=-0.1), dict(lidar_dropout=1.0), dict(lidar_noise=float("nan")),
                dict(lidar_noise=0.01, blind=True), dict(lidar_dropout=0.1, privileged=True)):
        with pytest.raises(ValueError, match="lidar_"):
            tq.envs.EnvConfig(**bad)
    cfg = tq.envs.EnvConfig(lidar_noise=0.02, lidar_dropout=0.25)
    env = tq.QuadVecEnv(num_envs=2, config=cfg, autoreset=False)
    obs, _ = env.reset(seed=0)
    dists, drops = [], []
    for _ in range(20):
        obs, *_ = env.step(np.tile(env.stance_action, (2, 1)).astype(np.float32))
        exact = env.state()["lidar"]
        seen = obs[:, OBS_LAYOUT["lidar"]]
        hit = exact < 0.9  # rays that hit something: a dropout shows as 1.0
        drops.append(seen[hit] == 1.0)
        dists.append((seen - exact)[hit & (seen < 1.0)])
    d = np.concatenate(dists)
    assert 0.15 < np.mean(np.concatenate(drops)) < 0.35  # about a quarter drop out
    assert 0.01 < np.std(d) < 0.03 and abs(np.mean(d)) < 0.005  # the noise: unbiased, sd 0.02
