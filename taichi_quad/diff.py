"""Differentiable rollouts: reverse-mode gradients through the simulator's physics.

:class:`DiffSimulator` runs the equations of :class:`~taichi_quad.sim.Simulator`: the stage
functions of :mod:`taichi_quad.dynamics` (``pd_torque``, ``kinematics``, ``mass_blocks``,
``link_force``, the contact points, ``contact_law``, ``free_velocity``, ``limit_sweeps`` and
``project``), as small kernels per substep that write time-indexed fields, and runs their
adjoints backwards:

==================  ======================================  ==============================
stage (forward)     computes                                adjoint
==================  ======================================  ==============================
``_k_pd``           PD torques at each PD tick              Taichi autodiff
``_k_geom``         SDF distance, normal, contact flags     none (see below)
``_k_contact_*``    contact forces, friction anchors        Taichi autodiff
``_k_seg_geom``     the corner each leg segment touches     none
(segments)          segment contact forces, anchors         Taichi autodiff
``_k_forces``       generalised forces Q                    Taichi autodiff
``_k_free``         qd + dt M^-1 Q, momentum                by hand: another solve with M
``_k_limits``       joint speed / position limit impulses   by hand (``_b_limits``)
``_k_project``      positions, momentum-consistent base     Taichi autodiff
==================  ======================================  ==============================

The hand-written adjoints produce dL/dM as a matrix W; one small autodiff kernel
(``_k_mass_matrix``: sum(W * M(q, mass))) maps it onto q and the body mass.  Taichi 1.7's
autodiff takes minutes to compile the arrowhead solve and the Gauss-Seidel limit sweeps, and
fails on the SDF's loops; these adjoints keep the whole compile well under a minute.
A new term in a stage of :mod:`taichi_quad.dynamics` reaches this path by itself where
autodiff differentiates that stage; in ``free_velocity`` or ``limit_sweeps`` its adjoint here
(``_b_free``, ``_b_limits``) must follow.

Contact geometry: ``_k_geom`` evaluates the SDF once; ``_k_contact_legs/_body`` use
``d = d0 + n . (p - p0)`` with the stored d0, n, p0 (equal to d0 where it is evaluated).  On
every flat piece of the terrain (heightfield segments, box and gap faces) this is exact, n is
constant and dd/dp = n; only where a point is nearest a box or gap *corner* (a rounded
distance) does the gradient miss the normal's rotation.

What the gradients are.  They are those of the discrete simulator.  Where the dynamics are
smooth (flight; contacts that neither make nor break, sticking or sliding throughout) they
match central finite differences to round-off.  A contact that switches (touch-down, lift-off,
stick <-> slip) or a joint limit that engages inside the rollout makes the loss piecewise
smooth: the gradient is that of the piece the rollout is on and ignores the shift of the
switching time (as in DiffTaichi without time-of-impact correction).  ``tests/test_diff.py``
measures both cases.

Parameters with gradients, per env: the body's mass (the body inertia scales with it; leg
masses are fixed), the legs' friction coefficient (body-point friction is fixed) and the PD
gains Kp and Kd per joint.  Inputs with gradients: the initial ``q``, ``qd`` and the joint
targets of every PD tick.  The forward pass stores every substep; memory grows linearly with
the horizon (:meth:`DiffSimulator.memory_bytes`); there is no checkpointing.

Shapes: time-major, ``(T + 1, n_envs, 11)`` for states, ``(n_ticks, n_envs, 8)`` for targets.
"""
from typing import Optional, Union

import numpy as np
import taichi as ti

from . import _checks
from . import dynamics as dyn
from .config import N_JOINTS, N_LEGS, N_Q, ModelConfig
from .dynamics import cross
from .sim import Simulator
from .terrain import Terrain, TerrainBatch

_PARAMS = ("mass", "friction", "kp", "kd")


@ti.func
def _add_point_terms(b0, b1, b2, f0, f1, Text, g):
    """The base-force sums (Qb (3), Fext (2), Text) plus one contact point's stored terms
    g = (force (2), its torque about the body centre, ...), as new scalars."""
    return b0 + g[0], b1 + g[1], b2 + g[2], f0 + g[0], f1 + g[1], Text + g[2]


@ti.func
def _contact_terms(on, F, r0, r1, r2):
    """A contact's stored terms: its force (2) and the force's torques about the body centre,
    hip and knee (offsets r0, r1, r2); zeros where the contact is off (``on`` false)."""
    Fo = ti.Vector([ti.select(on, F[0], 0.0), ti.select(on, F[1], 0.0)])
    return ti.Vector([Fo[0], Fo[1], cross(r0, Fo), cross(r1, Fo), cross(r2, Fo)])


@ti.data_oriented
class DiffSimulator:
    """``n_envs`` robots over a fixed horizon of ``n_substeps`` physics substeps, with gradients.

    Parameters
    ----------
    n_envs: number of independent envs.
    n_substeps: horizon T in substeps (``config.dt`` each); a multiple of ``config.substeps``
        (targets are held over a PD tick).
    config: :class:`ModelConfig` (``fixed_base`` is not supported); terrain: a
        :class:`Terrain`, a :class:`TerrainBatch` or None (flat ground at y = 0);
        terrain_samples, max_boxes, max_gaps: terrain capacity.

    Use :meth:`forward` then :meth:`backward` (NumPy), or :meth:`rollout` (PyTorch autograd).
    ``ti.init`` must have been called; use ``fp64=True`` for gradient checks.

    Contacts are the forward simulator's: point contacts and the legs' segment contacts
    against terrain corners (``ModelConfig.segment_contacts``); the trajectory equals
    ``Simulator.step``'s to the bit.  The body-outline test only flags a body contact (no
    force) and is not part of this path (docs/differentiable.md).
    """

    def __init__(self, n_envs: int, n_substeps: int, config: Optional[ModelConfig] = None,
                 terrain: Union[None, Terrain, TerrainBatch] = None, terrain_samples: Optional[int] = None,
                 max_boxes: int = 8, max_gaps: int = 8):
        cfg = config if config is not None else ModelConfig()
        if not isinstance(n_substeps, (int, np.integer)) or n_substeps < 1:
            raise ValueError(f"n_substeps: must be an integer >= 1, got {n_substeps!r}")
        if n_substeps % cfg.substeps:
            raise ValueError(f"n_substeps: must be a multiple of config.substeps = {cfg.substeps} (targets are held "
                             f"over a PD tick), got {n_substeps}")
        if cfg.fixed_base:
            raise ValueError("config.fixed_base: the differentiable path supports free-base robots only")
        self.sim = Simulator(n_envs, cfg, terrain=terrain, terrain_samples=terrain_samples, max_boxes=max_boxes,
                             max_gaps=max_gaps)
        self.config = cfg
        self.n_envs = N = self.sim.n_envs
        self.T = T = int(n_substeps)
        self.n_ticks = T // cfg.substeps
        self.substeps = cfg.substeps
        self.dt = cfg.dt
        self.np_float = self.sim.np_float
        self.serial = self.sim.serial
        # Kernels that Taichi differentiates never run their env loop serially: with
        # ``loop_config(serialize=True)``, Taichi 1.7's reverse mode gave env 1 of 2 a zero
        # gradient in _k_project and a wrong one in _k_mass_matrix (tests/test_diff.py
        # checks every env at several n_envs); the hand-written adjoints may run serially.
        self.serial_ad = False
        self.consts = self.sim.consts  # the stages' compile-time constants (taichi_quad.dynamics)
        ncp = self.n_cp = self.consts.n_contact_points
        self.n_lp = self.consts.n_leg_points
        self.n_bp = self.consts.n_body_points
        self.legs_mass = float(N_LEGS * (cfg.upper_mass + cfg.lower_mass))
        self.ib_per_kg = float(self.sim.model.body_inertia / cfg.body_mass)

        def grad_field(shape, n=None):
            if n is None:
                return ti.field(float, shape=shape, needs_grad=True)
            return ti.Vector.field(n, float, shape=shape, needs_grad=True)

        # trajectory and per-stage intermediates, time-indexed
        self.q = grad_field((T + 1, N, N_Q))
        self.qd = grad_field((T + 1, N, N_Q))
        self.anchor = grad_field((T + 1, N, ncp), 2)
        self.fgen = grad_field((T, N, ncp), 5)  # per point: force (2), its torques about body, hip, knee
        self.tau = grad_field((self.n_ticks, N, N_JOINTS))
        self.Qg = grad_field((T, N, 14))  # Qb (3), Qj (8), Fext (2), Text
        self.vfree = grad_field((T, N, N_Q))  # qd + dt M^-1 Q
        self.pb = grad_field((T, N, 3))  # momentum (linear, angular about the body centre)
        self.vlim = grad_field((T, N, N_Q))  # after the joint limits
        self.acc = ti.field(float, shape=(T, N, N_Q))  # M^-1 Q (for the solve's adjoint)
        self.was = ti.field(ti.i32, shape=(T + 1, N, ncp))  # in contact during substep s - 1
        self.slip = ti.field(ti.i32, shape=(T + 1, N, ncp))  # ... and sliding (friction at Coulomb's cap)
        self.sd = ti.field(float, shape=(T, N, ncp))  # contact geometry: distance, normal, point
        self.sn = ti.Vector.field(2, float, shape=(T, N, ncp))
        self.sp = ti.Vector.field(2, float, shape=(T, N, ncp))
        # the legs' segment contacts (ModelConfig.segment_contacts), one slot per link, 2 k + link:
        # in contact during substep s - 1, its corner's index and the side it touched (the
        # schedule, not differentiated), the corner's position; the friction anchor (the
        # leg's material coordinate) and per slot the force and its torques, as fgen
        ns = 2 * N_LEGS
        self.seg_on = ti.field(ti.i32, shape=(T + 1, N, ns))
        self.seg_ci = ti.field(ti.i32, shape=(T + 1, N, ns))
        self.seg_side = ti.field(float, shape=(T + 1, N, ns))
        self.seg_slip = ti.field(ti.i32, shape=(T + 1, N, ns))
        self.seg_w = ti.Vector.field(2, float, shape=(T, N, ns))
        self.seg_anchor = grad_field((T + 1, N, ns))
        self.fseg = grad_field((T, N, ns), 5)
        # inputs and parameters
        self.target = grad_field((self.n_ticks, N, N_JOINTS))
        self.mass = grad_field(N)
        self.friction = grad_field(N)
        self.kp = grad_field((N, N_JOINTS))
        self.kd = grad_field((N, N_JOINTS))
        # limit impulses of the forward pass: impulse, bound hit (-1 lower, 1 upper, 0 none)
        self.imp = ti.field(float, shape=(T, N, 2 * N_JOINTS))
        self.side = ti.field(ti.i32, shape=(T, N, 2 * N_JOINTS))
        self.clamp = ti.field(ti.i32, shape=(T, N, N_JOINTS))  # the final clamp's bound
        # dL/dM of the current substep on M's 49 structural entries (A 3x3; B 3x8, counting
        # both B and B^T; the legs' 2x2 D blocks), mapped onto q and the mass through the
        # autodiff of mw = sum(Wb * those entries of M(q, mass))
        self.Wb = ti.field(float, shape=(N, 49))
        self.hip_xy = ti.Vector.field(2, float, shape=N_LEGS)
        self.hip_xy.from_numpy(np.array(self.consts.hips, dtype=self.np_float))
        # the simulator's contact-point tables, and its body force (copied at each forward)
        self.leg_pts = ti.Vector.field(2, float, shape=self.n_lp)
        self.leg_pts.from_numpy(np.array(self.sim.leg_points, dtype=self.np_float))
        self.body_pts = ti.Vector.field(2, float, shape=self.n_bp)
        self.body_pts.from_numpy(np.array(self.sim.body_points, dtype=self.np_float))
        self.body_force = ti.Vector.field(3, float, shape=N)
        self.gcol = ti.field(float, shape=(N, N_JOINTS, N_Q))  # scratch: dL/dx_j
        self.mw = grad_field(N)
        self._grad_fields = (self.q, self.qd, self.anchor, self.fgen, self.seg_anchor, self.fseg, self.tau, self.Qg,
                             self.vfree, self.pb, self.vlim, self.target, self.mass, self.friction, self.kp, self.kd)
        self.reset_params()
        self._token = None

    # ------------------------------------------------------------------ public API
    def set_terrain(self, terrain: Union[Terrain, TerrainBatch], env_ids=None) -> None:
        """As :meth:`Simulator.set_terrain`."""
        self.sim.set_terrain(terrain, env_ids)
        self._forward_done = False

    def set_body_force(self, force, env_ids=None) -> None:
        """A constant external force (Fx, Fy, torque) on the body, (n, 3); no gradient."""
        self.sim.set_body_force(force, env_ids)
        self._forward_done = False

    def set_params(self, mass=None, friction=None, kp=None, kd=None) -> None:
        """Set per-env physical parameters; those left None keep their current values.
        Shapes: mass (body, kg) and friction (legs) (n_envs,) or a scalar; kp, kd (n_envs, 8),
        (8,) or a scalar.  :meth:`reset_params` restores the config's values."""
        given = dict(mass=mass, friction=friction, kp=kp, kd=kd)
        arrays = {k: self._param_array(k, v) for k, v in given.items() if v is not None}  # validate all first
        for name, a in arrays.items():
            getattr(self, name).from_numpy(a)
        self._forward_done = False

    def reset_params(self) -> None:
        """Parameters back to the config's values (body_mass, friction, kp, kd)."""
        cfg = self.config
        self.set_params(mass=cfg.body_mass, friction=cfg.friction, kp=np.array(cfg.kp), kd=np.array(cfg.kd))

    def get_params(self) -> dict:
        """The current parameters as NumPy arrays (see :meth:`set_params`)."""
        return {name: getattr(self, name).to_numpy() for name in _PARAMS}

    def forward(self, q0, qd0=None, targets=None) -> dict:
        """Run the rollout from ``q0`` (n_envs, 11), ``qd0`` (zeros if None) with joint
        ``targets`` (n_ticks, n_envs, 8) (None: hold q0's joint angles).  Returns NumPy arrays
        ``q``, ``qd`` (T + 1, n_envs, 11), ``contacts`` (T, n_envs, n_contact_points) bool
        (the point touched during substep s) and ``sliding`` (same shape: it touched and its
        friction was at Coulomb's cap).  The gradients are those of the rollout's contact
        schedule (``contacts`` and ``sliding``): a perturbation that changes the schedule
        crosses a kink the gradient does not see (docs/differentiable.md).  Raises
        ``FloatingPointError`` if the state becomes non-finite, naming the env and substep."""
        N = self.n_envs
        q0 = _checks.rows("q0", q0, N, N_Q, self.np_float)
        qd0 = np.zeros_like(q0) if qd0 is None else _checks.rows("qd0", qd0, N, N_Q, self.np_float)
        if targets is None:
            targets = np.broadcast_to(q0[None, :, 3:], (self.n_ticks, N, N_JOINTS))
        tg = np.asarray(targets, dtype=np.float64)
        if tg.shape != (self.n_ticks, N, N_JOINTS):
            raise ValueError(f"targets: expected shape ({self.n_ticks}, {N}, {N_JOINTS}) (n_ticks, n_envs, joints), "
                             f"got {tg.shape}")
        if not np.all(np.isfinite(tg)):
            raise ValueError("targets: contains NaN or inf")
        self._forward_done = False
        self._token = None  # the PyTorch front end's handle on the stored trajectory
        self._init(q0, qd0, np.ascontiguousarray(tg, dtype=self.np_float))
        self.body_force.from_numpy(np.ascontiguousarray(self.sim.body_forces, dtype=self.np_float))
        terrain = self.sim.terrain.data
        for s in range(self.T):
            tick = s // self.substeps
            if s % self.substeps == 0:
                self._k_pd(tick, s)
            self._k_geom(s, terrain)
            self._k_contact_legs(s)
            self._k_contact_body(s)
            if self.consts.segment_contacts:
                self._k_seg_geom(s, terrain)
                self._k_contact_segments(s)
            self._k_forces(s, tick)
            self._k_free(s)
            self._k_limits(s)
            self._k_project(s)
        q = self.q.to_numpy()
        qd = self.qd.to_numpy()
        bad = ~(np.isfinite(q).all(-1) & np.isfinite(qd).all(-1))
        if bad.any():
            s, e = np.argwhere(bad)[0]
            raise FloatingPointError(f"rollout: env {e} became non-finite at substep {s} (t = {s * self.dt:.4f} s); "
                                     "lower the gains or the step, or check the inputs")
        self._forward_done = True
        return dict(q=q, qd=qd, contacts=self.was.to_numpy()[1:].astype(bool),
                    sliding=self.slip.to_numpy()[1:].astype(bool),
                    segment_contacts=self.seg_on.to_numpy()[1:].astype(bool),
                    segment_sliding=self.seg_slip.to_numpy()[1:].astype(bool))

    def backward(self, dq=None, dqd=None) -> dict:
        """Gradients of the loss L whose partial derivatives with respect to the stored
        trajectory are ``dq`` = dL/dq and ``dqd`` = dL/dqd, each (T + 1, n_envs, 11) (None: 0).
        Returns NumPy arrays ``q0``, ``qd0`` (n_envs, 11), ``targets`` (n_ticks, n_envs, 8),
        ``mass``, ``friction`` (n_envs,), ``kp``, ``kd`` (n_envs, 8)."""
        if not self._forward_done:
            raise RuntimeError("backward: call forward() first; the trajectory it stores is what is differentiated "
                               "(set_params/set_terrain/set_body_force invalidate it)")
        shape = (self.T + 1, self.n_envs, N_Q)
        seeds = []
        for name, g in (("dq", dq), ("dqd", dqd)):
            a = np.zeros(shape) if g is None else np.asarray(g, dtype=np.float64)
            if a.shape != shape:
                raise ValueError(f"{name}: expected shape {shape} (T + 1, n_envs, 11), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"{name}: contains NaN or inf")
            seeds.append(np.ascontiguousarray(a, dtype=self.np_float))
        for f in self._grad_fields:
            f.grad.fill(0.0)
        self.q.grad.from_numpy(seeds[0])
        self.qd.grad.from_numpy(seeds[1])
        for s in reversed(range(self.T)):
            tick = s // self.substeps
            self._k_project.grad(s)
            self._b_limits(s)  # dL/dM from the limit impulses (resets Wb)
            self._b_free(s)  # adds dL/dM from the solve and the momentum
            self.mw.grad.fill(1.0)
            self._k_mass_matrix.grad(s)  # dL/dM -> dL/dq[s], dL/dmass
            self._k_forces.grad(s, tick)
            if self.consts.segment_contacts:
                self._k_contact_segments.grad(s)
            self._k_contact_body.grad(s)
            self._k_contact_legs.grad(s)
            if s % self.substeps == 0:
                self._k_pd.grad(tick, s)
        out = dict(q0=self.q.grad.to_numpy()[0], qd0=self.qd.grad.to_numpy()[0], targets=self.target.grad.to_numpy())
        for name in _PARAMS:
            out[name] = getattr(self, name).grad.to_numpy()
        for k, v in out.items():
            if not np.all(np.isfinite(v)):
                raise FloatingPointError(f"backward: the gradient with respect to {k} is not finite")
        return out

    def rollout(self, q0, qd0=None, targets=None, mass=None, friction=None, kp=None, kd=None):
        """PyTorch autograd front end: ``(q, qd)`` trajectories (T + 1, n_envs, 11) as float64
        tensors, differentiable with respect to every tensor argument that requires grad.
        Parameters left None keep their current values (see :meth:`set_params`)."""
        from ._torch import rollout
        return rollout(self, q0, qd0, targets, mass, friction, kp, kd)

    def memory_bytes(self) -> int:
        """Bytes held by this object's fields (values, and gradients where kept), the
        simulator's own fields excluded."""
        total = 0
        for f in vars(self).values():
            if isinstance(f, (ti.ScalarField, ti.MatrixField)):
                n = int(np.prod(f.shape)) * (f.n * f.m if isinstance(f, ti.MatrixField) else 1)
                size = 4 if f.dtype in (ti.f32, ti.i32) else 8
                total += n * size * (2 if f.snode.ptr.has_adjoint() else 1)
        return total

    # ------------------------------------------------------------------ helpers
    def _param_array(self, name, value) -> np.ndarray:
        N = self.n_envs
        shape = (N,) if name in ("mass", "friction") else (N, N_JOINTS)
        a = np.asarray(value, dtype=np.float64)
        try:
            a = np.broadcast_to(a, shape)
        except ValueError:
            raise ValueError(f"{name}: expected a scalar or shape {shape}, got {np.shape(value)}") from None
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: contains NaN or inf")
        if name == "mass" and np.any(a <= 0):
            raise ValueError("mass: the body mass must be > 0")
        if name != "mass" and np.any(a < 0):
            raise ValueError(f"{name}: must be >= 0")
        return np.ascontiguousarray(a, dtype=self.np_float)

    @ti.kernel
    def _init(self, q0: ti.types.ndarray(), qd0: ti.types.ndarray(), tg: ti.types.ndarray()):
        for e in range(self.n_envs):
            for i in range(N_Q):
                self.q[0, e, i] = q0[e, i]
                self.qd[0, e, i] = qd0[e, i]
            for c in range(self.n_cp):
                self.was[0, e, c] = 0
                self.slip[0, e, c] = 0
                self.anchor[0, e, c] = ti.Vector([0.0, 0.0])
            for c in range(2 * N_LEGS):
                self.seg_on[0, e, c] = 0
                self.seg_slip[0, e, c] = 0
                self.seg_ci[0, e, c] = -1
                self.seg_side[0, e, c] = 1.0
                self.seg_anchor[0, e, c] = 0.0
        for t, e, j in ti.ndrange(self.n_ticks, self.n_envs, N_JOINTS):
            self.target[t, e, j] = tg[t, e, j]

    @ti.func
    def _state(self, s, e):
        q = ti.Vector([self.q[s, e, i] for i in ti.static(range(N_Q))])
        qd = ti.Vector([self.qd[s, e, i] for i in ti.static(range(N_Q))])
        return q, qd

    @ti.func
    def _mass_params(self, e):
        m = self.mass[e]
        return m + self.legs_mass, m * self.ib_per_kg

    @ti.func
    def _blocks_at(self, q, e):
        mtot, Ib = self._mass_params(e)
        K, cs = dyn.kinematics(self.consts, q)
        A, B, D = dyn.mass_blocks(self.consts, K, mtot, Ib)
        return A, B, D

    @ti.func
    def _leg_point_at(self, s, e, c):
        """Leg contact point c (run-time index) at substep s: offsets r0, r1, r2, position,
        velocity (the simulator's kinematics, one point per thread)."""
        k = c // self.n_lp
        q, qd = self._state(s, e)
        th = q[2]
        h = self.hip_xy[k]
        rh, u1, u2 = dyn.leg_kinematics(ti.cos(th), ti.sin(th), th, h[0], h[1], self.q[s, e, 3 + 2 * k],
                                       self.q[s, e, 4 + 2 * k])
        return dyn.leg_point_state(self.consts, rh, u1, u2, self.leg_pts[c - k * self.n_lp], q, qd,
                                         self.qd[s, e, 3 + 2 * k], self.qd[s, e, 4 + 2 * k])

    @ti.func
    def _body_point_at(self, s, e, b):
        """Body contact point b at substep s: offset r0, position, velocity."""
        q, qd = self._state(s, e)
        return dyn.body_contact_point(self.body_pts[b], ti.Vector([ti.cos(q[2]), ti.sin(q[2])]), q, qd)

    @ti.func
    def _contact_at(self, s, e, c, r0, r1, r2, p, v, mu):
        """Contact law at point c with the SDF linearised about the stored geometry; writes
        fgen[s] (force and its torques) and anchor[s + 1]."""
        n = self.sn[s, e, c]
        p0 = self.sp[s, e, c]
        d = self.sd[s, e, c] + n[0] * (p[0] - p0[0]) + n[1] * (p[1] - p0[1])
        F, a, sliding = dyn.contact_law(self.consts, p, v, d, n, self.anchor[s, e, c], self.was[s, e, c], mu)
        on = self.was[s + 1, e, c] != 0
        self.slip[s + 1, e, c] = ti.select(on, sliding, 0)
        self.fgen[s, e, c] = _contact_terms(on, F, r0, r1, r2)
        self.anchor[s + 1, e, c] = ti.Vector([ti.select(on, a[0], 0.0), ti.select(on, a[1], 0.0)])

    # ------------------------------------------------------------------ forward kernels
    @ti.kernel
    def _k_pd(self, tick: ti.i32, s: ti.i32):
        ti.loop_config(serialize=self.serial_ad)
        for e in range(self.n_envs):
            q, qd = self._state(s, e)
            for j in ti.static(range(N_JOINTS)):
                self.tau[tick, e, j] = dyn.pd_torque(self.consts, j, self.target[tick, e, j], q, qd, self.kp[e, j], self.kd[e, j])

    @ti.kernel
    def _k_geom(self, s: ti.i32, ta: ti.types.ndarray()):
        """Contact geometry of substep s (not differentiated): for every point, whether it is
        inside the terrain, and the SDF's distance and normal there."""
        T = ti.static([self.sim.terrain.spec.view(ta)])[0]
        ti.loop_config(serialize=self.serial)
        for e, c in ti.ndrange(self.n_envs, self.n_cp):
            p = ti.Vector([0.0, 0.0])
            if c < N_LEGS * self.n_lp:
                _r0, _r1, _r2, pl, _v = self._leg_point_at(s, e, c)
                p = pl
            else:
                _r0, pb, _v = self._body_point_at(s, e, c - N_LEGS * self.n_lp)
                p = pb
            d = 1.0
            n = ti.Vector([0.0, 1.0])
            if p[1] < T.height_bound(e, self.q[s, e, 0]):
                d, n = T.sdf(e, p)
            touching = 0
            if d < 0.0:
                touching = 1
            else:
                d = 0.0
            self.sd[s, e, c] = d
            self.sn[s, e, c] = n
            self.sp[s, e, c] = p
            self.was[s + 1, e, c] = touching

    @ti.kernel
    def _k_contact_legs(self, s: ti.i32):
        """Leg contact forces and anchors of substep s, one thread per (env, point)."""
        ti.loop_config(serialize=self.serial_ad)
        for e, c in ti.ndrange(self.n_envs, N_LEGS * self.n_lp):
            r0, r1, r2, p, v = self._leg_point_at(s, e, c)
            self._contact_at(s, e, c, r0, r1, r2, p, v, self.friction[e])

    @ti.kernel
    def _k_contact_body(self, s: ti.i32):
        """Body contact forces and anchors of substep s (body friction: the config's)."""
        ti.loop_config(serialize=self.serial_ad)
        for e, b in ti.ndrange(self.n_envs, self.n_bp):
            r0, p, v = self._body_point_at(s, e, b)
            z = ti.Vector([0.0, 0.0])
            self._contact_at(s, e, N_LEGS * self.n_lp + b, r0, z, z, p, v, self.consts.body_friction)

    @ti.func
    def _segment_at(self, s, e, slot):
        """Segment slot ``slot`` (2 k + link, run-time) at substep s: its start a, unit u and
        length, and the leg's frame (rh, u1, u2), as :meth:`StepKernels._segment_contact`."""
        P = self.consts
        k = slot // 2
        lower = slot % 2 == 1
        q, _qd = self._state(s, e)
        th = q[2]
        h = self.hip_xy[k]
        rh, u1, u2 = dyn.leg_kinematics(ti.cos(th), ti.sin(th), th, h[0], h[1], self.q[s, e, 3 + 2 * k],
                                        self.q[s, e, 4 + 2 * k])
        X = ti.Vector([q[0], q[1]])
        a = X + rh + ti.select(lower, P.upper_length, 0.0) * u1
        u = ti.Vector([ti.select(lower, u2[0], u1[0]), ti.select(lower, u2[1], u1[1])])
        return a, u, ti.select(lower, P.lower_length, P.upper_length), rh, u1, u2

    @ti.kernel
    def _k_seg_geom(self, s: ti.i32, ta: ti.types.ndarray()):
        """Which segment slots touch which terrain corner in substep s (not differentiated):
        the forward simulator's rule (a new contact takes the nearest corner within the
        capsule's radius and keeps it until it lets go), written to seg_on / seg_ci /
        seg_side[s + 1] and the corner to seg_w[s]."""
        P = self.consts
        T = ti.static([self.sim.terrain.spec.view(ta)])[0]
        ti.loop_config(serialize=self.serial)
        for e, slot in ti.ndrange(self.n_envs, 2 * N_LEGS):
            a, u, L, _rh, _u1, _u2 = self._segment_at(s, e, slot)
            on = 0
            ci = -1
            side = 1.0
            # a corner far off the capsule where none touches: its geometry stays finite
            w = a + ti.Vector([0.0, 1.0 + L])
            low = ti.min(a[1], a[1] + L * u[1]) - P.segment_radius
            if low < T.height_bound(e, self.q[s, e, 0]):
                if self.seg_on[s, e, slot]:
                    ci = self.seg_ci[s, e, slot]
                    side = self.seg_side[s, e, slot]
                else:
                    # every corner: those out of the legs' reach are never nearest (the forward
                    # simulator scans a window of them)
                    ci, side = dyn.nearest_corner(P, T, e, a, u, L, 0, T.n_corners[e])
                if ci >= 0:
                    wc = T.corners[e, ci]
                    s_c, off, cr = dyn.segment_corner(a, u, L, wc)
                    d, _n = dyn.segment_contact_geometry(P, u, s_c, off, cr, side, L)
                    if d < 0.0:
                        on = 1
                        w = wc
            self.seg_on[s + 1, e, slot] = on
            self.seg_ci[s + 1, e, slot] = ti.select(on != 0, ci, -1)
            self.seg_side[s + 1, e, slot] = side
            self.seg_w[s, e, slot] = w

    @ti.kernel
    def _k_contact_segments(self, s: ti.i32):
        """Segment contact forces and anchors of substep s (the legs' friction parameter), one
        thread per (env, slot): the corner from seg_w[s], the law of the forward simulator."""
        P = self.consts
        ti.loop_config(serialize=self.serial_ad)
        for e, slot in ti.ndrange(self.n_envs, 2 * N_LEGS):
            k = slot // 2
            q, qd = self._state(s, e)
            a, u, L, rh, u1, u2 = self._segment_at(s, e, slot)
            s_c, off, cr = dyn.segment_corner(a, u, L, self.seg_w[s, e, slot])
            d, n = dyn.segment_contact_geometry(P, u, s_c, off, cr, self.seg_side[s + 1, e, slot], L)
            lp = ti.Vector([ti.cast(slot % 2, float), s_c])
            r0, r1, r2, _p, v = dyn.leg_point_state(P, rh, u1, u2, lp, q, qd, self.qd[s, e, 3 + 2 * k],
                                                    self.qd[s, e, 4 + 2 * k])
            s_anchor = ti.select(self.seg_on[s, e, slot] != 0, self.seg_anchor[s, e, slot], s_c)
            F, sa, sliding = dyn.segment_contact_law(P, u, v, d, n, s_c, s_anchor, self.friction[e])
            on = self.seg_on[s + 1, e, slot] != 0
            self.seg_slip[s + 1, e, slot] = ti.select(on, sliding, 0)
            self.fseg[s, e, slot] = _contact_terms(on, F, r0, r1, r2)
            self.seg_anchor[s + 1, e, slot] = ti.select(on, sa, 0.0)

    @ti.kernel
    def _k_forces(self, s: ti.i32, tick: ti.i32):
        """Generalised forces of substep s: Qg[s] = (Qb (3), Qj (8), Fext (2), Text), the terms
        of :meth:`StepKernels._forces` in the same order, from the contact kernels' per-point terms."""
        ti.loop_config(serialize=self.serial_ad)
        for e in range(self.n_envs):
            q, qd = self._state(s, e)
            mtot, Ib = self._mass_params(e)
            K, cs = dyn.kinematics(self.consts, q)
            Qb0, Fe0, Text = dyn.base_forces(self.consts, self.body_force[e], mtot)
            # scalar accumulators, never a mutated local matrix (see taichi_quad.dynamics)
            b0, b1, b2, f0, f1 = Qb0[0], Qb0[1], Qb0[2], Fe0[0], Fe0[1]
            Qj = [0.0] * N_JOINTS
            for k in ti.static(range(N_LEGS)):
                Qa = self.tau[tick, e, 2 * k]
                Qk = self.tau[tick, e, 2 * k + 1]
                for link in ti.static(range(2)):
                    dQb, dT, dQa, dQk = dyn.link_force(self.consts, k, link, K, qd)
                    b0, b1, b2 = b0 + dQb[0], b1 + dQb[1], b2 + dQb[2]
                    Text = Text + dT
                    Qa = Qa + dQa
                    Qk = Qk + dQk
                for j in ti.static(range(self.n_lp)):
                    g = self.fgen[s, e, k * self.n_lp + j]
                    b0, b1, b2, f0, f1, Text = _add_point_terms(b0, b1, b2, f0, f1, Text, g)
                    Qa = Qa + g[3]
                    Qk = Qk + g[4]
                if ti.static(self.consts.segment_contacts):
                    for link in ti.static(range(2)):
                        g = self.fseg[s, e, 2 * k + link]
                        b0, b1, b2, f0, f1, Text = _add_point_terms(b0, b1, b2, f0, f1, Text, g)
                        Qa = Qa + g[3]
                        Qk = Qk + g[4]
                Qj[2 * k] = Qa
                Qj[2 * k + 1] = Qk
            for j in ti.static(range(self.n_bp)):
                g = self.fgen[s, e, N_LEGS * self.n_lp + j]
                b0, b1, b2, f0, f1, Text = _add_point_terms(b0, b1, b2, f0, f1, Text, g)
            self.Qg[s, e, 0] = b0
            self.Qg[s, e, 1] = b1
            self.Qg[s, e, 2] = b2
            for j in ti.static(range(N_JOINTS)):
                self.Qg[s, e, 3 + j] = Qj[j]
            self.Qg[s, e, 11] = f0
            self.Qg[s, e, 12] = f1
            self.Qg[s, e, 13] = Text

    @ti.kernel
    def _k_free(self, s: ti.i32):
        """Unconstrained velocity update vfree[s] = qd + dt M^-1 Q, and the momentum pb[s]."""
        ti.loop_config(serialize=self.serial)
        for e in range(self.n_envs):
            q, qd = self._state(s, e)
            A, B, D = self._blocks_at(q, e)
            Qb = ti.Vector([self.Qg[s, e, i] for i in ti.static(range(3))])
            Qj = ti.Vector([self.Qg[s, e, 3 + j] for j in ti.static(range(N_JOINTS))])
            vel, pb, _Sinv, _Dinv = dyn.free_velocity(self.consts, qd, A, B, D, Qb, Qj)
            for i in ti.static(range(N_Q)):
                self.vfree[s, e, i] = vel[i]
                self.acc[s, e, i] = (vel[i] - qd[i]) / self.dt
            for i in ti.static(range(3)):
                self.pb[s, e, i] = pb[i]

    @ti.kernel
    def _k_limits(self, s: ti.i32):
        """Joint speed and position limits: vlim[s] from vfree[s] by
        :meth:`Simulator._limit_sweeps`, recording each impulse for the adjoint."""
        ti.loop_config(serialize=self.serial)
        for e in range(self.n_envs):
            q, _qd = self._state(s, e)
            A, B, D = self._blocks_at(q, e)
            _ab, _aj, Sinv, Dinv = dyn.solve(self.consts, A, B, D, ti.Vector.zero(float, 3), ti.Vector.zero(float, N_JOINTS))
            vel = ti.Vector([self.vfree[s, e, i] for i in ti.static(range(N_Q))])
            vel, imp, side, clamp = dyn.limit_sweeps(self.consts, q, vel, B, Sinv, Dinv)
            for n in ti.static(range(2 * N_JOINTS)):
                self.imp[s, e, n] = imp[n]
                self.side[s, e, n] = side[n]
            for j in ti.static(range(N_JOINTS)):
                self.clamp[s, e, j] = clamp[j]
            for i in ti.static(range(N_Q)):
                self.vlim[s, e, i] = vel[i]

    @ti.kernel
    def _k_project(self, s: ti.i32):
        """Positions and the momentum-consistent base velocity: q[s + 1], qd[s + 1]."""
        ti.loop_config(serialize=self.serial_ad)
        for e in range(self.n_envs):
            q, qd = self._state(s, e)
            mtot, Ib = self._mass_params(e)
            vel = ti.Vector([self.vlim[s, e, i] for i in ti.static(range(N_Q))])
            pb = ti.Vector([self.pb[s, e, i] for i in ti.static(range(3))])
            Fext = ti.Vector([self.Qg[s, e, 11], self.Qg[s, e, 12]])
            q1, qd1, _K1, _cs1, _A1, _B1, _D1 = dyn.project(self.consts, q, qd, vel, pb, Fext, self.Qg[s, e, 13], mtot, Ib)
            for i in ti.static(range(N_Q)):
                self.q[s + 1, e, i] = q1[i]
                self.qd[s + 1, e, i] = qd1[i]

    @ti.kernel
    def _k_mass_matrix(self, s: ti.i32):
        """mw = sum(Wb * M's structural entries at q[s], mass); its autodiff maps dL/dM onto
        q[s] and the body mass."""
        ti.loop_config(serialize=self.serial_ad)
        for e in range(self.n_envs):
            q, _qd = self._state(s, e)
            A, B, D = self._blocks_at(q, e)
            acc = 0.0
            for i in ti.static(range(3)):
                for j in ti.static(range(3)):
                    acc += self.Wb[e, 3 * i + j] * A[i, j]
                for j in ti.static(range(N_JOINTS)):
                    acc += self.Wb[e, 9 + 8 * i + j] * B[i, j]
            for k in ti.static(range(N_LEGS)):
                for r in ti.static(range(2)):
                    for c in ti.static(range(2)):
                        acc += self.Wb[e, 33 + 4 * k + 2 * r + c] * D[r, 2 * k + c]
            self.mw[e] = acc

    # ------------------------------------------------------------------ hand-written adjoints
    @ti.func
    def _bound_slopes(self, q):
        """d(lo_j)/dq_j and d(hi_j)/dq_j of :meth:`Simulator._velocity_bounds` (8 each)."""
        P = self.consts
        dlo = ti.Vector.zero(float, N_JOINTS)
        dhi = ti.Vector.zero(float, N_JOINTS)
        if ti.static(P.joint_limits):
            for j in ti.static(range(N_JOINTS)):
                h = (P.joint_upper[j] - q[3 + j]) / self.dt
                l = (P.joint_lower[j] - q[3 + j]) / self.dt
                hi_ok = h > 0.0
                lo_ok = l < 0.0
                if ti.static(P.speed_limits):
                    hi_ok = hi_ok and h < P.joint_speed_limit[j]
                    lo_ok = lo_ok and l > -P.joint_speed_limit[j]
                if hi_ok:
                    dhi[j] = -1.0 / self.dt
                if lo_ok:
                    dlo[j] = -1.0 / self.dt
        return dlo, dhi

    @ti.func
    def _add_outer(self, e, u, w):
        """dL/dM += u w^T, on the structural entries (see ``Wb``)."""
        for i in ti.static(range(3)):
            for j in ti.static(range(3)):
                self.Wb[e, 3 * i + j] += u[i] * w[j]
            for j in ti.static(range(N_JOINTS)):
                self.Wb[e, 9 + 8 * i + j] += u[i] * w[3 + j] + u[3 + j] * w[i]
        for k in ti.static(range(N_LEGS)):
            for r in ti.static(range(2)):
                for c in ti.static(range(2)):
                    self.Wb[e, 33 + 4 * k + 2 * r + c] += u[3 + 2 * k + r] * w[3 + 2 * k + c]

    @ti.func
    def _unit(self, n: ti.template(), j):
        """Unit vector e_j of length n for a run-time index j."""
        return ti.Vector([ti.select(j == c, 1.0, 0.0) for c in ti.static(range(n))])

    @ti.func
    def _minv(self, A, B, D, r):
        """M^-1 r (11) with the forward solver."""
        ab, aj, _S, _D = dyn.solve(self.consts, A, B, D, ti.Vector([r[0], r[1], r[2]]),
                                         ti.Vector([r[3 + j] for j in ti.static(range(N_JOINTS))]))
        return ti.Vector([ab[0], ab[1], ab[2]] + [aj[j] for j in ti.static(range(N_JOINTS))])

    @ti.kernel
    def _b_limits(self, s: ti.i32):
        """Adjoint of the limit sweeps (impulses v += imp_n x_j, imp_n = (bound - v_j) / x_jj,
        x_j = M^-1 e_j, then a clamp): vlim.grad[s] -> vfree.grad[s], q.grad[s] (through the
        position-limit bounds) and dL/dM = -sum_j (M^-1 g_j) x_j^T."""
        ti.loop_config(serialize=self.serial)
        for e in range(self.n_envs):
            for i in range(49):
                self.Wb[e, i] = 0.0
            for p, i in ti.ndrange(N_JOINTS, N_Q):
                self.gcol[e, p, i] = 0.0
            if ti.static(not (self.consts.speed_limits or self.consts.joint_limits)):
                for i in ti.static(range(N_Q)):
                    self.vfree.grad[s, e, i] += self.vlim.grad[s, e, i]
            else:
                q, _qd = self._state(s, e)
                A, B, D = self._blocks_at(q, e)
                dlo, dhi = self._bound_slopes(q)
                vb = ti.Vector([self.vlim.grad[s, e, i] for i in ti.static(range(N_Q))])
                for j in ti.static(range(N_JOINTS)):
                    cl = self.clamp[s, e, j]
                    if cl != 0:
                        self.q.grad[s, e, 3 + j] += vb[3 + j] * (dhi[j] if cl == 1 else dlo[j])
                        vb[3 + j] = 0.0
                for nr in range(2 * N_JOINTS):
                    n = 2 * N_JOINTS - 1 - nr
                    side = self.side[s, e, n]
                    if side != 0:
                        j = n % N_JOINTS
                        ej = self._unit(N_JOINTS, j)
                        eq = self._unit(N_Q, 3 + j)
                        x = self._minv(A, B, D, self._unit(N_Q, 3 + j))
                        xjj = x.dot(eq)
                        im = self.imp[s, e, n]
                        ib = vb.dot(x)
                        xb = im * vb - (ib * im / xjj) * eq
                        for m in ti.static(range(N_Q)):
                            self.gcol[e, j, m] += xb[m]
                        vb -= (ib / xjj) * eq
                        slope = ti.select(side == 1, dhi.dot(ej), dlo.dot(ej))
                        self.q.grad[s, e, 3 + j] += (ib / xjj) * slope
                for i in ti.static(range(N_Q)):
                    self.vfree.grad[s, e, i] += vb[i]
                for j in range(N_JOINTS):
                    g = ti.Vector([self.gcol[e, j, m] for m in ti.static(range(N_Q))])
                    if g.norm_sqr() > 0.0:
                        y = self._minv(A, B, D, g)
                        x = self._minv(A, B, D, self._unit(N_Q, 3 + j))
                        self._add_outer(e, -y, x)

    @ti.kernel
    def _b_free(self, s: ti.i32):
        """Adjoint of :meth:`Simulator._free_velocity` (vel = qd + dt M^-1 Q, pb = (M qd)[:3]):
        lambda = M^-1 (dt dL/dvel) -> dL/dQ; dL/dM += -lambda a^T + [dL/dpb qd^T; 0]."""
        ti.loop_config(serialize=self.serial)
        for e in range(self.n_envs):
            q, qd = self._state(s, e)
            A, B, D = self._blocks_at(q, e)
            vb = ti.Vector([self.vfree.grad[s, e, i] for i in ti.static(range(N_Q))])
            pbb = ti.Vector([self.pb.grad[s, e, i] for i in ti.static(range(3))])
            lb, lj, _S, _D = dyn.solve(self.consts, A, B, D, self.dt * ti.Vector([vb[0], vb[1], vb[2]]),
                                        self.dt * ti.Vector([vb[3 + j] for j in ti.static(range(N_JOINTS))]))
            lam = ti.Vector([lb[0], lb[1], lb[2]] + [lj[j] for j in ti.static(range(N_JOINTS))])
            for i in ti.static(range(N_Q)):
                self.Qg.grad[s, e, i] += lam[i]
            # momentum pb = A qd_b + B qd_j
            gb = A @ pbb
            gj = B.transpose() @ pbb
            for i in ti.static(range(3)):
                self.qd.grad[s, e, i] += vb[i] + gb[i]
            for j in ti.static(range(N_JOINTS)):
                self.qd.grad[s, e, 3 + j] += vb[3 + j] + gj[j]
            a = ti.Vector([self.acc[s, e, i] for i in ti.static(range(N_Q))])
            self._add_outer(e, -lam, a)
            self._add_outer(e, ti.Vector([pbb[0], pbb[1], pbb[2]] + [0.0] * N_JOINTS), qd)
