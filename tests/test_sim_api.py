"""Simulator API, bad input, blow-up handling, determinism and long random runs (float32)."""
import numpy as np
import pytest

import taichi_quad as tq

pytestmark = pytest.mark.usefixtures("f32")


def _stand(sim, x=5.0):
    q = sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.0, x=x)
    sim.set_state(np.tile(q, (sim.n_envs, 1)))
    sim.set_targets(np.tile(q[3:], (sim.n_envs, 1)))
    return q


def test_state_roundtrip_selected_envs_and_torch_zero_copy():
    torch = pytest.importorskip("torch")
    sim = tq.Simulator(4)
    q = _stand(sim)
    q2 = q.copy()
    q2[0] = 12.0
    sim.set_state(q2[None], env_ids=[2])
    qs, qds = sim.get_state()
    assert np.allclose(qs[2, 0], 12.0) and np.allclose(qs[[0, 1, 3], 0], 5.0)
    assert np.allclose(sim.get_state(env_ids=[2])[0], q2, atol=1e-6)
    qt = torch.zeros(4, 11)
    qdt = torch.zeros(4, 11)
    sim.state_into(qt, qdt)
    assert np.allclose(qt.numpy(), qs)
    out = torch.zeros(4, sim.n_rays)
    sim.lidar_into(out)
    assert np.allclose(out.numpy(), sim.lidar())


@pytest.mark.parametrize(
    "call, match",
    [
        (lambda s: s.set_state(np.zeros((3, 11))), "shape"),
        (lambda s: s.set_state(np.full((4, 11), np.nan)), "NaN"),
        (lambda s: s.set_targets(np.zeros((4, 7))), "shape"),
        (lambda s: s.set_targets(np.full((4, 8), np.inf)), "NaN or inf"),
        (lambda s: s.set_state(np.zeros((1, 11)), env_ids=[9]), "out of range"),
        (lambda s: s.set_state(np.zeros((2, 11)), env_ids=[1, 1]), "duplicate"),
        (lambda s: s.step(n_ticks=0), "n_ticks"),
        (lambda s: s.set_body_force(np.zeros((4, 2))), "shape"),
    ],
)
def test_bad_input_raises_and_leaves_state(call, match):
    sim = tq.Simulator(4)
    _stand(sim)
    before = sim.get_state()
    with pytest.raises(ValueError, match=match):
        call(sim)
    after = sim.get_state()
    assert np.array_equal(before[0], after[0]) and np.array_equal(before[1], after[1])


def test_joint_outside_limits_is_rejected():
    sim = tq.Simulator(1)
    q = np.zeros(11)
    q[4] = 0.5  # knee above its -0.1 limit
    with pytest.raises(ValueError, match="joint 1"):
        sim.set_state(q[None])


def test_blowup_is_flagged_frozen_and_isolated():
    sim = tq.Simulator(3)
    q = _stand(sim)
    qd = np.zeros((3, 11))
    qd[1, 2] = 5e4  # absurd spin rate in env 1
    sim.set_state(np.tile(q, (3, 1)), qd)
    sim.step()
    flags = sim.blowup_flags
    assert flags.tolist() == [False, True, False]
    assert sim.blowup_count == 1
    qs, qds = sim.get_state()
    assert np.all(np.isfinite(qs)) and np.all(np.isfinite(qds))
    frozen = qs[1].copy()
    sim.step()
    assert np.array_equal(sim.get_state()[0][1], frozen)  # frozen until reset
    assert sim.blowup_count == 1
    sim.set_state(q[None], env_ids=[1])
    assert not sim.blowup_flags[1]
    sim.step()
    assert not sim.blowup_flags.any()


def test_same_inputs_give_identical_trajectories():
    rng = np.random.default_rng(0)
    batch = tq.generate_courses(3, rng)
    targets = rng.uniform(-1, 1, (30, 3, 8)) * 0.5 + np.array(tq.config.DEFAULT_STANCE * 4)
    runs = []
    for _ in range(2):
        sim = tq.Simulator(3, terrain=batch)
        _stand(sim)
        for t in targets:
            sim.step(t)
        runs.append(sim.get_state()[0])
    assert np.array_equal(runs[0], runs[1])


def test_random_targets_on_random_terrain_stay_finite():
    """1e5 substeps per env of uniformly random joint targets on random courses."""
    n = 8
    cfg = tq.ModelConfig()
    sim = tq.Simulator(n)
    rng = np.random.default_rng(1)
    sim.random_courses(rng)
    _stand(sim)
    lo, hi = np.array(cfg.joint_lower), np.array(cfg.joint_upper)
    steps = 100_000 // (cfg.substeps * cfg.ticks_per_step)
    falls = 0
    max_speed = 0.0
    for i in range(steps):
        sim.step(rng.uniform(lo, hi, (n, 8)))
        if i % 25 == 0 or i == steps - 1:
            q, qd = sim.get_state()
            assert np.all(np.isfinite(q)) and np.all(np.isfinite(qd))
            max_speed = max(max_speed, float(np.abs(qd[:, :2]).max()))
            assert np.all(np.abs(qd[:, 3:]) <= np.array(cfg.joint_speed_limit) * 1.0001)
            assert np.all(q[:, 3:] >= lo - 1e-5) and np.all(q[:, 3:] <= hi + 1e-5)
        fallen = np.nonzero(sim.body_contacts)[0]
        if len(fallen):
            falls += len(fallen)
            sim.random_courses(rng, env_ids=fallen)
            _q = sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.0, x=5.0)
            sim.set_state(np.tile(_q, (len(fallen), 1)), env_ids=fallen)
    assert not sim.blowup_flags.any() and sim.blowup_count == 0
    assert max_speed < 30.0, max_speed  # no runaway: body speed stays physical
    assert falls > 0  # random flailing does make robots fall, so resets were exercised


def test_outputs_have_documented_shapes():
    sim = tq.Simulator(2)
    _stand(sim)
    sim.step()
    assert sim.foot_contacts.shape == (2, 4) and sim.foot_contacts.dtype == bool
    assert sim.body_contacts.shape == (2,)
    assert sim.torques.shape == (2, 8) and sim.mean_abs_torques.shape == (2, 8)
    assert sim.joint_accelerations.shape == (2, 8) and sim.joint_acceleration_sq.shape == (2, 8)
    assert sim.contact_forces.shape == (2, sim.model.n_contact_points, 2)
    # standing: averaged over 10 s the feet carry the weight (the stance sways slowly)
    fy = []
    for _ in range(250):
        sim.step()
        fy.append(sim.contact_forces[..., 1].sum(1))
    assert np.allclose(np.mean(fy, 0), 13.63 * 10.0, rtol=0.02)


def test_lidar_of_selected_envs_matches_full_scan():
    rng = np.random.default_rng(4)
    sim = tq.Simulator(3)
    sim.random_courses(rng)
    q = np.tile(sim.model.stance_q(*tq.config.DEFAULT_STANCE, x=5.0), (3, 1))
    q[:, 0] += np.array([0.0, 20.0, 40.0])
    sim.set_state(q)
    full = sim.lidar()
    part = sim.lidar(env_ids=[2, 0])
    assert np.array_equal(part, full[[2, 0]])


def test_simulators_of_every_size_share_one_compiled_step():
    """The state lives in ndarrays passed as kernel arguments: simulators of other env counts
    (same robot, LiDAR and terrain capacities) share one kernel set, and the step kernel is
    compiled once for all of them; each still steps only its own envs, as when alone."""
    rng = np.random.default_rng(3)
    sims = [tq.Simulator(n, serial=False) for n in (9, 13)]
    assert sims[0].kernels is sims[1].kernels
    assert tq.Simulator(9, tq.ModelConfig(friction=0.5), serial=False).kernels is not sims[0].kernels
    courses = tq.generate_courses(13, rng)
    stance = sims[0].model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.2, x=5.0)
    for sim in sims:
        sim.set_terrain(courses.rows(slice(0, sim.n_envs)))
        sim.set_state(np.tile(stance, (sim.n_envs, 1)))
    targets = rng.uniform(-0.5, 0.5, (13, tq.N_JOINTS)) + stance[3:]
    for _ in range(5):
        for sim in sims:
            sim.step(targets[: sim.n_envs])
    q9, qd9 = sims[0].get_state()
    q13, qd13 = sims[1].get_state()
    assert np.array_equal(q9, q13[:9]) and np.array_equal(qd9, qd13[:9])
    assert np.array_equal(sims[0].lidar(), sims[1].lidar()[:9])
    mapping = type(sims[0].kernels).advance._primal.mapper.mapping  # Taichi 1.7's instantiations
    assert sum(1 for key in mapping if key[0]() is sims[0].kernels) == 1
