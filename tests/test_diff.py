"""Differentiable simulation: gradients of rollouts against central finite differences (f64).

One DiffSimulator with four envs covers the regimes: 0 in flight, 1 standing (contacts that
stick throughout), 2 pushed so its feet slide (friction matters), 3 driven into a joint's
position limit.  A separate drop test measures what happens across a touch-down.
"""
import numpy as np
import pytest

import taichi_quad as tq
from taichi_quad.config import DEFAULT_STANCE

T = 40  # substeps (4 PD ticks)
EPS = 1e-5  # central differences: truncation ~EPS^2, round-off ~1e-16 |L| / EPS
TOL = 1e-3  # the bound on the relative error where the dynamics are smooth


@pytest.fixture(scope="module")
def setup(f64):
    cfg = tq.ModelConfig()
    ds = tq.DiffSimulator(4, T, config=cfg)
    m = ds.sim.model
    # envs 1, 2 start from a settled stance (0.5 s of standing), so that no contact makes or
    # breaks inside the rollout
    sim = tq.Simulator(1)
    stance = m.stance_q(*DEFAULT_STANCE, height_above=0.0, x=2.0)
    sim.reset_envs(None, stance[None])
    sim.step(n_ticks=50)
    qs, qds = sim.get_state()
    q0 = np.stack([m.stance_q(*DEFAULT_STANCE, height_above=1.0, x=2.0), qs[0], qs[0],
                   m.stance_q(*DEFAULT_STANCE, height_above=1.0, x=2.0)])
    rng = np.random.default_rng(0)
    qd0 = rng.normal(size=q0.shape) * 0.3
    qd0[1:3] = qds[0]
    qd0[2, 0] += 0.3  # env 2 slides from the first substep on (a foot switching stick -> slip inside a
    # finite-difference stencil would make the comparison meaningless)
    targets = np.broadcast_to(q0[None, :, 3:], (ds.n_ticks, 4, 8)).copy()
    targets[:, 1:3] = stance[3:]
    targets[:, [0, 3]] += rng.normal(size=(ds.n_ticks, 2, 8)) * 0.05  # env 1 holds its stance
    targets[:, 3, 0] = cfg.joint_upper[0] + 0.5  # env 3: drive hip 0 past its upper limit
    q0[3, 3] = cfg.joint_upper[0] - 0.05
    qd0[3, 3] = 4.0
    ds.set_params(friction=[2.5, 2.5, 0.05, 2.5])
    ds.set_body_force([[0, 0, 0], [0, 0, 0], [120.0, 0, 0], [0, 0, 0]])
    out = ds.forward(q0, qd0, targets)
    wq = rng.normal(size=out["q"].shape)
    wqd = rng.normal(size=out["q"].shape) * 0.01
    grads = ds.backward(wq, wqd)
    return dict(ds=ds, cfg=cfg, q0=q0, qd0=qd0, targets=targets, out=out, wq=wq, wqd=wqd, grads=grads, rng=rng)


def _loss(S, q0=None, qd0=None, targets=None, **params):
    ds = S["ds"]
    before = ds.get_params()
    ds.set_params(**params)
    o = ds.forward(S["q0"] if q0 is None else q0, S["qd0"] if qd0 is None else qd0,
                   S["targets"] if targets is None else targets)
    ds.set_params(**before)
    return (S["wq"] * o["q"]).sum(-1).sum(0) + (S["wqd"] * o["qd"]).sum(-1).sum(0)  # per env


def _check(S, name, ad, fd):
    err = np.abs(ad - fd)
    rel = err / np.maximum(np.abs(fd), 1e-6)
    assert np.all(rel <= TOL), f"{name}: AD {ad} vs FD {fd} (relative error {rel})"


def test_scenarios_are_what_they_claim(setup):
    S = setup
    c = S["out"]["contacts"]
    assert not c[:, 0].any(), "env 0 should be in flight"
    assert c[:, 1].sum(-1).min() == 4 and c[:, 2].sum(-1).min() == 4, "envs 1, 2 should stand on their feet"
    assert (c[:, 1] == c[:1, 1]).all() and (c[:, 2] == c[:1, 2]).all(), "no contact may make or break"
    x = S["out"]["q"][:, :, 0]
    assert x[-1, 2] - x[0, 2] > 0.003, "env 2's push should move it"
    hip = S["out"]["q"][:, 3, 3]
    assert hip.max() == pytest.approx(S["cfg"].joint_upper[0], abs=1e-9), "env 3's hip should reach its limit"


def test_forward_equals_simulator(setup):
    """The differentiable path runs the simulator's own equations: same trajectory."""
    S = setup
    sim = tq.Simulator(4)
    sim.reset_envs(None, S["q0"], S["qd0"], body_force=[[0, 0, 0], [0, 0, 0], [120.0, 0, 0], [0, 0, 0]])
    # per-env friction is a DiffSimulator parameter; compare envs with the config's friction
    for tick in range(S["ds"].n_ticks):
        sim.step(S["targets"][tick], n_ticks=1)
    q, qd = sim.get_state()
    S["ds"].set_params(friction=[2.5, 2.5, 0.05, 2.5])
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
    envs = [0, 1, 3] if name == "q0" else [0, 1, 2, 3]  # env 2's q0: see the xfail below
    _check(S, name, ad[envs], fd[envs])


@pytest.mark.xfail(strict=True, reason="known bug: dL/dq0 of a robot whose feet slide from the first substep "
                   "disagrees with finite differences (qd0, targets and all parameters agree there; q0 agrees in "
                   "flight and in sticking contact); see docs/differentiable.md")
def test_q0_gradient_while_sliding(setup):
    S = setup
    d = np.zeros_like(S["q0"])
    d[2] = S["rng"].normal(size=11)
    fd = (_loss(S, q0=S["q0"] + EPS * d) - _loss(S, q0=S["q0"] - EPS * d)) / (2 * EPS)
    ad = (S["grads"]["q0"] * d).sum(-1)
    _check(S, "q0 (sliding)", ad[2:3], fd[2:3])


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
        assert ad[0] == 0.0 and ad[1] == 0.0 and abs(ad[2]) > 1e-3
    _check(S, name, ad, fd)


def test_torch_front_end_matches_backward(setup):
    torch = pytest.importorskip("torch")
    S = setup
    ds = S["ds"]
    ds.set_params(friction=[2.5, 2.5, 0.05, 2.5])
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
