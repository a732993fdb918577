"""Physics against analytic mechanics (float64 on the CPU)."""
import math

import numpy as np
import pytest

import taichi_quad as tq
from conftest import passive

pytestmark = pytest.mark.usefixtures("f64")


# implicit contacts at a 5 ms substep, 2.9x past the explicit contact law's bound (1.73 ms)
IMPLICIT = dict(contact_integrator="implicit", substeps=2)
INTEGRATORS = {"explicit": {}, "implicit": IMPLICIT}


def _run(sim, seconds):
    ticks = int(round(seconds / sim.config.pd_dt))
    sim.step(n_ticks=ticks)


def test_free_fall_matches_half_g_t_squared():
    cfg = passive()
    sim = tq.Simulator(2, cfg)
    q = np.tile(sim.model.stance_q(0.3, -0.6, height_above=100.0), (2, 1))
    sim.set_state(q)
    T = 2.0
    _run(sim, T)
    q1, qd1 = sim.get_state()
    drop = q[:, 1] - q1[:, 1]
    expected = 0.5 * 10.0 * T**2
    assert np.all(np.abs(drop / expected - 1) < 1e-3), drop
    assert np.allclose(qd1[:, 1], -10.0 * T, rtol=1e-9)
    assert np.allclose(q1[:, 3:], q[:, 3:], atol=1e-9)  # uniform gravity: no internal motion


def _double_pendulum_slow_mode(cfg, model):
    """Linearised compound double pendulum (two uniform rods) hanging from a fixed hip."""
    m1, m2 = cfg.upper_mass, cfg.lower_mass
    l1, l2 = cfg.upper_length, cfg.lower_length
    a1, a2 = l1 / 2, l2 / 2
    I1, I2 = model.upper_inertia, model.lower_inertia
    g = -cfg.gravity
    M = np.array([[I1 + m1 * a1**2 + m2 * l1**2, m2 * l1 * a2], [m2 * l1 * a2, I2 + m2 * a2**2]])
    K = np.diag([g * (m1 * a1 + m2 * l1), g * m2 * a2])
    w2, vecs = np.linalg.eig(np.linalg.solve(M, K))
    i = int(np.argmin(w2.real))
    return 2 * math.pi / math.sqrt(w2[i].real), vecs[:, i].real  # period, mode in absolute angles


def test_pinned_leg_double_pendulum_period():
    cfg = passive(fixed_base=True)
    sim = tq.Simulator(1, cfg)
    period, mode = _double_pendulum_slow_mode(cfg, sim.model)
    amp = 0.01 / np.abs(mode).max()
    phi = amp * mode  # absolute angles of upper and lower leg
    q = np.zeros(11)
    q[1] = 100.0
    q[3], q[4] = phi[0], phi[1] - phi[0]  # hip, knee relative to the upper leg
    sim.set_state(q[None])
    hips = []
    for _ in range(int(4 * period / cfg.pd_dt)):
        sim.tick()
        hips.append(sim.get_state()[0][0, 3])
    h = np.array(hips)
    t = cfg.pd_dt * np.arange(1, len(h) + 1)
    # upward zero crossings, linearly interpolated
    idx = np.nonzero((h[:-1] < 0) & (h[1:] >= 0))[0]
    tc = t[idx] + (t[idx + 1] - t[idx]) * (-h[idx]) / (h[idx + 1] - h[idx])
    measured = np.diff(tc).mean()
    assert len(tc) >= 3
    assert abs(measured / period - 1) < 0.01, (measured, period)
    # the other legs hang still
    q_end = sim.get_state()[0][0]
    assert np.allclose(q_end[5:], 0.0, atol=1e-12)


def _flight(substeps, seconds=2.0, seed=0):
    cfg = passive(gravity=0.0, substeps=substeps)
    sim = tq.Simulator(4, cfg)
    rng = np.random.default_rng(seed)
    q = np.tile(sim.model.stance_q(0.3, -0.6, height_above=50.0), (4, 1))
    q[:, 3:] += rng.uniform(-0.3, 0.3, (4, 8))
    qd = rng.uniform(-1, 1, (4, 11))
    sim.set_state(q, qd)
    E0 = sim.model.energy(q, qd)["total"]
    M0 = sim.model.momentum(q, qd)
    _run(sim, seconds)
    q1, qd1 = sim.get_state()
    E1 = sim.model.energy(q1, qd1)["total"]
    M1 = sim.model.momentum(q1, qd1)
    return np.abs(E1 / E0 - 1).max(), M0, M1


def test_flight_energy_drift_small_and_shrinks_with_dt():
    drift_default, _, _ = _flight(10)  # dt = 1 ms, the default
    drift_fine, _, _ = _flight(40)  # dt = 0.25 ms
    assert drift_default < 1e-3, drift_default
    assert drift_fine < 0.5 * drift_default, (drift_fine, drift_default)


def test_flight_conserves_linear_and_angular_momentum():
    _, M0, M1 = _flight(10)
    P0, P1 = M0["linear"], M1["linear"]
    L0, L1 = M0["angular"], M1["angular"]
    assert np.all(np.linalg.norm(P1 - P0, axis=1) <= 1e-6 * np.linalg.norm(P0, axis=1))
    assert np.all(np.abs(L1 - L0) <= 1e-6 * np.abs(L0))


RIGID_Q = np.array([0, 0, 0, 0.05, -0.1, 0.05, -0.1, 0.05, -0.1, 0.05, -0.1], dtype=float)


def _rigid_config(mu, **kw):
    """A rigid robot: its joints locked by tight limits at RIGID_Q's."""
    return tq.ModelConfig(kp=0.0, kd=0.0, joint_lower=tuple(RIGID_Q[3:] - 1e-5), joint_upper=tuple(RIGID_Q[3:] + 1e-5),
                          speed_limits=False, friction=mu, body_friction=mu, **kw)


def _slope_run(angle, mu, seconds=2.0, **kw):
    """A rigid robot (joints locked by tight limits) standing on a plane inclined by ``angle``."""
    q0 = RIGID_Q.copy()
    q0[2] = angle
    cfg = _rigid_config(mu, **kw)
    slope = math.tan(angle)
    xs = np.linspace(-60, 60, 241)
    terrain = tq.Terrain(heights=slope * xs, x0=-60.0, dx=0.5)
    sim = tq.Simulator(1, cfg, terrain=terrain)
    # place the body so that the lowest foot is 1 mm inside the plane
    model = sim.model
    feet = model.forward_kinematics(q0)["foot"][0]
    d = (feet[:, 1] - slope * feet[:, 0]) * math.cos(angle)
    n = np.array([-math.sin(angle), math.cos(angle)])
    q0[0:2] -= (d.min() + 1e-3) * n
    sim.set_state(q0[None])
    _run(sim, 0.5)  # settle
    x_start = sim.get_state()[0][0, 0:2].copy()
    along = np.array([math.cos(angle), math.sin(angle)])
    _run(sim, seconds / 2)
    v_mid = float(sim.get_state()[1][0, 0:2] @ along)
    _run(sim, seconds / 2)
    q1, qd1 = sim.get_state()
    disp = float((q1[0, 0:2] - x_start) @ along)  # + uphill
    accel = (float(qd1[0, 0:2] @ along) - v_mid) / (seconds / 2)
    return disp, accel, sim


@pytest.mark.parametrize("contacts", INTEGRATORS)
@pytest.mark.parametrize("ratio", [0.9, 1.1])
def test_body_on_slope_slides_iff_tan_exceeds_mu(ratio, contacts):
    mu = 0.5
    angle = math.atan(ratio * mu)
    disp, accel, sim = _slope_run(angle, mu, seconds=2.0, **INTEGRATORS[contacts])
    assert not sim.body_contacts[0]
    if ratio < 1:
        assert abs(disp) < 1e-3, disp  # static friction holds: no creep
        assert abs(accel) < 1e-2  # (velocity jitter of the locked joints only)
    else:
        # sliding down with Coulomb's a = g (sin - mu cos)
        a = 10.0 * (math.sin(angle) - mu * math.cos(angle))
        assert disp < -0.1
        assert -accel == pytest.approx(a, rel=0.01)


def _limit_sim(**kw):
    cfg = tq.ModelConfig(kp=4000.0, kd=0.0, torque_limit=1e5, fixed_base=True, **kw)
    sim = tq.Simulator(2, cfg)
    q = np.tile(sim.model.stance_q(0.0, -0.85, height_above=100.0), (2, 1))
    sim.set_state(q)
    return sim, cfg


def test_joint_limits_hold_under_largest_torque():
    sim, cfg = _limit_sim(speed_limits=False)
    lo, hi = np.array(cfg.joint_lower), np.array(cfg.joint_upper)
    targets = sim.get_state()[0][:, 3:].copy()
    targets[0, 0::2] = hi[0::2] + 5.0  # env 0: hips pushed past their upper limit
    targets[1, 1::2] = lo[1::2] - 5.0  # env 1: knees pushed past their lower limit
    worst = 0.0
    for _ in range(100):
        sim.tick(targets)
        q = sim.get_state()[0][:, 3:]
        worst = max(worst, float(np.max(q - hi)), float(np.max(lo - q)))
    tau = sim.torques
    assert np.all(tau[0, 0::2] > 1e4) and np.all(tau[1, 1::2] < -1e4)  # pushed hard to the end
    assert worst <= 1e-9, worst
    q = sim.get_state()[0][:, 3:]
    assert np.allclose(q[0, 0::2], hi[0::2], atol=1e-9) and np.allclose(q[1, 1::2], lo[1::2], atol=1e-9)


def test_joint_speed_clipping():
    sim, cfg = _limit_sim(speed_limits=True, joint_limits=False)
    vmax = np.array(cfg.joint_speed_limit)
    targets = np.full((2, 8), 3.0)
    targets[1] = -3.0
    peak = np.zeros(8)
    for _ in range(20):
        sim.tick(targets)
        peak = np.maximum(peak, np.abs(sim.get_state()[1][:, 3:]).max(0))
    assert np.all(peak <= vmax * (1 + 1e-9)), peak
    assert np.all(peak >= vmax * 0.999)  # saturated: the clip is what limited the speed
    # same push without clipping goes far faster, so the assertion above can fail
    sim2, _ = _limit_sim(speed_limits=False, joint_limits=False)
    sim2.tick(targets)
    sim2.tick(targets)
    assert np.abs(sim2.get_state()[1][:, 3:]).max() > 2 * vmax.max()


@pytest.mark.parametrize("contacts", INTEGRATORS)
def test_standing_robot_stays_upright_for_10_s(contacts):
    sim = tq.Simulator(1, tq.ModelConfig(**INTEGRATORS[contacts]))
    stance = tq.config.DEFAULT_STANCE
    q = sim.model.stance_q(*stance, height_above=0.0)
    sim.set_state(q[None])
    sim.set_targets(q[None, 3:])
    heights = []
    for _ in range(250):  # 10 s
        sim.step()
        s, sd = sim.get_state()
        assert np.all(np.isfinite(s)) and np.all(np.isfinite(sd))
        assert not sim.body_contacts[0]
        heights.append(s[0, 1])
        assert abs(s[0, 2]) < 0.1  # upright
    assert min(heights) > 0.8 * q[1]
    assert sim.foot_contacts[0].all()


def test_external_body_force_accelerates_com():
    cfg = passive(gravity=0.0)
    sim = tq.Simulator(1, cfg)
    q = sim.model.stance_q(0.3, -0.6, height_above=50.0)
    sim.set_state(q[None])
    sim.set_body_force(np.array([[13.63, 0.0, 0.0]]))  # 1 m/s^2 on the whole robot
    _run(sim, 1.0)
    q1, qd1 = sim.get_state()
    P = sim.model.momentum(q1, qd1)["linear"][0]
    assert P[0] == pytest.approx(13.63, rel=1e-9)
    com0 = sim.model.centre_of_mass(q[None])[0]
    com1 = sim.model.centre_of_mass(q1)[0]
    assert com1[0] - com0[0] == pytest.approx(0.5, rel=2e-3)


def test_passive_drop_with_joint_limits_never_gains_energy():
    """A limp robot (joint limits and speed clipping on) dropped on its feet: contacts and
    limit stops may only dissipate energy."""
    cfg = tq.ModelConfig(kp=0.0, kd=0.0)
    n = 6
    sim = tq.Simulator(n, cfg)
    rng = np.random.default_rng(2)
    q = np.tile(sim.model.stance_q(0.3, -0.6, height_above=2.0), (n, 1))
    lo, hi = np.array(cfg.joint_lower), np.array(cfg.joint_upper)
    q[:, 3:] = rng.uniform(lo, hi, (n, 8))
    q[:, 2] = rng.uniform(-0.3, 0.3, n)
    q[:, 1] += 3.0
    qd = rng.uniform(-1, 1, (n, 11))
    qd[:, 3:] = np.clip(qd[:, 3:], -np.array(cfg.joint_speed_limit), np.array(cfg.joint_speed_limit))
    sim.set_state(q, qd)
    E0 = sim.model.energy(q, qd)["total"]
    worst = -np.inf
    touched = np.zeros(n, bool)
    for _ in range(75):  # 3 s
        sim.step()
        s, sd = sim.get_state()
        touched |= sim.foot_contacts.any(1)
        worst = max(worst, float(np.max(sim.model.energy(s, sd)["total"] - E0)))
    assert touched.all()
    assert worst <= 1e-3 * np.abs(E0).max(), worst


def _stand_and_drop(cfg):
    """Two robots holding the stance 3 s, one from standing, one from 1 m above it: their
    final body heights and the landing's lowest body height."""
    sim = tq.Simulator(2, cfg)
    q = np.stack([sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=h) for h in (0.0, 1.0)])
    sim.set_state(q)
    sim.set_targets(q[:, 3:])
    low = np.inf
    for _ in range(300):
        sim.tick()
        low = min(low, float(sim.get_state()[0][1, 1]))
    s, sd = sim.get_state()
    assert np.all(np.isfinite(s)) and np.all(np.isfinite(sd)) and not sim.body_contacts.any()
    return s[:, 1], low


def test_implicit_contacts_at_5_ms_stand_as_explicit_at_1_ms_and_land_on_their_feet():
    """The implicit integrator's point: a step the explicit law refuses, with the robot standing
    as it does at the explicit default (within 1 cm) and landing from 1 m on its feet.  (The
    landing's depth differs by more: docs/physics.md, "Implicit contacts".)"""
    with pytest.raises(ValueError, match="dt"):
        tq.ModelConfig(substeps=IMPLICIT["substeps"])
    ref, ref_low = _stand_and_drop(tq.ModelConfig())
    got, low = _stand_and_drop(tq.ModelConfig(**IMPLICIT))
    assert abs(got[0] - ref[0]) <= 0.01, (got, ref)
    assert got[1] > 0.8 * ref[1] and low > 0.8 * ref_low, (got, low, ref, ref_low)


def test_rigid_drop_with_implicit_contacts_never_gains_energy_and_comes_to_rest():
    """A rigid robot dropped 2 m on flat ground at 5 ms: the linearised contact springs may only
    dissipate, and the robot settles (explicit contacts bounce it for ~3 s; implicit ones damp
    the bounce within 2 s: docs/physics.md, "Implicit contacts")."""
    sim = tq.Simulator(1, _rigid_config(0.5, **IMPLICIT))
    q = RIGID_Q.copy()
    q[1] = 2.0 - sim.model.forward_kinematics(q)["foot"][0][:, 1].min()
    sim.set_state(q[None])
    E0 = float(sim.model.energy(q[None], np.zeros((1, 11)))["total"][0])
    worst = -np.inf
    xs = []
    for _ in range(100):  # 4 s
        sim.step()
        s, sd = sim.get_state()
        worst = max(worst, float(sim.model.energy(s, sd)["total"][0]) - E0)
        xs.append(s[0, 0])
    assert sim.foot_contacts[0].all() and not sim.body_contacts[0]
    assert worst <= 1e-6 * abs(E0), worst
    assert abs(xs[-1] - xs[-26]) < 1e-3 and np.abs(sim.get_state()[1]).max() < 1e-2  # the last second


def test_golden_trajectory_is_reproduced():
    """The physics reproduces a recorded trajectory (tests/golden.py), so a refactoring that
    changes an equation, a constant or the order of a sum shows here."""
    from golden import PATH, record

    ref = np.load(PATH)
    new = record(tq)
    assert new["foot_contacts"].any() and not new["foot_contacts"].all()  # the robots land and move
    np.testing.assert_allclose(new["state"], ref["state"], rtol=0, atol=1e-8)
    np.testing.assert_allclose(new["lidar"], ref["lidar"], rtol=0, atol=1e-8)
    assert np.array_equal(new["foot_contacts"], ref["foot_contacts"])
