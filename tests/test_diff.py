"""Differentiable simulation: gradients of rollouts against central finite differences (f64).

One DiffSimulator with five envs covers the regimes: 0 in flight, 1 standing (contacts that
stick throughout), 2 and 4 pushed so that their feet slide throughout (two pushes, two
frictions), 3 driven into a joint's position limit.  Every finite-difference stencil must keep
the rollout's contact schedule (which points touch, which slide): across a switch the loss has
a kink that no gradient contains, and the comparison would mean nothing.  A drop test measures
what happens across a touch-down; separate small simulators check every env's gradient at
other env counts.
"""
import numpy as np
import pytest

import taichi_quad as tq
from taichi_quad.config import DEFAULT_STANCE

T = 40  # substeps (4 PD ticks)
EPS = 1e-5  # central differences: truncation ~EPS^2, round-off ~1e-16 |L| / EPS
TOL = 1e-3  # the bound we hold the relative error to where the dynamics are smooth


N_ENVS = 5
FRICTION = [2.5, 2.5, 0.05, 2.5, 0.1]
PUSH = [[0, 0, 0], [0, 0, 0], [120.0, 0, 0], [0, 0, 0], [60.0, 0, 0]]
SLIDING = (2, 4)


@pytest.fixture(scope="module")
def setup(f64):
    cfg = tq.ModelConfig()
    ds = tq.DiffSimulator(N_ENVS, T, config=cfg)
    m = ds.sim.model
    # envs 1, 2, 4 start from a settled stance (0.5 s of standing), so that no contact makes or
    # breaks inside the rollout
    sim = tq.Simulator(1)
    stance = m.stance_q(*DEFAULT_STANCE, height_above=0.0, x=2.0)
    sim.reset_envs(None, stance[None])
    sim.step(n_ticks=50)
    qs, qds = sim.get_state()
    fly = m.stance_q(*DEFAULT_STANCE, height_above=1.0, x=2.0)
    q0 = np.stack([fly, qs[0], qs[0], fly, qs[0]])
    rng = np.random.default_rng(0)
    qd0 = rng.normal(size=q0.shape) * 0.3
    qd0[[1, 2, 4]] = qds[0]
    # envs 2 and 4 slide fast enough that every foot slides at every substep (at 0.3 m/s the
    # feet of env 2 stuck for a few substeps, and a q0 stencil of 1e-5 moved that switch)
    qd0[2, 0] += 1.0
    qd0[4, 0] += 1.5
    targets = np.broadcast_to(q0[None, :, 3:], (ds.n_ticks, N_ENVS, 8)).copy()
    targets[:, [1, 2, 4]] = stance[3:]
    targets[:, [0, 3]] += rng.normal(size=(ds.n_ticks, 2, 8)) * 0.05  # env 1 holds its stance
    targets[:, 3, 0] = cfg.joint_upper[0] + 0.5  # env 3: drive hip 0 past its upper limit
    q0[3, 3] = cfg.joint_upper[0] - 0.05
    qd0[3, 3] = 4.0
    ds.set_params(friction=FRICTION)
    ds.set_body_force(PUSH)
    out = ds.forward(q0, qd0, targets)
    wq = rng.normal(size=out["q"].shape)
    wqd = rng.normal(size=out["q"].shape) * 0.01
    grads = ds.backward(wq, wqd)
    return dict(ds=ds, cfg=cfg, q0=q0, qd0=qd0, targets=targets, out=out, wq=wq, wqd=wqd, grads=grads, rng=rng)


def _schedule(o):
    return np.concatenate([o["contacts"], o["sliding"]], -1)  # (T, n_envs, 2 n_points)


def _loss(S, q0=None, qd0=None, targets=None, **params):
    """Per-env loss of a perturbed rollout; fails if the perturbation changed an env's contact
    schedule (the finite difference would straddle a kink)."""
    ds = S["ds"]
    before = ds.get_params()
    ds.set_params(**params)
    o = ds.forward(S["q0"] if q0 is None else q0, S["qd0"] if qd0 is None else qd0,
                   S["targets"] if targets is None else targets)
    ds.set_params(**before)
    changed = (_schedule(o) != _schedule(S["out"])).any(axis=(0, 2))
    assert not changed.any(), f"the stencil changed the contact schedule of envs {np.nonzero(changed)[0]}"
    return (S["wq"] * o["q"]).sum(-1).sum(0) + (S["wqd"] * o["qd"]).sum(-1).sum(0)  # per env


def _check(S, name, ad, fd):
    err = np.abs(ad - fd)
    rel = err / np.maximum(np.abs(fd), 1e-6)
    assert np.all(rel <= TOL), f"{name}: AD {ad} vs FD {fd} (relative error {rel})"


def test_scenarios_are_what_they_claim(setup):
    S = setup
    c, sl = S["out"]["contacts"], S["out"]["sliding"]
    assert not c[:, 0].any(), "env 0 should be in flight"
    for e in (1, 2, 4):
        assert c[:, e].sum(-1).min() == 4, f"env {e} should stand on its feet"
        assert (c[:, e] == c[:1, e]).all(), "no contact may make or break"
    assert not sl[:, 1].any(), "env 1's feet should stick"
    for e in SLIDING:
        assert (sl[:, e] == c[:, e]).all(), f"every foot of env {e} should slide at every substep"
    x = S["out"]["q"][:, :, 0]
    assert x[-1, 2] - x[0, 2] > 0.003 and x[-1, 4] - x[0, 4] > 0.003, "the pushes should move envs 2 and 4"
    hip = S["out"]["q"][:, 3, 3]
    assert hip.max() == pytest.approx(S["cfg"].joint_upper[0], abs=1e-9), "env 3's hip should reach its limit"


def test_forward_equals_simulator(setup):
    """The differentiable path runs the simulator's own equations: same trajectory."""
    S = setup
    sim = tq.Simulator(N_ENVS)
    sim.reset_envs(None, S["q0"], S["qd0"], body_force=PUSH)
    # per-env friction is a DiffSimulator parameter; compare envs with the config's friction
    for tick in range(S["ds"].n_ticks):
        sim.step(S["targets"][tick], n_ticks=1)
    q, qd = sim.get_state()
    S["ds"].set_params(friction=FRICTION)
    o = S["ds"].forward(S["q0"], S["qd0"], S["targets"])
    for e in (0, 1, 3):
        np.testing.assert_array_equal(o["q"][-1, e], q[e])
        np.testing.assert_array_equal(o["qd"][-1, e], qd[e])


@pytest.mark.parametrize("name", ["q0", "qd0", "targets"])
def test_input_gradients_match_finite_differences(setup, name):
    S = setup
    base = dict(q0=S["q0"], qd0=S["qd0"], targets=S["targets"])[name]
    d = S["rng"].normal(size=base.shape)
    fd = (_loss(S, **{name: base + EPS * d}) - _loss(S, **{name: base - EPS * d})) / (2 * EPS)
    g = S["grads"][name]
    ad = (g * d).sum(-1) if name != "targets" else (g * d).sum((0, 2))
    _check(S, name, ad, fd)


@pytest.mark.parametrize("env", SLIDING)
def test_q0_gradient_while_sliding(setup, env):
    """Each generalised coordinate of a sliding robot on its own (height and pitch change the
    normal forces, hence the Coulomb caps and the sliding friction)."""
    S = setup
    for i in range(11):
        d = np.zeros_like(S["q0"])
        d[env, i] = 1.0
        fd = (_loss(S, q0=S["q0"] + EPS * d) - _loss(S, q0=S["q0"] - EPS * d)) / (2 * EPS)
        _check(S, f"q0[{env}, {i}] (sliding)", S["grads"]["q0"][env, i:i + 1], fd[env:env + 1])


@pytest.mark.parametrize("name", ["mass", "friction", "kp", "kd"])
def test_parameter_gradients_match_finite_differences(setup, name):
    S = setup
    p0 = S["ds"].get_params()[name]
    d = np.abs(S["rng"].normal(size=p0.shape)) + 0.5
    fd = (_loss(S, **{name: p0 + EPS * d}) - _loss(S, **{name: p0 - EPS * d})) / (2 * EPS)
    g = S["grads"][name]
    ad = g * d if g.ndim == 1 else (g * d).sum(-1)
    if name == "friction":
        # a sticking or airborne foot does not feel its friction coefficient; a sliding one does
        assert ad[0] == 0.0 and ad[1] == 0.0 and abs(ad[2]) > 1e-3 and abs(ad[4]) > 1e-3
    _check(S, name, ad, fd)


def test_torch_front_end_matches_backward(setup):
    torch = pytest.importorskip("torch")
    S = setup
    ds = S["ds"]
    ds.set_params(friction=FRICTION)
    q0 = torch.tensor(S["q0"], requires_grad=True)
    mass = torch.tensor(ds.get_params()["mass"], requires_grad=True)
    targets = torch.tensor(S["targets"], requires_grad=True)
    q, qd = ds.rollout(q0, torch.tensor(S["qd0"]), targets, mass=mass)
    loss = (torch.tensor(S["wq"]) * q).sum() + (torch.tensor(S["wqd"]) * qd).sum()
    loss.backward()
    np.testing.assert_allclose(q0.grad.numpy(), S["grads"]["q0"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(mass.grad.numpy(), S["grads"]["mass"], rtol=1e-10, atol=1e-12)
    np.testing.assert_allclose(targets.grad.numpy(), S["grads"]["targets"], rtol=1e-10, atol=1e-12)
    # a second rollout before the first one's backward is refused, not silently wrong
    q1, _ = ds.rollout(q0, torch.tensor(S["qd0"]), targets, mass=mass)
    ds.forward(S["q0"], S["qd0"], S["targets"])
    with pytest.raises(RuntimeError, match="another rollout"):
        q1.sum().backward()


def test_touchdown_gradient_is_the_pieces(setup):
    """Across a touch-down the loss is piecewise smooth.  With a perturbation that keeps the
    touch-down in the same substep, AD matches finite differences; a larger one that moves it
    shows the jump the gradient ignores (documented in docs/differentiable.md).  Uses env 0 of the module's
    DiffSimulator (config friction, no push): a new instance would compile every kernel again."""
    ds = setup["ds"]
    q0 = np.tile(ds.sim.model.stance_q(*DEFAULT_STANCE, height_above=0.0045, x=0.0), (ds.n_envs, 1))
    out = ds.forward(q0)
    touch = out["contacts"][:, 0].any(-1)
    assert not touch[0] and touch.any(), "the robot should land during the rollout"
    first = int(np.argmax(touch))
    wq = np.zeros_like(out["q"])
    wq[-1, 0, 1] = 1.0  # loss: env 0's final body height
    g = ds.backward(wq)["q0"][0, 1]

    def final_y(h):
        q = q0.copy()
        q[0, 1] += h
        o = ds.forward(q)
        return o["q"][-1, 0, 1], int(np.argmax(o["contacts"][:, 0].any(-1)))

    (yp, sp), (ym, sm) = final_y(1e-7), final_y(-1e-7)
    assert sp == sm == first
    fd_small = (yp - ym) / 2e-7
    assert abs(g - fd_small) <= TOL * abs(fd_small)
    assert np.isfinite(g)


def test_bad_inputs_raise(setup):
    S = setup
    ds = S["ds"]
    with pytest.raises(ValueError, match="multiple of config.substeps"):
        tq.DiffSimulator(1, 15)
    with pytest.raises(ValueError, match="contact_integrator"):
        tq.DiffSimulator(1, 10, tq.ModelConfig(contact_integrator="implicit"))
    with pytest.raises(ValueError, match="targets: expected shape"):
        ds.forward(S["q0"], None, S["targets"][:2])
    with pytest.raises(ValueError, match="NaN"):
        ds.forward(np.full_like(S["q0"], np.nan))
    with pytest.raises(ValueError, match="mass"):
        ds.set_params(mass=-1.0)
    with pytest.raises(ValueError, match="dq: expected shape"):
        ds.forward(S["q0"], S["qd0"], S["targets"])
        ds.backward(np.zeros((3, 4, 11)))
    kp = ds.get_params()["kp"]
    ds.set_params(kp=100.0)  # changing a parameter invalidates the stored trajectory
    with pytest.raises(RuntimeError, match="call forward"):
        ds.backward()
    ds.set_params(kp=kp)


def test_one_compile_serves_every_env_count_and_horizon(setup):
    """DiffSimulators of other env counts and horizons, same configuration, run forward and
    backward on the kernels the module's one compiled: no kernel gains a compiled instance."""
    from taichi_quad.diff import DiffKernels

    kernels = [v for v in vars(DiffKernels).values() if getattr(v, "_is_wrapped_kernel", False)]
    count = lambda: [len(k._primal.compiled_kernels) + len(k._adjoint.compiled_kernels) for k in kernels]  # noqa: E731
    before = count()
    assert sum(before) >= 5  # the module's rollout compiled the forward and backward kernels
    for n, T in ((1, 10), (3, 30)):
        ds = tq.DiffSimulator(n, T, config=setup["cfg"])
        assert ds.kernels is setup["ds"].kernels
        q0 = np.tile(setup["q0"][:1], (n, 1))
        out = ds.forward(q0)
        g = ds.backward(np.ones_like(out["q"]))
        assert out["q"].shape == (T + 1, n, 11) and np.all(np.isfinite(g["q0"]))
    assert count() == before


@pytest.mark.parametrize("n_envs", [1, 2])
def test_every_env_gets_its_gradient_at_other_env_counts(f64, n_envs):
    """Robots in flight, a loss on the final state: every env's q0, qd0 and mass gradients
    agree with finite differences (with 2 envs, env 1's gradient was once all zero: Taichi's
    reverse mode of a serialised env loop).  With the module's 5 envs this covers 1, 2 and 5."""
    # the module's configuration: these reuse its compiled kernels (one set per configuration)
    ds = tq.DiffSimulator(n_envs, 20)
    m = ds.sim.model
    rng = np.random.default_rng(n_envs)
    q0 = np.stack([m.stance_q(*DEFAULT_STANCE, height_above=1.0 + 0.2 * e, x=2.0 + 3 * e) for e in range(n_envs)])
    qd0 = rng.normal(size=q0.shape) * 0.3
    targets = np.broadcast_to(q0[None, :, 3:], (ds.n_ticks, n_envs, 8)).copy()  # fixed: not following q0
    w = rng.normal(size=(n_envs, 11))

    def loss(q0_=q0, qd0_=qd0, mass=None):
        if mass is not None:
            ds.set_params(mass=mass)
        o = ds.forward(q0_, qd0_, targets)
        ds.reset_params()
        assert not o["contacts"].any(), "the robots should stay in flight"
        return (o["q"][-1] * w).sum(-1)  # per env

    o = ds.forward(q0, qd0, targets)
    dq = np.zeros_like(o["q"])
    dq[-1] = w
    g = ds.backward(dq)
    m0 = ds.get_params()["mass"]
    for e in range(n_envs):
        d = np.zeros_like(q0)
        d[e] = rng.normal(size=11)
        for name, plus, minus in (("qd0", loss(qd0_=qd0 + EPS * d), loss(qd0_=qd0 - EPS * d)),
                                  ("q0", loss(q0_=q0 + EPS * d), loss(q0_=q0 - EPS * d))):
            fd = (plus - minus)[e] / (2 * EPS)
            ad = (g[name][e] * d[e]).sum()
            assert abs(fd) > 1e-3 and abs(ad - fd) <= TOL * abs(fd), f"n_envs {n_envs}, env {e}, {name}: AD {ad} vs FD {fd}"
        dm = np.zeros_like(m0)
        dm[e] = 1.0
        fd = (loss(mass=m0 + EPS * dm) - loss(mass=m0 - EPS * dm))[e] / (2 * EPS)
        assert abs(g["mass"][e] - fd) <= TOL * max(abs(fd), 1e-6), f"n_envs {n_envs}, env {e}, mass: {g['mass'][e]} vs {fd}"


# ----------------------------------------------------------------------------- segment contacts
PRESETS = ("default", "challenging", "vision")
CT = 20  # substeps per window of the course rollouts


@pytest.fixture(scope="module")
def courses(f64):
    """Four robots driven at random targets onto the first obstacle of a course of each
    preset (two at its first stump, two at its first gap), in windows of CT substeps: for
    each window the start state, the targets and the forward simulator's end state (reset
    at each window's start, as a DiffSimulator forward starts: no contact carried over)."""
    from taichi_quad.courses import course_config

    cfg = tq.ModelConfig()
    rng = np.random.default_rng(1)
    runs = {}
    n_samples = 0
    for preset in PRESETS:
        sim = tq.Simulator(4, cfg)
        c = sim.random_courses(rng, course_config(preset))
        sim.set_terrain(c)
        n_samples = max(n_samples, max(len(c[e].heights) for e in range(4)))
        m = sim.model
        q = np.array([m.stance_q(*DEFAULT_STANCE, height_above=0.5,
                                 x=(c[e].boxes[0, 0] if e < 2 else c[e].gaps[0, 0]) - 4.0 + 2.5 * (e % 2))
                      for e in range(4)])
        qd = rng.normal(size=q.shape) * 0.3
        qd[:, 0] += 3.0
        windows = []
        for _w in range(30):
            tg = q[None, :, 3:] + rng.normal(size=(CT // cfg.substeps, 4, 8)) * 0.3
            sim.reset_envs(None, q, qd)
            seg, ticks = [], []
            for tick in range(len(tg)):
                ticks.append(sim.get_state())
                sim.step(tg[tick], n_ticks=1)
                seg.append(np.abs(sim.segment_forces).sum(-1) > 0)
            q1, qd1 = sim.get_state()
            windows.append(dict(q0=q, qd0=qd, targets=tg, q1=q1, qd1=qd1, seg=np.array(seg), ticks=ticks))
            q, qd = q1, qd1
        runs[preset] = dict(terrain=c, windows=windows)
    ds = tq.DiffSimulator(4, CT, config=cfg, terrain=runs[PRESETS[0]]["terrain"], terrain_samples=n_samples)
    return dict(ds=ds, runs=runs, cfg=cfg)


def test_forward_equals_simulator_to_the_bit_on_every_course_preset(courses):
    """The differentiable path runs the forward simulator's physics, the legs' segment
    contacts against box and gap corners included: the same trajectory to the last bit, on
    courses of every preset, where those contacts act (checked: without them in the
    differentiable path the two parted by 0.27 m within a second)."""
    ds = courses["ds"]
    for preset, run in courses["runs"].items():
        ds.set_terrain(run["terrain"])
        n_seg = n_seg_sim = 0
        for w in run["windows"]:
            o = ds.forward(w["q0"], w["qd0"], w["targets"])
            np.testing.assert_array_equal(o["q"][-1], w["q1"], err_msg=preset)
            np.testing.assert_array_equal(o["qd"][-1], w["qd1"], err_msg=preset)
            n_seg += o["segment_contacts"].sum()
            n_seg_sim += w["seg"].sum()
        assert n_seg > 20 and n_seg_sim > 0, f"{preset}: the legs' segments should touch corners ({n_seg} substeps)"


def test_gradients_through_a_segment_contact_match_finite_differences(courses):
    """Rollouts where a leg's segment rests on a corner throughout, with no point contact
    (whose linearised SDF near a corner is not exact, module docstring) and no stencil that
    changes which contacts touch or slide: AD through the segment contact equals central
    finite differences for q0, qd0, the targets and the legs' friction.  One env: with the
    contact geometry's branch written as an ``if``, Taichi 1.7's reverse mode was 4-17 % off
    here at one env and right at four."""
    from taichi_quad.courses import course_config

    cfg = courses["cfg"]
    n = CT // cfg.substeps
    ds = tq.DiffSimulator(1, CT, config=cfg, terrain_samples=courses["ds"].sim.terrain.n_samples)
    rng = np.random.default_rng(7)
    eps = 1e-6
    checked = 0

    def sched(r):
        return np.concatenate([r["contacts"], r["sliding"], r["segment_contacts"], r["segment_sliding"]], -1)

    for preset in PRESETS:
        # a continuous run of the forward simulator from 4 m before the first stump, at random
        # targets; rollouts of CT substeps (fresh contacts) start from each of its PD ticks
        r = np.random.default_rng(1)
        sim = tq.Simulator(4, cfg)
        c = sim.random_courses(r, course_config(preset))
        sim.set_terrain(c)
        ds.set_terrain(c[0])
        q = np.tile(sim.model.stance_q(*DEFAULT_STANCE, height_above=0.5, x=c[0].boxes[0, 0] - 4.0), (4, 1))
        qd = r.normal(size=q.shape) * 0.3
        qd[:, 0] += 3.0
        tg_all = q[None, :, 3:] + r.normal(size=(60, 4, 8)) * 0.3
        sim.reset_envs(None, q, qd)
        states = []
        for tick in range(len(tg_all)):
            states.append(sim.get_state())
            sim.step(tg_all[tick], n_ticks=1)
        for t0 in range(len(states) - n):
            w = dict(q0=states[t0][0][:1], qd0=states[t0][1][:1], targets=tg_all[t0:t0 + n, :1])
            o = ds.forward(w["q0"], w["qd0"], w["targets"])
            seg = o["segment_contacts"]
            if not (seg.any() and (seg == seg[:1]).all() and not o["contacts"].any()):
                continue
            base = sched(o)
            wq = rng.normal(size=o["q"].shape)
            wqd = rng.normal(size=o["q"].shape) * 0.01
            g = ds.backward(wq, wqd)

            def loss(q0=w["q0"], qd0=w["qd0"], targets=w["targets"], friction=None):
                if friction is not None:
                    ds.set_params(friction=friction)
                out = ds.forward(q0, qd0, targets)
                ds.reset_params()
                assert (sched(out) == base).all(), "the stencil changed the contact schedule"
                return (wq * out["q"]).sum() + (wqd * out["qd"]).sum()

            for name, x in (("q0", w["q0"]), ("qd0", w["qd0"]), ("targets", w["targets"]),
                            ("friction", ds.get_params()["friction"])):
                d = rng.normal(size=x.shape)
                fd = (loss(**{name: x + eps * d}) - loss(**{name: x - eps * d})) / (2 * eps)
                ad = (g[name] * d).sum()
                # a floor for gradients near zero (friction while sticking): FD round-off ~1e-8
                assert abs(ad - fd) <= TOL * max(abs(fd), 1e-4), f"{preset}, tick {t0}, {name}: AD {ad} vs FD {fd}"
            checked += 1
    assert checked >= 3, f"only {checked} rollout(s) with a segment contact held throughout"
