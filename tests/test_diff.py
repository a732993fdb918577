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
        np.testing.assert_allclose(o["q"][-1, e], q[e], rtol=0, atol=1e-12)
        np.testing.assert_allclose(o["qd"][-1, e], qd[e], rtol=0, atol=1e-10)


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


@pytest.mark.parametrize("n_envs", [1, 2])
def test_every_env_gets_its_gradient_at_other_env_counts(f64, n_envs):
    """Robots in flight, a loss on the final state: every env's q0, qd0 and mass gradients
    agree with finite differences (with 2 envs, env 1's gradient was once all zero: Taichi's
    reverse mode of a serialised env loop).  With the module's 5 envs this covers 1, 2 and 5."""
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
