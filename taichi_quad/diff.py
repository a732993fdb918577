"""Differentiable rollouts: reverse-mode gradients through the simulator's physics.

:class:`DiffSimulator` runs the equations of :class:`~taichi_quad.sim.Simulator`: the stage
functions of :mod:`taichi_quad.dynamics` (``pd_torque``, ``kinematics``, ``mass_blocks``,
``link_force``, the contact points, ``contact_law``, ``free_velocity``, ``limit_sweeps`` and
``project``), one ``ti.func`` per stage that writes time-indexed arrays, and runs their
adjoints backwards:

==================  ======================================  ==============================
stage (forward)     computes                                adjoint
==================  ======================================  ==============================
``_f_pd``           PD torques at each PD tick              Taichi autodiff (``_k_pd``)
``_f_geom``         SDF distance, normal, contact flags     none (see below)
``_f_contact_*``    contact forces, friction anchors        Taichi autodiff
``_f_seg_geom``     the corner each leg segment touches     none
(segments)          segment contact forces, anchors         Taichi autodiff
``_f_forces``       generalised forces Q                    Taichi autodiff
``_f_free``         qd + dt M^-1 Q, momentum                by hand: another solve with M
``_f_limits``       joint speed / position limit impulses   by hand (``_b_limits``)
``_f_project``      positions, momentum-consistent base     Taichi autodiff (``_k_project``)
==================  ======================================  ==============================

The forward pass is one launch per substep (``_k_substep``: each stage a loop of its own, so
that LLVM compiles them as the separate functions they were; one loop over the whole rollout
ran faster but took 3x as long to compile).  The backward pass is three or four launches per
substep: ``_k_project``'s autodiff, the hand-written
adjoints (``_k_adjoint_solve``), and the autodiff of ``_k_contacts_forces`` (the contact
forces, Q and mw), then ``_k_pd``'s at a PD tick.  The hand-written adjoints produce dL/dM as a
matrix W; ``_f_mass_matrix`` (mw = sum(W * M(q, mass))) maps it onto q and the body mass through
autodiff.  Taichi 1.7's autodiff takes minutes to compile the arrowhead solve and the
Gauss-Seidel limit sweeps, and fails on the SDF's loops; these adjoints keep the whole compile
near a minute.  A new term in a stage of :mod:`taichi_quad.dynamics` reaches this path by
itself where autodiff differentiates that stage; in ``free_velocity`` or ``limit_sweeps`` its
adjoint here (``_b_free``, ``_b_limits``) must follow.

The kernels take every array as an argument (:class:`DiffKernels`): one compiled set serves
every env count and horizon of a configuration, and Taichi's offline cache keeps it.

Contact geometry: ``_f_geom`` evaluates the SDF once; ``_f_contact_legs/_body`` use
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
from .packed import Layout
from .sim import Simulator
from .terrain import Terrain, TerrainBatch

_PARAMS = ("mass", "friction", "kp", "kd")
ND = ti.types.ndarray()  # a kernel argument: any shape, so one compile serves every env count and horizon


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


def tape_layout(n_cp: int, n_seg: int) -> Layout:
    """A substep's differentiated values, one row per (substep, env) of the tape: the state,
    the contact anchors and per-point terms (force, its torques about body, hip and knee), the
    generalised forces Qg = (Qb (3), Qj (8), Fext (2), Text), the free and limited velocities,
    the momentum (linear, angular about the body centre), and at row ``tick`` the PD torques
    and the joint targets."""
    return Layout([("q", N_Q, 1), ("qd", N_Q, 1), ("anchor", n_cp, 2), ("fgen", n_cp, 5), ("seg_anchor", n_seg, 1),
                   ("fseg", n_seg, 5), ("Qg", 14, 1), ("vfree", N_Q, 1), ("pb", 3, 1), ("vlim", N_Q, 1),
                   ("tau", N_JOINTS, 1), ("target", N_JOINTS, 1)])


def record_layout(n_cp: int, n_seg: int) -> Layout:
    """What the forward pass records for the adjoints, not differentiated: M^-1 Q; per point,
    in contact during substep s - 1 and sliding; the contact geometry (distance, normal,
    point); per segment slot, in contact, its corner's index and side, sliding, the corner;
    the limit impulses and the bound each hit (-1 lower, 1 upper, 0 none); the final clamp."""
    return Layout([("acc", N_Q, 1), ("was", n_cp, 1, "i"), ("slip", n_cp, 1, "i"), ("sd", n_cp, 1), ("sn", n_cp, 2),
                   ("sp", n_cp, 2), ("seg_on", n_seg, 1, "i"), ("seg_ci", n_seg, 1, "i"), ("seg_side", n_seg, 1),
                   ("seg_slip", n_seg, 1, "i"), ("seg_w", n_seg, 2), ("imp", 2 * N_JOINTS, 1),
                   ("side", 2 * N_JOINTS, 1, "i"), ("clamp", N_JOINTS, 1, "i")])


# per env: the parameters with gradients, and mw, the mass-matrix kernel's output
PARAM_LAYOUT = Layout([("mass", 1, 1), ("friction", 1, 1), ("kp", N_JOINTS, 1), ("kd", N_JOINTS, 1), ("mw", 1, 1)])
# per env, scratch: dL/dM on M's 49 structural entries (A 3x3; B 3x8, counting both B and B^T;
# the legs' 2x2 D blocks), dL/dx_j of the limit adjoint (8 x 11), the body force
SCRATCH_LAYOUT = Layout([("Wb", 49, 1), ("gcol", N_JOINTS * N_Q, 1), ("body_force", 1, 3)])


@ti.data_oriented
class _Views:
    """The kernels' arrays as layout views: t (tape), r (record), p (parameters), x (scratch),
    g (the tape's gradient)."""

    def __init__(self, **views):
        for k, v in views.items():
            setattr(self, k, v)


@ti.data_oriented
class DiffKernels:
    """The differentiable path's kernels for one set of compile-time constants.  Every kernel
    takes the arrays as arguments, (substeps + 1, envs, width) tapes and (1, envs, width)
    per-env rows, so one compiled set serves every env count and horizon, and Taichi's offline
    cache keeps it across processes; :meth:`shared` hands out one instance per set of constants."""

    _shared = {}  # "runtime": Taichi's runtime; key -> instance

    @classmethod
    def shared(cls, *args):
        runtime = ti.lang.impl.get_runtime()
        if DiffKernels._shared.get("runtime") is not runtime:
            DiffKernels._shared = {"runtime": runtime}
        key = (cls,) + args
        k = DiffKernels._shared.get(key)
        if k is None:
            k = DiffKernels._shared[key] = cls(*args)
        return k

    def __init__(self, consts, terrain, leg_points, body_points, dt, substeps, legs_mass, ib_per_kg, serial):
        self.consts = consts  # the stages' compile-time constants (taichi_quad.dynamics)
        self.terrain = terrain  # TerrainSpec
        self.leg_points = leg_points  # ((segment, distance), ...)
        self.body_points = body_points  # ((x, y), ...) body frame
        self.dt = dt
        self.substeps = substeps  # substeps per PD tick
        self.legs_mass = legs_mass
        self.ib_per_kg = ib_per_kg
        self.serial = serial
        # Kernels that Taichi differentiates never run their env loop serially: with
        # ``loop_config(serialize=True)``, Taichi 1.7's reverse mode gave env 1 of 2 a zero
        # gradient in the projection and a wrong one in the mass-matrix map (tests/test_diff.py
        # checks every env at several n_envs); the hand-written adjoints may run serially.
        self.serial_ad = False
        self.n_cp = consts.n_contact_points
        self.n_lp = consts.n_leg_points
        self.n_bp = consts.n_body_points
        self.tape = tape_layout(self.n_cp, 2 * N_LEGS)
        self.record = record_layout(self.n_cp, 2 * N_LEGS)

    def _views(self, A, R, P=None, X=None, G=None):
        v = dict(t=self.tape.tape_view(A), r=self.record.tape_view(R))
        if P is not None:
            v.update(p=PARAM_LAYOUT.tape_view(P), x=SCRATCH_LAYOUT.tape_view(X))
        if G is not None:
            v["g"] = self.tape.tape_view(G)
        return _Views(**v)

    @ti.func
    def _hip(self, k):
        H = ti.Matrix(self.consts.hips)
        return ti.Vector([H[k, 0], H[k, 1]])

    @ti.func
    def _leg_pt(self, j):
        T = ti.Matrix(self.leg_points)
        return ti.Vector([T[j, 0], T[j, 1]])

    @ti.func
    def _body_pt(self, j):
        T = ti.Matrix(self.body_points)
        return ti.Vector([T[j, 0], T[j, 1]])

    @ti.kernel
    def _init(self, q0: ND, qd0: ND, tg: ND, nA: ND, nR: ND):
        S = ti.static([self._views(nA, nR)])[0]
        for e in range(nA.shape[1]):
            for i in range(N_Q):
                S.t.q[0, e, i] = q0[e, i]
                S.t.qd[0, e, i] = qd0[e, i]
            for c in range(self.n_cp):
                S.r.was[0, e, c] = 0
                S.r.slip[0, e, c] = 0
                S.t.anchor.put(0, e, c, ti.Vector([0.0, 0.0]))
            for c in range(2 * N_LEGS):
                S.r.seg_on[0, e, c] = 0
                S.r.seg_slip[0, e, c] = 0
                S.r.seg_ci[0, e, c] = -1
                S.r.seg_side[0, e, c] = 1.0
                S.t.seg_anchor[0, e, c] = 0.0
        for t, e, j in ti.ndrange(tg.shape[0], nA.shape[1], N_JOINTS):
            S.t.target[t, e, j] = tg[t, e, j]

    @ti.func
    def _state(self, S: ti.template(), s, e):
        q = ti.Vector([S.t.q[s, e, i] for i in ti.static(range(N_Q))])
        qd = ti.Vector([S.t.qd[s, e, i] for i in ti.static(range(N_Q))])
        return q, qd

    @ti.func
    def _mass_params(self, S: ti.template(), e):
        m = S.p.mass[0, e]
        return m + self.legs_mass, m * self.ib_per_kg

    @ti.func
    def _blocks_at(self, S: ti.template(), q, e):
        mtot, Ib = self._mass_params(S, e)
        K, cs = dyn.kinematics(self.consts, q)
        A, B, D = dyn.mass_blocks(self.consts, K, mtot, Ib)
        return A, B, D

    @ti.func
    def _leg_point_at(self, S: ti.template(), s, e, c):
        """Leg contact point c (run-time index) at substep s: offsets r0, r1, r2, position,
        velocity (the simulator's kinematics, one point per thread)."""
        k = c // self.n_lp
        q, qd = self._state(S, s, e)
        th = q[2]
        h = self._hip(k)
        rh, u1, u2 = dyn.leg_kinematics(ti.cos(th), ti.sin(th), th, h[0], h[1], S.t.q[s, e, 3 + 2 * k],
                                       S.t.q[s, e, 4 + 2 * k])
        return dyn.leg_point_state(self.consts, rh, u1, u2, self._leg_pt(c - k * self.n_lp), q, qd,
                                         S.t.qd[s, e, 3 + 2 * k], S.t.qd[s, e, 4 + 2 * k])

    @ti.func
    def _body_point_at(self, S: ti.template(), s, e, b):
        """Body contact point b at substep s: offset r0, position, velocity."""
        q, qd = self._state(S, s, e)
        return dyn.body_contact_point(self._body_pt(b), ti.Vector([ti.cos(q[2]), ti.sin(q[2])]), q, qd)

    @ti.func
    def _contact_at(self, S: ti.template(), s, e, c, r0, r1, r2, p, v, mu):
        """Contact law at point c with the SDF linearised about the stored geometry; writes
        fgen[s] (force and its torques) and anchor[s + 1]."""
        n = S.r.sn[s, e, c]
        p0 = S.r.sp[s, e, c]
        d = S.r.sd[s, e, c] + n[0] * (p[0] - p0[0]) + n[1] * (p[1] - p0[1])
        F, a, sliding = dyn.contact_law(self.consts, p, v, d, n, S.t.anchor[s, e, c], S.r.was[s, e, c], mu)
        on = S.r.was[s + 1, e, c] != 0
        S.r.slip[s + 1, e, c] = ti.select(on, sliding, 0)
        S.t.fgen.put(s, e, c, _contact_terms(on, F, r0, r1, r2))
        S.t.anchor.put(s + 1, e, c, ti.Vector([ti.select(on, a[0], 0.0), ti.select(on, a[1], 0.0)]))

    # ------------------------------------------------------------------ forward kernels
    @ti.func
    def _f_pd(self, S: ti.template(), T: ti.template(), s, tick, e):
        q, qd = self._state(S, s, e)
        for j in ti.static(range(N_JOINTS)):
            S.t.tau[tick, e, j] = dyn.pd_torque(self.consts, j, S.t.target[tick, e, j], q, qd, S.p.kp[0, e, j],
                                                S.p.kd[0, e, j])

    @ti.kernel
    def _k_pd(self, s: ti.i32, tick: ti.i32, ta: ND, nA: ND, nR: ND, nP: ND, nX: ND):
        S = ti.static([self._views(nA, nR, nP, nX)])[0]
        T = ti.static([self.terrain.view(ta)])[0]
        ti.loop_config(serialize=self.serial_ad)
        for e in range(nA.shape[1]):
            self._f_pd(S, T, s, tick, e)

    @ti.func
    def _f_geom(self, S: ti.template(), T: ti.template(), s, tick, e, c):
        """Contact geometry of substep s (not differentiated): for every point, whether it is
        inside the terrain, and the SDF's distance and normal there."""
        p = ti.Vector([0.0, 0.0])
        if c < N_LEGS * self.n_lp:
            _r0, _r1, _r2, pl, _v = self._leg_point_at(S, s, e, c)
            p = pl
        else:
            _r0, pb, _v = self._body_point_at(S, s, e, c - N_LEGS * self.n_lp)
            p = pb
        d = 1.0
        n = ti.Vector([0.0, 1.0])
        if p[1] < T.height_bound(e, S.t.q[s, e, 0]):
            d, n = T.sdf(e, p)
        touching = 0
        if d < 0.0:
            touching = 1
        else:
            d = 0.0
        S.r.sd[s, e, c] = d
        S.r.sn.put(s, e, c, n)
        S.r.sp.put(s, e, c, p)
        S.r.was[s + 1, e, c] = touching

    @ti.func
    def _f_contact_legs(self, S: ti.template(), T: ti.template(), s, tick, e, c):
        """Leg contact forces and anchors of substep s, one thread per (env, point)."""
        r0, r1, r2, p, v = self._leg_point_at(S, s, e, c)
        self._contact_at(S, s, e, c, r0, r1, r2, p, v, S.p.friction[0, e])

    @ti.func
    def _f_contact_body(self, S: ti.template(), T: ti.template(), s, tick, e, b):
        """Body contact forces and anchors of substep s (body friction: the config's)."""
        r0, p, v = self._body_point_at(S, s, e, b)
        z = ti.Vector([0.0, 0.0])
        self._contact_at(S, s, e, N_LEGS * self.n_lp + b, r0, z, z, p, v, self.consts.body_friction)

    @ti.func
    def _segment_at(self, S: ti.template(), s, e, slot):
        """Segment slot ``slot`` (2 k + link, run-time) at substep s: its start a, unit u and
        length, and the leg's frame (rh, u1, u2), as :meth:`StepKernels._segment_contact`."""
        P = self.consts
        k = slot // 2
        lower = slot % 2 == 1
        q, _qd = self._state(S, s, e)
        th = q[2]
        h = self._hip(k)
        rh, u1, u2 = dyn.leg_kinematics(ti.cos(th), ti.sin(th), th, h[0], h[1], S.t.q[s, e, 3 + 2 * k],
                                        S.t.q[s, e, 4 + 2 * k])
        X = ti.Vector([q[0], q[1]])
        a = X + rh + ti.select(lower, P.upper_length, 0.0) * u1
        u = ti.Vector([ti.select(lower, u2[0], u1[0]), ti.select(lower, u2[1], u1[1])])
        return a, u, ti.select(lower, P.lower_length, P.upper_length), rh, u1, u2

    @ti.func
    def _f_seg_geom(self, S: ti.template(), T: ti.template(), s, tick, e, slot):
        """Which segment slots touch which terrain corner in substep s (not differentiated):
        the forward simulator's rule (a new contact takes the nearest corner within the
        capsule's radius and keeps it until it lets go), written to seg_on / seg_ci /
        seg_side[s + 1] and the corner to seg_w[s]."""
        P = self.consts
        a, u, L, _rh, _u1, _u2 = self._segment_at(S, s, e, slot)
        on = 0
        ci = -1
        side = 1.0
        # a corner far off the capsule where none touches: its geometry stays finite
        w = a + ti.Vector([0.0, 1.0 + L])
        low = ti.min(a[1], a[1] + L * u[1]) - P.segment_radius
        if low < T.height_bound(e, S.t.q[s, e, 0]):
            if S.r.seg_on[s, e, slot]:
                ci = S.r.seg_ci[s, e, slot]
                side = S.r.seg_side[s, e, slot]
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
        S.r.seg_on[s + 1, e, slot] = on
        S.r.seg_ci[s + 1, e, slot] = ti.select(on != 0, ci, -1)
        S.r.seg_side[s + 1, e, slot] = side
        S.r.seg_w.put(s, e, slot, w)

    @ti.func
    def _f_contact_segments(self, S: ti.template(), T: ti.template(), s, tick, e, slot):
        """Segment contact forces and anchors of substep s (the legs' friction parameter), one
        thread per (env, slot): the corner from seg_w[s], the law of the forward simulator."""
        P = self.consts
        k = slot // 2
        q, qd = self._state(S, s, e)
        a, u, L, rh, u1, u2 = self._segment_at(S, s, e, slot)
        s_c, off, cr = dyn.segment_corner(a, u, L, S.r.seg_w[s, e, slot])
        d, n = dyn.segment_contact_geometry(P, u, s_c, off, cr, S.r.seg_side[s + 1, e, slot], L)
        lp = ti.Vector([ti.cast(slot % 2, float), s_c])
        r0, r1, r2, _p, v = dyn.leg_point_state(P, rh, u1, u2, lp, q, qd, S.t.qd[s, e, 3 + 2 * k],
                                                S.t.qd[s, e, 4 + 2 * k])
        s_anchor = ti.select(S.r.seg_on[s, e, slot] != 0, S.t.seg_anchor[s, e, slot], s_c)
        F, sa, sliding = dyn.segment_contact_law(P, u, v, d, n, s_c, s_anchor, S.p.friction[0, e])
        on = S.r.seg_on[s + 1, e, slot] != 0
        S.r.seg_slip[s + 1, e, slot] = ti.select(on, sliding, 0)
        S.t.fseg.put(s, e, slot, _contact_terms(on, F, r0, r1, r2))
        S.t.seg_anchor[s + 1, e, slot] = ti.select(on, sa, 0.0)

    @ti.func
    def _f_forces(self, S: ti.template(), T: ti.template(), s, tick, e):
        """Generalised forces of substep s: Qg[s] = (Qb (3), Qj (8), Fext (2), Text), the terms
        of :meth:`StepKernels._forces` in the same order, from the contact kernels' per-point terms."""
        q, qd = self._state(S, s, e)
        mtot, Ib = self._mass_params(S, e)
        K, cs = dyn.kinematics(self.consts, q)
        Qb0, Fe0, Text = dyn.base_forces(self.consts, S.x.body_force[0, e], mtot)
        # scalar accumulators, never a mutated local matrix (see taichi_quad.dynamics)
        b0, b1, b2, f0, f1 = Qb0[0], Qb0[1], Qb0[2], Fe0[0], Fe0[1]
        Qj = [0.0] * N_JOINTS
        for k in ti.static(range(N_LEGS)):
            Qa = S.t.tau[tick, e, 2 * k]
            Qk = S.t.tau[tick, e, 2 * k + 1]
            for link in ti.static(range(2)):
                dQb, dT, dQa, dQk = dyn.link_force(self.consts, k, link, K, qd)
                b0, b1, b2 = b0 + dQb[0], b1 + dQb[1], b2 + dQb[2]
                Text = Text + dT
                Qa = Qa + dQa
                Qk = Qk + dQk
            for j in ti.static(range(self.n_lp)):
                g = S.t.fgen[s, e, k * self.n_lp + j]
                b0, b1, b2, f0, f1, Text = _add_point_terms(b0, b1, b2, f0, f1, Text, g)
                Qa = Qa + g[3]
                Qk = Qk + g[4]
            if ti.static(self.consts.segment_contacts):
                for link in ti.static(range(2)):
                    g = S.t.fseg[s, e, 2 * k + link]
                    b0, b1, b2, f0, f1, Text = _add_point_terms(b0, b1, b2, f0, f1, Text, g)
                    Qa = Qa + g[3]
                    Qk = Qk + g[4]
            Qj[2 * k] = Qa
            Qj[2 * k + 1] = Qk
        for j in ti.static(range(self.n_bp)):
            g = S.t.fgen[s, e, N_LEGS * self.n_lp + j]
            b0, b1, b2, f0, f1, Text = _add_point_terms(b0, b1, b2, f0, f1, Text, g)
        S.t.Qg[s, e, 0] = b0
        S.t.Qg[s, e, 1] = b1
        S.t.Qg[s, e, 2] = b2
        for j in ti.static(range(N_JOINTS)):
            S.t.Qg[s, e, 3 + j] = Qj[j]
        S.t.Qg[s, e, 11] = f0
        S.t.Qg[s, e, 12] = f1
        S.t.Qg[s, e, 13] = Text

    @ti.func
    def _f_free(self, S: ti.template(), T: ti.template(), s, tick, e):
        """Unconstrained velocity update vfree[s] = qd + dt M^-1 Q, and the momentum pb[s]."""
        q, qd = self._state(S, s, e)
        A, B, D = self._blocks_at(S, q, e)
        Qb = ti.Vector([S.t.Qg[s, e, i] for i in ti.static(range(3))])
        Qj = ti.Vector([S.t.Qg[s, e, 3 + j] for j in ti.static(range(N_JOINTS))])
        vel, pb, _Sinv, _Dinv = dyn.free_velocity(self.consts, qd, A, B, D, Qb, Qj)
        for i in ti.static(range(N_Q)):
            S.t.vfree[s, e, i] = vel[i]
            S.r.acc[s, e, i] = (vel[i] - qd[i]) / self.dt
        for i in ti.static(range(3)):
            S.t.pb[s, e, i] = pb[i]

    @ti.func
    def _f_limits(self, S: ti.template(), T: ti.template(), s, tick, e):
        """Joint speed and position limits: vlim[s] from vfree[s] by
        :meth:`Simulator._limit_sweeps`, recording each impulse for the adjoint."""
        q, _qd = self._state(S, s, e)
        A, B, D = self._blocks_at(S, q, e)
        _ab, _aj, Sinv, Dinv = dyn.solve(self.consts, A, B, D, ti.Vector.zero(float, 3),
                                         ti.Vector.zero(float, N_JOINTS))
        vel = ti.Vector([S.t.vfree[s, e, i] for i in ti.static(range(N_Q))])
        vel, imp, side, clamp = dyn.limit_sweeps(self.consts, q, vel, B, Sinv, Dinv)
        for n in ti.static(range(2 * N_JOINTS)):
            S.r.imp[s, e, n] = imp[n]
            S.r.side[s, e, n] = side[n]
        for j in ti.static(range(N_JOINTS)):
            S.r.clamp[s, e, j] = clamp[j]
        for i in ti.static(range(N_Q)):
            S.t.vlim[s, e, i] = vel[i]

    @ti.func
    def _f_project(self, S: ti.template(), T: ti.template(), s, tick, e):
        """Positions and the momentum-consistent base velocity: q[s + 1], qd[s + 1]."""
        q, qd = self._state(S, s, e)
        mtot, Ib = self._mass_params(S, e)
        vel = ti.Vector([S.t.vlim[s, e, i] for i in ti.static(range(N_Q))])
        pb = ti.Vector([S.t.pb[s, e, i] for i in ti.static(range(3))])
        Fext = ti.Vector([S.t.Qg[s, e, 11], S.t.Qg[s, e, 12]])
        q1, qd1, _K1, _cs1, _A1, _B1, _D1 = dyn.project(self.consts, q, qd, vel, pb, Fext, S.t.Qg[s, e, 13], mtot, Ib)
        for i in ti.static(range(N_Q)):
            S.t.q[s + 1, e, i] = q1[i]
            S.t.qd[s + 1, e, i] = qd1[i]

    @ti.kernel
    def _k_project(self, s: ti.i32, tick: ti.i32, ta: ND, nA: ND, nR: ND, nP: ND, nX: ND):
        S = ti.static([self._views(nA, nR, nP, nX)])[0]
        T = ti.static([self.terrain.view(ta)])[0]
        ti.loop_config(serialize=self.serial_ad)
        for e in range(nA.shape[1]):
            self._f_project(S, T, s, tick, e)

    @ti.func
    def _f_mass_matrix(self, S: ti.template(), T: ti.template(), s, tick, e):
        """mw = sum(Wb * M's structural entries at q[s], mass); its autodiff maps dL/dM onto
        q[s] and the body mass."""
        q, _qd = self._state(S, s, e)
        A, B, D = self._blocks_at(S, q, e)
        acc = 0.0
        for i in ti.static(range(3)):
            for j in ti.static(range(3)):
                acc += S.x.Wb[0, e, 3 * i + j] * A[i, j]
            for j in ti.static(range(N_JOINTS)):
                acc += S.x.Wb[0, e, 9 + 8 * i + j] * B[i, j]
        for k in ti.static(range(N_LEGS)):
            for r in ti.static(range(2)):
                for c in ti.static(range(2)):
                    acc += S.x.Wb[0, e, 33 + 4 * k + 2 * r + c] * D[r, 2 * k + c]
        S.p.mw[0, e] = acc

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
    def _add_outer(self, S: ti.template(), e, u, w):
        """dL/dM += u w^T, on the structural entries (see ``Wb``)."""
        for i in ti.static(range(3)):
            for j in ti.static(range(3)):
                S.x.Wb[0, e, 3 * i + j] += u[i] * w[j]
            for j in ti.static(range(N_JOINTS)):
                S.x.Wb[0, e, 9 + 8 * i + j] += u[i] * w[3 + j] + u[3 + j] * w[i]
        for k in ti.static(range(N_LEGS)):
            for r in ti.static(range(2)):
                for c in ti.static(range(2)):
                    S.x.Wb[0, e, 33 + 4 * k + 2 * r + c] += u[3 + 2 * k + r] * w[3 + 2 * k + c]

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

    @ti.func
    def _b_limits(self, S: ti.template(), s, e):
        """Adjoint of the limit sweeps (impulses v += imp_n x_j, imp_n = (bound - v_j) / x_jj,
        x_j = M^-1 e_j, then a clamp): vlim.grad[s] -> vfree.grad[s], q.grad[s] (through the
        position-limit bounds) and dL/dM = -sum_j (M^-1 g_j) x_j^T."""
        for i in range(49):
            S.x.Wb[0, e, i] = 0.0
        for p, i in ti.ndrange(N_JOINTS, N_Q):
            S.x.gcol[0, e, p * N_Q + i] = 0.0
        if ti.static(not (self.consts.speed_limits or self.consts.joint_limits)):
            for i in ti.static(range(N_Q)):
                S.g.vfree[s, e, i] += S.g.vlim[s, e, i]
        else:
            q, _qd = self._state(S, s, e)
            A, B, D = self._blocks_at(S, q, e)
            dlo, dhi = self._bound_slopes(q)
            vb = ti.Vector([S.g.vlim[s, e, i] for i in ti.static(range(N_Q))])
            for j in ti.static(range(N_JOINTS)):
                cl = S.r.clamp[s, e, j]
                if cl != 0:
                    S.g.q[s, e, 3 + j] += vb[3 + j] * (dhi[j] if cl == 1 else dlo[j])
                    vb[3 + j] = 0.0
            for nr in range(2 * N_JOINTS):
                n = 2 * N_JOINTS - 1 - nr
                side = S.r.side[s, e, n]
                if side != 0:
                    j = n % N_JOINTS
                    ej = self._unit(N_JOINTS, j)
                    eq = self._unit(N_Q, 3 + j)
                    x = self._minv(A, B, D, self._unit(N_Q, 3 + j))
                    xjj = x.dot(eq)
                    im = S.r.imp[s, e, n]
                    ib = vb.dot(x)
                    xb = im * vb - (ib * im / xjj) * eq
                    for m in ti.static(range(N_Q)):
                        S.x.gcol[0, e, j * N_Q + m] += xb[m]
                    vb -= (ib / xjj) * eq
                    slope = ti.select(side == 1, dhi.dot(ej), dlo.dot(ej))
                    S.g.q[s, e, 3 + j] += (ib / xjj) * slope
            for i in ti.static(range(N_Q)):
                S.g.vfree[s, e, i] += vb[i]
            for j in range(N_JOINTS):
                g = ti.Vector([S.x.gcol[0, e, j * N_Q + m] for m in ti.static(range(N_Q))])
                if g.norm_sqr() > 0.0:
                    y = self._minv(A, B, D, g)
                    x = self._minv(A, B, D, self._unit(N_Q, 3 + j))
                    self._add_outer(S, e, -y, x)

    @ti.func
    def _b_free(self, S: ti.template(), s, e):
        """Adjoint of :meth:`Simulator._free_velocity` (vel = qd + dt M^-1 Q, pb = (M qd)[:3]):
        lambda = M^-1 (dt dL/dvel) -> dL/dQ; dL/dM += -lambda a^T + [dL/dpb qd^T; 0]."""
        q, qd = self._state(S, s, e)
        A, B, D = self._blocks_at(S, q, e)
        vb = ti.Vector([S.g.vfree[s, e, i] for i in ti.static(range(N_Q))])
        pbb = ti.Vector([S.g.pb[s, e, i] for i in ti.static(range(3))])
        lb, lj, _S, _D = dyn.solve(self.consts, A, B, D, self.dt * ti.Vector([vb[0], vb[1], vb[2]]),
                                    self.dt * ti.Vector([vb[3 + j] for j in ti.static(range(N_JOINTS))]))
        lam = ti.Vector([lb[0], lb[1], lb[2]] + [lj[j] for j in ti.static(range(N_JOINTS))])
        for i in ti.static(range(N_Q)):
            S.g.Qg[s, e, i] += lam[i]
        # momentum pb = A qd_b + B qd_j
        gb = A @ pbb
        gj = B.transpose() @ pbb
        for i in ti.static(range(3)):
            S.g.qd[s, e, i] += vb[i] + gb[i]
        for j in ti.static(range(N_JOINTS)):
            S.g.qd[s, e, 3 + j] += vb[3 + j] + gj[j]
        a = ti.Vector([S.r.acc[s, e, i] for i in ti.static(range(N_Q))])
        self._add_outer(S, e, -lam, a)
        self._add_outer(S, e, ti.Vector([pbb[0], pbb[1], pbb[2]] + [0.0] * N_JOINTS), qd)



    # ------------------------------------------------------------------ fused launches
    @ti.kernel
    def _k_substep(self, s: ti.i32, tick: ti.i32, pd: ti.i32, ta: ND, nA: ND, nR: ND, nP: ND, nX: ND):
        """One substep's forward stages in one launch (``pd``: 1 at a PD tick), each a loop of
        its own, as the per-stage kernels would run them (each stage's arithmetic is theirs)."""
        S = ti.static([self._views(nA, nR, nP, nX)])[0]
        T = ti.static([self.terrain.view(ta)])[0]
        N = nA.shape[1]
        for e in range(N * pd):
            self._f_pd(S, T, s, tick, e)
        for e, c in ti.ndrange(N, self.n_cp):
            self._f_geom(S, T, s, tick, e, c)
        for e, c in ti.ndrange(N, N_LEGS * self.n_lp):
            self._f_contact_legs(S, T, s, tick, e, c)
        for e, b in ti.ndrange(N, self.n_bp):
            self._f_contact_body(S, T, s, tick, e, b)
        if ti.static(self.consts.segment_contacts):
            for e, slot in ti.ndrange(N, 2 * N_LEGS):
                self._f_seg_geom(S, T, s, tick, e, slot)
            for e, slot in ti.ndrange(N, 2 * N_LEGS):
                self._f_contact_segments(S, T, s, tick, e, slot)
        for e in range(N):
            self._f_forces(S, T, s, tick, e)
        for e in range(N):
            self._f_free(S, T, s, tick, e)
        for e in range(N):
            self._f_limits(S, T, s, tick, e)
        for e in range(N):
            self._f_project(S, T, s, tick, e)

    @ti.kernel
    def _k_contacts_forces(self, s: ti.i32, tick: ti.i32, ta: ND, nA: ND, nR: ND, nP: ND, nX: ND):
        """For the backward pass only (its autodiff, one launch per substep): the contact
        forces, the generalised forces and mw of substep s, as their own kernels compute them."""
        S = ti.static([self._views(nA, nR, nP, nX)])[0]
        T = ti.static([self.terrain.view(ta)])[0]
        for e, c in ti.ndrange(nA.shape[1], N_LEGS * self.n_lp):
            self._f_contact_legs(S, T, s, tick, e, c)
        for e, b in ti.ndrange(nA.shape[1], self.n_bp):
            self._f_contact_body(S, T, s, tick, e, b)
        if ti.static(self.consts.segment_contacts):
            for e, slot in ti.ndrange(nA.shape[1], 2 * N_LEGS):
                self._f_contact_segments(S, T, s, tick, e, slot)
        for e in range(nA.shape[1]):
            self._f_forces(S, T, s, tick, e)
        for e in range(nA.shape[1]):
            self._f_mass_matrix(S, T, s, tick, e)

    @ti.kernel
    def _k_adjoint_solve(self, s: ti.i32, nA: ND, nG: ND, nR: ND, nP: ND, nX: ND, nPG: ND):
        """The hand-written adjoints of substep s in one launch: the limit sweeps', then the
        free velocity's (dL/dM into Wb), and the seed dL/dmw = 1 of the mass-matrix autodiff."""
        S = ti.static([self._views(nA, nR, nP, nX, nG)])[0]
        V = ti.static([PARAM_LAYOUT.tape_view(nPG)])[0]
        ti.loop_config(serialize=self.serial)
        for e in range(nA.shape[1]):
            self._b_limits(S, s, e)
            self._b_free(S, s, e)
            V.mw[0, e] = 1.0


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
        if cfg.contact_integrator != "explicit":
            raise ValueError(f"config.contact_integrator = {cfg.contact_integrator!r}: the differentiable path "
                             "integrates contacts explicitly only (its adjoints are of that substep)")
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
        self.consts = self.sim.consts  # the stages' compile-time constants (taichi_quad.dynamics)
        self.legs_mass = float(N_LEGS * (cfg.upper_mass + cfg.lower_mass))
        self.ib_per_kg = float(self.sim.model.body_inertia / cfg.body_mass)
        sim = self.sim
        self.kernels = DiffKernels.shared(self.consts, sim.terrain.spec, sim.leg_points, sim.body_points,
                                          float(self.dt), int(self.substeps), self.legs_mass, self.ib_per_kg,
                                          bool(self.serial))
        fp = ti.lang.impl.get_runtime().default_fp
        K = self.kernels
        # the tape (T + 1 substep rows; the PD torques and targets at row tick) and its
        # gradient, the forward pass's record, the parameters (with gradients), scratch
        self.tape = K.tape.allocate_tape(T + 1, N, fp, needs_grad=True)
        self.record = K.record.allocate_tape(T + 1, N, fp)
        self.params = PARAM_LAYOUT.allocate_tape(1, N, fp, needs_grad=True)
        self.scratch = SCRATCH_LAYOUT.allocate_tape(1, N, fp)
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
        if arrays:
            rows = self.params.to_numpy()
            for name, a in arrays.items():
                rows[0, :, PARAM_LAYOUT.columns(name)] = a.reshape(self.n_envs, -1)
            self.params.from_numpy(rows)
        self._forward_done = False

    def reset_params(self) -> None:
        """Parameters back to the config's values (body_mass, friction, kp, kd)."""
        cfg = self.config
        self.set_params(mass=cfg.body_mass, friction=cfg.friction, kp=np.array(cfg.kp), kd=np.array(cfg.kd))

    def get_params(self) -> dict:
        """The current parameters as NumPy arrays (see :meth:`set_params`)."""
        rows = self.params.to_numpy()[0]
        return {name: PARAM_LAYOUT.shaped(name, rows).copy() for name in _PARAMS}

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
        K = self.kernels
        A, R, P, X = self.tape, self.record, self.params, self.scratch
        K._init(q0, qd0, np.ascontiguousarray(tg, dtype=self.np_float), A, R)
        x = X.to_numpy()
        x[0, :, SCRATCH_LAYOUT.columns("body_force")] = self.sim.body_forces
        X.from_numpy(x)
        ta = self.sim.terrain.data
        for s in range(self.T):
            K._k_substep(s, s // self.substeps, int(s % self.substeps == 0), ta, A, R, P, X)
        rows, rec = A.to_numpy(), R.to_numpy()
        lay, rl = K.tape, K.record
        q = np.ascontiguousarray(rows[:, :, lay.columns("q")])
        qd = np.ascontiguousarray(rows[:, :, lay.columns("qd")])
        bad = ~(np.isfinite(q).all(-1) & np.isfinite(qd).all(-1))
        if bad.any():
            s, e = np.argwhere(bad)[0]
            raise FloatingPointError(f"rollout: env {e} became non-finite at substep {s} (t = {s * self.dt:.4f} s); "
                                     "lower the gains or the step, or check the inputs")
        self._forward_done = True
        flag = lambda name: rec[1:, :, rl.columns(name)] != 0  # noqa: E731
        return dict(q=q, qd=qd, contacts=flag("was"), sliding=flag("slip"), segment_contacts=flag("seg_on"),
                    segment_sliding=flag("seg_slip"))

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
        K = self.kernels
        A, R, P, X = self.tape, self.record, self.params, self.scratch
        g = np.zeros((self.T + 1, self.n_envs, K.tape.width), dtype=self.np_float)
        g[:, :, K.tape.columns("q")] = seeds[0]
        g[:, :, K.tape.columns("qd")] = seeds[1]
        A.grad.from_numpy(g)
        P.grad.fill(0.0)
        ta = self.sim.terrain.data
        for s in reversed(range(self.T)):
            tick = s // self.substeps
            args = (s, tick, ta, A, R, P, X)
            K._k_project.grad(*args)
            K._k_adjoint_solve(s, A, A.grad, R, P, X, P.grad)  # dL/dM into Wb; dL/dmw = 1
            K._k_contacts_forces.grad(*args)  # dL/dM -> dL/dq[s], dL/dmass; dL/dQ -> the contacts
            if s % self.substeps == 0:
                K._k_pd.grad(*args)
        ga, gp = A.grad.to_numpy(), P.grad.to_numpy()[0]
        out = dict(q0=ga[0, :, K.tape.columns("q")].copy(), qd0=ga[0, :, K.tape.columns("qd")].copy(),
                   targets=ga[:self.n_ticks, :, K.tape.columns("target")].copy())
        for name in _PARAMS:
            out[name] = PARAM_LAYOUT.shaped(name, gp).copy()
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
        """Bytes held by this object's arrays (values, and gradients where kept), the
        simulator's own arrays excluded."""
        size = 4 if self.np_float == np.float32 else 8
        total = 0
        for a, grad in ((self.tape, True), (self.record, False), (self.params, True), (self.scratch, False)):
            total += int(np.prod(a.shape)) * size * (2 if grad else 1)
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
