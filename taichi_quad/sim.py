"""Batched reduced-coordinate simulator of the 2-D quadruped, written as Taichi kernels.

One :class:`Simulator` holds ``n_envs`` independent robots, each on its own terrain.  Its step
kernel fuses all substeps of a call for all envs; the equations are the stage functions of
:mod:`taichi_quad.dynamics` (shared with the differentiable path, :mod:`taichi_quad.diff`), the
LiDAR is :func:`taichi_quad.lidar.cast`, the terrain is a
:class:`~taichi_quad.terrain_field.TerrainField`.  This module holds the state, the contact
bookkeeping and the public API.

Dynamics (per env, 11 DoF, see :mod:`taichi_quad.config` for the coordinates)
------------------------------------------------------------------------------
* ``M(q) qdd = Q``: the mass matrix is assembled from per-link Jacobians; it has an
  arrowhead structure (3 base DoF, four 2-DoF legs), so it is solved exactly by a Schur
  complement (four 2x2 and one 3x3 inverse) instead of a dense 11x11 Cholesky.
* ``Q`` = joint torques + gravity + contact forces (mapped by ``J^T``) - velocity-product
  (centripetal) terms.  In 2-D there is no gyroscopic term.
* PD at 100 Hz: ``tau = clip(Kp (q* - q) - Kd qd, +-torque_limit)`` computed at the start of
  each PD tick and held over its substeps (``pd_dt / substeps`` each).
* Integration: semi-implicit Euler.  Joint speeds are clipped after each update (paper
  Alg. 2) and joint limits are enforced by stopping the joint exactly at its limit (the
  limit holds under any torque).  The base velocity is then set from the system's linear
  and angular momentum, which are advanced by the external impulses only; so momentum is
  conserved to round-off in flight whatever the joints do, and joint clipping and limits act
  as internal impulses.
* Contacts: penalty springs on contact points (knees, shins, feet, body faces) against the
  terrain SDF: normal spring-damper (force >= 0) and a tangential stick spring with an
  anchor point, capped by Coulomb's mu * f_n (true static friction: no creep on a slope).
  A body point below the surface sets ``body_contact`` (the fall signal).

Shapes: every per-env array is ``(n_envs, ...)``.  Getters return NumPy copies; the
``*_into`` methods write into any array Taichi accepts (NumPy, or a torch tensor on the
arch's device, without a copy).
"""

from typing import Optional, Union

import numpy as np
import taichi as ti

from . import _checks
from . import dynamics as dyn
from . import lidar as lidar_mod
from .config import N_JOINTS, N_LEGS, N_Q, LidarConfig, ModelConfig
from .courses import CourseConfig, CoursePool, generate_courses
from .model import Model
from .terrain import Terrain, TerrainBatch
from .packed import Layout
from .terrain_field import TerrainField

RUNAWAY_SPEED = 1.0e4  # m/s or rad/s: any |qd| above this is a blow-up
RUNAWAY_POS = 1.0e6  # m: |x| or |y| above this is a blow-up
# m: the body's points skip their contact tests when its lowest point is this far above the
# terrain's height bound (far more than the round-off between that bound and a point's own y)
BODY_SKIP_MARGIN = 1.0e-3


# Simulator.read_outputs: the packed row of one env (flags as 0.0 / 1.0)
_OUT = Layout([(name, n, 1) for name, n in (
    ("q", N_Q), ("qd", N_Q), ("foot_contacts", N_LEGS), ("body_contacts", 1), ("blowup", 1),
    ("mean_abs_torques", N_JOINTS), ("joint_accelerations", N_JOINTS), ("joint_acceleration_sq", N_JOINTS),
    ("foot_contact_fraction", N_LEGS))])
_OUT_Q, _OUT_QD, _OUT_FEET, _OUT_BODY, _OUT_BLOWUP, _OUT_TAU, _OUT_QDD, _OUT_QDD_SQ, _OUT_FEET_FRAC = (
    _OUT.start(k) for k in _OUT.blocks)
# Simulator.reset_envs: the packed row of one reset env
_RESET = Layout([("q", N_Q, 1), ("qd", N_Q, 1), ("targets", N_JOINTS, 1), ("force", 3, 1)])
_RESET_Q, _RESET_QD, _RESET_T, _RESET_F = (_RESET.start(k) for k in _RESET.blocks)


def state_layout(n_contact_points: int) -> Layout:
    """The blocks of one env's state (:class:`~taichi_quad.packed.Layout`) for a robot with
    ``n_contact_points`` contact points: floats, then the integer blocks (kind ``"i"``)."""
    n_cp = n_contact_points
    return Layout([
        ("q", N_Q, 1), ("qd", N_Q, 1),
        ("target", N_JOINTS, 1), ("body_force", 1, 3),  # controls: joint targets; Fx (N), Fy (N), torque (Nm)
        ("anchor", n_cp, 2),  # the point contacts' stick anchors
        # segment contacts (ModelConfig.segment_contacts), one slot per leg link, 2 k + link: the
        # side of the corner it touched (+-1), the stick anchor (material coordinate along the
        # link, m), the force
        ("seg_side", 2 * N_LEGS, 1), ("seg_anchor", 2 * N_LEGS, 1), ("seg_force", 2 * N_LEGS, 2),
        # outputs of the last step() / tick()
        ("tau", N_JOINTS, 1), ("tau_abs_mean", N_JOINTS, 1), ("qdd_mean", N_JOINTS, 1), ("qdd_sq_mean", N_JOINTS, 1),
        ("contact_force", n_cp, 2),
        ("foot_contact_frac", N_LEGS, 1),  # fraction of the last call's substeps in contact
        ("in_contact", n_cp, 1, "i"),
        ("seg_in", 2 * N_LEGS, 1, "i"), ("seg_corner", 2 * N_LEGS, 1, "i"),  # segment slot in contact, its corner
        ("foot_contact", N_LEGS, 1, "i"), ("body_contact", 1, 1, "i"), ("blowup", 1, 1, "i"),
    ])


@ti.data_oriented
class StepKernels:
    """The simulator's kernels for one set of compile-time constants (robot, LiDAR, terrain
    capacities, loop schedule).  Every kernel takes the per-env arrays as arguments, so one
    compiled kernel serves every env count; :meth:`shared` hands out one instance per set of
    constants, so that simulators of any size in a process share its compiled kernels.

    The per-env state is one flat packed ndarray ``A`` (:func:`state_layout`), the terrain
    another, ``TA`` (:class:`TerrainField`).  A subclass may replace a stage (the physics
    ablation bench replaces :meth:`_limits`)."""

    _shared = {}  # "runtime": Taichi's runtime; (class, constants) -> instance

    @classmethod
    def shared(cls, consts, lidar_consts, terrain, leg_points, lower_mask, body_points, ray_angles, serial,
               block_dim):
        """The instance for these constants in the current Taichi program (a new ``ti.init``
        starts afresh: its kernels, and any field a subclass holds, belong to one program)."""
        # Taichi's Python runtime object, new at each ti.init (not its C++ program: a reference
        # to that kept it alive past ti.init, and its late destruction crashed the next program)
        runtime = ti.lang.impl.get_runtime()
        if StepKernels._shared.get("runtime") is not runtime:
            StepKernels._shared = {"runtime": runtime}
        args = (consts, lidar_consts, terrain, leg_points, lower_mask, body_points, ray_angles, bool(serial),
                int(block_dim))
        key = (cls,) + args
        k = StepKernels._shared.get(key)
        if k is None:
            k = StepKernels._shared[key] = cls(*args)
        return k

    def __init__(self, consts, lidar_consts, terrain, leg_points, lower_mask, body_points, ray_angles, serial,
                 block_dim):
        self.consts = consts
        self.lidar_consts = lidar_consts
        self.terrain = terrain  # TerrainSpec
        self.leg_points = leg_points  # ((segment, distance), ...)
        self.lower_mask = lower_mask  # (0 / 1, ...): the leg point is on the lower leg
        self.body_points = body_points  # ((x, y), ...) body frame
        self.ray_angles = ray_angles
        self.n_rays = len(ray_angles)
        self.serial = serial
        self.block_dim = block_dim
        self.state = state_layout(consts.n_contact_points)

    # ---- views of the kernel arguments (built at compile time) ----
    def _views(self, sa, ta):
        return [self.state.view(sa), self.terrain.view(ta)]

    @ti.func
    def _leg_point(self, j):
        """Leg contact point j's (segment, distance) (a run-time index into a constant table)."""
        T = ti.Matrix(self.leg_points)
        return ti.Vector([T[j, 0], T[j, 1]])

    @ti.func
    def _lower(self, j):
        return ti.Vector(self.lower_mask)[j]

    @ti.func
    def _body_point(self, j):
        T = ti.Matrix(self.body_points)
        return ti.Vector([T[j, 0], T[j, 1]])

    # ==================================================================
    # Kernels: small helpers
    # ==================================================================
    @ti.kernel
    def read_rows(self, A: ti.types.ndarray(), row: ti.i32, start: ti.i32, ids: ti.types.ndarray(),
                  out: ti.types.ndarray()):
        """Columns [start, start + out.shape[1]) of rows ids[r] of the flat array A (rows of
        ``row`` values) into row r of ``out``."""
        ti.loop_config(serialize=True)  # a copy is cheaper than a parallel launch here
        for r, j in ti.ndrange(ids.shape[0], out.shape[1]):
            out[r, j] = A[ids[r] * row + start + j]

    @ti.kernel
    def write_rows(self, A: ti.types.ndarray(), row: ti.i32, start: ti.i32, ids: ti.types.ndarray(),
                   vals: ti.types.ndarray()):
        """Row r of ``vals`` into columns [start, ...) of row ids[r] of the flat array A."""
        ti.loop_config(serialize=True)
        for r, j in ti.ndrange(ids.shape[0], vals.shape[1]):
            A[ids[r] * row + start + j] = vals[r, j]

    @ti.kernel
    def state_into(self, sa: ti.types.ndarray(), q_out: ti.types.ndarray(), qd_out: ti.types.ndarray()):
        S = ti.static([self.state.view(sa)])[0]
        ti.loop_config(serialize=True)
        for e in range(sa.shape[0] // ti.static(self.state.width)):
            for i in range(N_Q):
                q_out[e, i] = S.q[e, i]
                qd_out[e, i] = S.qd[e, i]

    @ti.func
    def _clear_env(self, S, e):
        """Env e's contact state, outputs and blow-up flag cleared (a new state was set)."""
        z = ti.Vector([0.0, 0.0])
        for c in range(self.consts.n_contact_points):
            S.in_contact[e, c] = 0
            S.anchor.put(e, c, z)
            S.contact_force.put(e, c, z)
        for j in range(N_JOINTS):
            S.tau[e, j] = 0.0
            S.tau_abs_mean[e, j] = 0.0
            S.qdd_mean[e, j] = 0.0
            S.qdd_sq_mean[e, j] = 0.0
        for k in range(N_LEGS):
            S.foot_contact[e, k] = 0
            S.foot_contact_frac[e, k] = 0.0
        for c in range(2 * N_LEGS):
            S.seg_in[e, c] = 0
            S.seg_force.put(e, c, z)
        S.body_contact[e] = 0
        S.blowup[e] = 0

    @ti.kernel
    def set_state(self, sa: ti.types.ndarray(), ids: ti.types.ndarray(),
                  q: ti.types.ndarray(), qd: ti.types.ndarray()):
        S = ti.static([self.state.view(sa)])[0]
        ti.loop_config(serialize=True)
        for r in range(ids.shape[0]):
            e = ids[r]
            for i in range(N_Q):
                S.q[e, i] = q[r, i]
                S.qd[e, i] = qd[r, i]
            self._clear_env(S, e)

    @ti.kernel
    def reset_rows(self, sa: ti.types.ndarray(), ids: ti.types.ndarray(),
                   rows: ti.types.ndarray()):
        """Env ids[r] from row r of ``rows`` (_RESET's blocks: q, qd, targets, body force), its
        contact state cleared as by set_state."""
        S = ti.static([self.state.view(sa)])[0]
        ti.loop_config(serialize=True)
        for r in range(ids.shape[0]):
            e = ids[r]
            for i in range(N_Q):
                S.q[e, i] = rows[r, _RESET_Q + i]
                S.qd[e, i] = rows[r, _RESET_QD + i]
            self._clear_env(S, e)
            for j in range(N_JOINTS):
                S.target[e, j] = rows[r, _RESET_T + j]
            S.body_force.put(e, 0, ti.Vector([rows[r, _RESET_F], rows[r, _RESET_F + 1], rows[r, _RESET_F + 2]]))

    @ti.kernel
    def read_outputs(self, sa: ti.types.ndarray(), out: ti.types.ndarray()):
        """Every output of env e into row e of ``out`` (n_envs, _OUT.width), blocks of _OUT."""
        S = ti.static([self.state.view(sa)])[0]
        ti.loop_config(serialize=True)
        for e in range(sa.shape[0] // ti.static(self.state.width)):
            for i in ti.static(range(N_Q)):
                out[e, _OUT_Q + i] = S.q[e, i]
                out[e, _OUT_QD + i] = S.qd[e, i]
            for k in ti.static(range(N_LEGS)):
                out[e, _OUT_FEET + k] = ti.cast(S.foot_contact[e, k], float)
                out[e, _OUT_FEET_FRAC + k] = S.foot_contact_frac[e, k]
            for j in ti.static(range(N_JOINTS)):
                out[e, _OUT_TAU + j] = S.tau_abs_mean[e, j]
                out[e, _OUT_QDD + j] = S.qdd_mean[e, j]
                out[e, _OUT_QDD_SQ + j] = S.qdd_sq_mean[e, j]
            out[e, _OUT_BODY] = ti.cast(S.body_contact[e], float)
            out[e, _OUT_BLOWUP] = ti.cast(S.blowup[e], float)

    @ti.kernel
    def sdf(self, ta: ti.types.ndarray(), ids: ti.types.ndarray(), p: ti.types.ndarray(),
            d: ti.types.ndarray(), n: ti.types.ndarray()):
        T = ti.static([self.terrain.view(ta)])[0]
        ti.loop_config(serialize=True)
        for r, k in ti.ndrange(p.shape[0], p.shape[1]):
            dd, nn = T.sdf(ids[r], ti.Vector([p[r, k, 0], p[r, k, 1]]))
            d[r, k] = dd
            n[r, k, 0] = nn[0]
            n[r, k, 1] = nn[1]

    # ==================================================================
    # The step kernel: contact bookkeeping around the stages of taichi_quad.dynamics
    # ==================================================================
    @ti.func
    def _no_contact(self, S, e, c):
        """Point contact c of env e lets go: its flag and its stored force are cleared."""
        if S.in_contact[e, c]:
            S.in_contact[e, c] = 0
            S.contact_force.put(e, c, ti.Vector([0.0, 0.0]))

    @ti.func
    def _seg_release(self, S, e, slot):
        """Segment slot ``slot`` of env e lets go (as :meth:`_no_contact`)."""
        if S.seg_in[e, slot]:
            S.seg_in[e, slot] = 0
            S.seg_force.put(e, slot, ti.Vector([0.0, 0.0]))

    @ti.func
    def _contact(self, S, T, e, c, p, v, mu, hbound):
        """Penalty contact at point p (velocity v) of contact slot c; returns (force, touching,
        and for the implicit integrator the normal n, the penetration d and whether Coulomb's
        cap holds the friction).  ``hbound`` bounds the terrain's height near the robot: points
        above it skip the SDF."""
        F = ti.Vector([0.0, 0.0])
        n = ti.Vector([0.0, 1.0])
        d = 0.0
        sliding = 0
        touching = 0
        if p[1] >= hbound:
            self._no_contact(S, e, c)
        else:
            d, n = T.sdf(e, p)
            if d < 0.0:
                touching = 1
                F, a, sliding = dyn.contact_law(self.consts, p, v, d, n, S.anchor[e, c], S.in_contact[e, c], mu)
                S.anchor.put(e, c, a)
                S.in_contact[e, c] = 1
                S.contact_force.put(e, c, F)
            else:
                self._no_contact(S, e, c)
        return F, touching, n, d, sliding

    @ti.func
    def _forces(self, S, T, e, q, qd, tau, K, cs, c_lo, c_hi):
        """Generalised forces: Qb (3), Qj (8) in total, plus the external force (2) and torque
        about the body's centre of mass, lower-leg contact flags (4) and body contact.  Updates
        the contact anchors and flags of env e.  With implicit contacts, also the contacts'
        linearised terms G (blocks dA, dB, dD) and R (Rb, Rj) of
        :func:`dynamics.implicit_contact_blocks` (zeros, unused, otherwise).  (The
        differentiable path sums the same terms in the same order from stored contact forces:
        ``DiffSimulator._k_forces``.)"""
        P = self.consts
        Qb, Fext, Text = dyn.base_forces(P, S.body_force[e], P.total_mass)
        Qj = ti.Vector.zero(float, N_JOINTS)
        feet = ti.Vector.zero(ti.i32, N_LEGS)
        hbound = T.height_bound(e, q[0])
        dA = ti.Matrix.zero(float, 3, 3)
        dB = ti.Matrix.zero(float, 3, N_JOINTS)
        dD = ti.Matrix.zero(float, 2, N_JOINTS)
        Rb = ti.Vector.zero(float, 3)
        Rj = ti.Vector.zero(float, N_JOINTS)
        for k in ti.static(range(N_LEGS)):
            Qa = tau[2 * k]
            Qk = tau[2 * k + 1]
            dBk = ti.Matrix.zero(float, 3, 2)
            dDk = ti.Matrix.zero(float, 2, 2)
            Rk = ti.Vector.zero(float, 2)
            for link in ti.static(range(2)):
                dQb, dT, dQa, dQk = dyn.link_force(P, k, link, K, qd)
                Qb += dQb
                Text += dT
                Qa += dQa
                Qk += dQk
            # contacts: knee, shin, foot (a loop, not unrolled: unrolling the leg and body points
            # over constants doubled the kernel's compile time for ~3 % of speed)
            for j in range(P.n_leg_points):
                r0, r1, r2, p, v = dyn.leg_contact_point(P, k, self._leg_point(j), K, q, qd)
                F, touching, n, d, sliding = self._contact(S, T, e, k * P.n_leg_points + j, p, v, P.friction,
                                                           hbound)
                if touching:
                    dQb, dT, dQa, dQk = dyn.contact_wrench(F, r0, r1, r2)
                    Qb += dQb
                    Fext += F
                    Text += dT
                    Qa += dQa
                    Qk += dQk
                    if self._lower(j):
                        feet[k] = 1
                    if ti.static(P.implicit_contacts):
                        a, b, dd, rb, rk = dyn.implicit_contact_blocks(P, n, ti.Vector([n[1], -n[0]]), v, d,
                                                                       1 - sliding, r0, r1, r2)
                        dA += a
                        dBk += b
                        dDk += dd
                        Rb += rb
                        Rk += rk
            if ti.static(P.segment_contacts):
                for link in ti.static(range(2)):
                    F, r0, r1, r2, touching, n, u, v, d, sliding = self._segment_contact(S, T, e, k, link, K, q, qd,
                                                                                         hbound, c_lo, c_hi)
                    if touching:
                        dQb, dT, dQa, dQk = dyn.contact_wrench(F, r0, r1, r2)
                        Qb += dQb
                        Fext += F
                        Text += dT
                        Qa += dQa
                        Qk += dQk
                        if link == 1:
                            feet[k] = 1
                        if ti.static(P.implicit_contacts):
                            a, b, dd, rb, rk = dyn.implicit_contact_blocks(P, n, u, v, d, 1 - sliding, r0, r1, r2)
                            dA += a
                            dBk += b
                            dDk += dd
                            Rb += rb
                            Rk += rk
            Qj[2 * k] = Qa
            Qj[2 * k + 1] = Qk
            if ti.static(P.implicit_contacts):
                for c in ti.static(range(2)):
                    for i in ti.static(range(3)):
                        dB[i, 2 * k + c] = dBk[i, c]
                    for i in ti.static(range(2)):
                        dD[i, 2 * k + c] = dDk[i, c]
                    Rj[2 * k + c] = Rk[c]
        body = 0
        low = dyn.body_low(P, q, cs)
        if low >= hbound + BODY_SKIP_MARGIN:
            # every body point is above the terrain's bound (by more than any round-off between
            # this bound and a point's own y): they all let go, as _contact would find
            for j in range(P.n_body_points):
                self._no_contact(S, e, N_LEGS * P.n_leg_points + j)
        else:
            for j in range(P.n_body_points):
                r0, p, v = dyn.body_contact_point(self._body_point(j), cs, q, qd)
                F, touching, n, d, sliding = self._contact(S, T, e, N_LEGS * P.n_leg_points + j, p, v,
                                                           P.body_friction, hbound)
                if touching:
                    dQb, dT, _dQa, _dQk = dyn.contact_wrench(F, r0, r0, r0)
                    Qb += dQb
                    Fext += F
                    Text += dT
                    body = 1
                    if ti.static(P.implicit_contacts):
                        a, _b, _dd, rb, _rk = dyn.implicit_contact_blocks(P, n, ti.Vector([n[1], -n[0]]), v, d,
                                                                          1 - sliding, r0, r0, r0)
                        dA += a
                        Rb += rb
        if ti.static(P.body_outline):
            if body == 0 and low < hbound:  # nested: Taichi's `and` does not short-circuit
                if self._outline_touches(T, e, q, cs, c_lo, c_hi):
                    body = 1
        return Qb, Qj, Fext, Text, feet, body, (dA, dB, dD, Rb, Rj)

    @ti.func
    def _segment_contact(self, S, T, e, k: ti.template(), link: ti.template(), K, q, qd, hbound, c_lo, c_hi):
        """Leg k's link (0 upper, 1 lower) as a capsule against the terrain's corners: returns
        (force, r0, r1, r2 offsets of the touching point, touching, and for the implicit
        integrator the normal, the leg's direction, the point's velocity, the penetration and
        whether Coulomb's cap holds the friction).  A new contact takes the nearest corner within
        the radius and keeps it until it lets go."""
        P = self.consts
        slot = ti.static(2 * k + link)
        L = ti.static(P.upper_length if link == 0 else P.lower_length)
        rh, u1, u2 = dyn.leg_frame(k, K)
        X = ti.Vector([q[0], q[1]])
        a = X + rh
        u = u1
        if ti.static(link == 1):
            a = X + rh + P.upper_length * u1
            u = u2
        F = ti.Vector([0.0, 0.0])
        r0 = ti.Vector([0.0, 0.0])
        r1 = ti.Vector([0.0, 0.0])
        r2 = ti.Vector([0.0, 0.0])
        n = ti.Vector([0.0, 1.0])
        v = ti.Vector([0.0, 0.0])
        d = 0.0
        sliding = 0
        touching = 0
        low = ti.min(a[1], a[1] + L * u[1]) - P.segment_radius
        if low >= hbound:
            self._seg_release(S, e, slot)
        else:
            ci = -1
            side = 1.0
            if S.seg_in[e, slot]:
                ci = S.seg_corner[e, slot]
                side = S.seg_side[e, slot]
            else:
                ci, side = dyn.nearest_corner(P, T, e, a, u, L, c_lo, c_hi)
            if ci < 0:
                self._seg_release(S, e, slot)
            else:
                s_c, off, cr = dyn.segment_corner(a, u, L, T.corners[e, ci])
                d, n = dyn.segment_contact_geometry(P, u, s_c, off, cr, side, L)
                if d < 0.0:
                    lp = ti.Vector([ti.cast(link, float), s_c])
                    r0, r1, r2, _p, v = dyn.leg_contact_point(P, k, lp, K, q, qd)
                    s_anchor = ti.select(S.seg_in[e, slot] != 0, S.seg_anchor[e, slot], s_c)
                    F, sa, sliding = dyn.segment_contact_law(P, u, v, d, n, s_c, s_anchor, P.friction)
                    touching = 1
                    S.seg_in[e, slot] = 1
                    S.seg_corner[e, slot] = ci
                    S.seg_side[e, slot] = side
                    S.seg_anchor[e, slot] = sa
                    S.seg_force.put(e, slot, F)
                else:
                    self._seg_release(S, e, slot)
        return F, r0, r1, r2, touching, n, u, v, d, sliding

    @ti.func
    def _corner_window(self, T, e, x, n_ticks):
        """[lo, hi): the indices of env e's corners (sorted by x) within the legs' reach of a
        body at x, widened by how far the body can travel in ``n_ticks`` PD ticks at 100 m/s."""
        P = self.consts
        # the legs reach further than the body's corners (the outline test scans this window too)
        reach = ti.static(max(abs(P.hips[0][0]) + P.upper_length + P.lower_length + P.segment_radius,
                              (P.body_half[0] ** 2 + P.body_half[1] ** 2) ** 0.5) + 0.5)
        span = reach + 100.0 * P.pd_dt * n_ticks
        n = T.n_corners[e]
        lo = n
        hi = 0
        for c in range(n):
            cx = T.corners[e, c][0]
            if cx >= x - span and lo == n:
                lo = c
            if cx <= x + span:
                hi = c + 1
        return lo, ti.max(hi, lo)

    @ti.func
    def _outline_touches(self, T, e, q, cs, c_lo, c_hi):
        """Whether a terrain vertex (a corner among ``[c_lo, c_hi)``, the call's window, or a
        heightfield sample) lies inside the body's rectangle: the body contact its contact
        points can miss.  The caller has checked that the body reaches below the terrain's height bound."""
        P = self.consts
        hx = ti.static(P.body_half[0])
        hy = ti.static(P.body_half[1])
        hit = 0
        X = ti.Vector([q[0], q[1]])
        reach = ti.abs(cs[0]) * hx + ti.abs(cs[1]) * hy
        for c in range(c_lo, c_hi):
            w = T.corners[e, c]
            if ti.abs(w[0] - X[0]) <= reach:
                if dyn.point_in_body(P, cs, X, w):
                    hit = 1
        x0 = T.x0[e]
        dx = T.dx[e]
        i0 = ti.max(ti.cast(ti.floor((X[0] - reach - x0) / dx), ti.i32), 0)
        i1 = ti.min(ti.cast(ti.ceil((X[0] + reach - x0) / dx), ti.i32), T.n_samples - 1)
        for i in range(i0, i1 + 1):
            w = ti.Vector([x0 + i * dx, T.h[e, i]])
            if dyn.point_in_body(P, cs, X, w):
                # a heightfield sample inside a gap is not solid
                d, _n = T.sdf(e, w)
                if d <= 1e-6:
                    hit = 1
        return hit

    @ti.func
    def _substep(self, S, T, e, q, qd, tau, K, cs, A, B, D, c_lo, c_hi):
        """One semi-implicit Euler substep (with implicit contacts where the config asks).  K,
        cs, A, B, D are the kinematics and mass blocks at q; the same quantities at the new q
        are returned for the next substep."""
        P = self.consts
        Qb, Qj, Fext, Text, feet, body, G = self._forces(S, T, e, q, qd, tau, K, cs, c_lo, c_hi)
        vel = qd
        pb = ti.Vector.zero(float, 3)
        if ti.static(P.implicit_contacts):
            dA, dB, dD, Rb, Rj = G
            vel, pb, Sinv, Dinv = dyn.implicit_velocity(P, qd, A, B, D, Qb, Qj, dA, dB, dD, Rb, Rj)
            vel = self._limits(e, q, vel, B + dB, Sinv, Dinv)
            dF, dT = dyn.implicit_external(P, qd, vel, dA, dB, Rb)
            Fext += dF
            Text += dT
        else:
            vel, pb, Sinv, Dinv = dyn.free_velocity(P, qd, A, B, D, Qb, Qj)
            vel = self._limits(e, q, vel, B, Sinv, Dinv)
        q_new, qd_new, K1, cs1, A1, B1, D1 = dyn.project(P, q, qd, vel, pb, Fext, Text, P.total_mass, P.body_inertia)
        return q_new, qd_new, feet, body, K1, cs1, A1, B1, D1

    @ti.func
    def _limits(self, e, q, vel, B, Sinv, Dinv):
        """The joint-limit stage of a substep (env ``e``): the free velocity with the limits'
        impulses applied (:func:`dynamics.limit_velocity`); a subclass may replace it (the
        physics ablation bench does)."""
        return dyn.limit_velocity(self.consts, q, vel, B, Sinv, Dinv)

    @ti.kernel
    def advance(self, sa: ti.types.ndarray(), ta: ti.types.ndarray(),
                n_ticks: ti.i32) -> ti.i32:
        """Advance all envs by n_ticks PD ticks; returns the number of new blow-ups."""
        P = self.consts
        S, T = ti.static(self._views(sa, ta))
        n_bad = 0
        ti.loop_config(serialize=self.serial, block_dim=self.block_dim)
        for e in range(sa.shape[0] // ti.static(self.state.width)):
            if S.blowup[e] == 0:
                q = ti.Vector([S.q[e, i] for i in ti.static(range(N_Q))])
                qd = ti.Vector([S.qd[e, i] for i in ti.static(range(N_Q))])
                q0 = q
                qd0 = qd
                K, cs = dyn.kinematics(P, q)
                A, B, D = dyn.mass_blocks(P, K, P.total_mass, P.body_inertia)
                tau = ti.Vector.zero(float, N_JOINTS)
                tau_abs = ti.Vector.zero(float, N_JOINTS)
                qdd_sq = ti.Vector.zero(float, N_JOINTS)
                feet = ti.Vector.zero(ti.i32, N_LEGS)
                feet_sum = ti.Vector.zero(float, N_LEGS)
                body = 0
                bad = 0
                # the corners within the robot's reach for this call (it moves < 1 m per tick
                # at any speed the runaway check allows per call of a few ticks: margin below)
                c_lo, c_hi = self._corner_window(T, e, q[0], n_ticks)
                for _t in range(n_ticks):
                    if bad == 0:
                        for j in ti.static(range(N_JOINTS)):
                            tau[j] = dyn.pd_torque(P, j, S.target[e, j], q, qd, P.kp[j], P.kd[j])
                            tau_abs[j] += ti.abs(tau[j])
                        for _s in range(P.substeps):
                            q_new, qd_new, f, b, K1, cs1, A1, B1, D1 = self._substep(S, T, e, q, qd, tau, K, cs,
                                                                                     A, B, D, c_lo, c_hi)
                            for j in ti.static(range(N_JOINTS)):
                                a = (qd_new[3 + j] - qd[3 + j]) / P.dt
                                qdd_sq[j] += a * a
                            q = q_new
                            qd = qd_new
                            K = K1
                            cs = cs1
                            A = A1
                            B = B1
                            D = D1
                            feet = f
                            feet_sum += ti.cast(f, float)
                            body = body | b
                        for i in ti.static(range(N_Q)):
                            # NaN fails every comparison, so this also catches NaN
                            if not (ti.abs(qd[i]) < RUNAWAY_SPEED):
                                bad = 1
                        if not (ti.abs(q[0]) < RUNAWAY_POS and ti.abs(q[1]) < RUNAWAY_POS):
                            bad = 1
                if bad:
                    q = q0
                    qd = qd0
                    S.blowup[e] = 1
                    n_bad += 1
                for i in ti.static(range(N_Q)):
                    S.q[e, i] = q[i]
                    S.qd[e, i] = qd[i]
                Tt = n_ticks * P.pd_dt
                ns = n_ticks * P.substeps
                for j in ti.static(range(N_JOINTS)):
                    S.tau[e, j] = tau[j]
                    S.tau_abs_mean[e, j] = tau_abs[j] / n_ticks
                    S.qdd_mean[e, j] = (qd[3 + j] - qd0[3 + j]) / Tt
                    S.qdd_sq_mean[e, j] = qdd_sq[j] / ns
                for k in ti.static(range(N_LEGS)):
                    S.foot_contact[e, k] = feet[k]
                    S.foot_contact_frac[e, k] = feet_sum[k] / ns
                S.body_contact[e] = body
        return n_bad

    # ==================================================================
    # LiDAR kernels (the ray march is taichi_quad.lidar.cast)
    # ==================================================================
    @ti.func
    def _cast(self, S, T, e, r):
        return lidar_mod.cast(self.lidar_consts, T, e, S.q[e, 0], S.q[e, 1], S.q[e, 2],
                              ti.Vector(self.ray_angles)[r])

    @ti.kernel
    def lidar(self, sa: ti.types.ndarray(), ta: ti.types.ndarray(), out: ti.types.ndarray()):
        """Every env's scan into ``out`` (n_envs, n_rays)."""
        S = ti.static([self.state.view(sa)])[0]
        T = ti.static([self.terrain.view(ta)])[0]
        ti.loop_config(serialize=self.serial, block_dim=self.block_dim)
        for e, r in ti.ndrange(sa.shape[0] // ti.static(self.state.width), self.n_rays):
            out[e, r] = self._cast(S, T, e, r)

    @ti.kernel
    def lidar_ids(self, sa: ti.types.ndarray(), ta: ti.types.ndarray(),
                  ids: ti.types.ndarray(), out: ti.types.ndarray()):
        """The scans of envs ids[i] into row i of ``out`` (one launch)."""
        S = ti.static([self.state.view(sa)])[0]
        T = ti.static([self.terrain.view(ta)])[0]
        ti.loop_config(serialize=True)
        for i in range(ids.shape[0]):
            for r in range(self.n_rays):
                out[i, r] = self._cast(S, T, ids[i], r)


class Simulator:
    """``n_envs`` quadrupeds stepped in parallel.

    Parameters
    ----------
    n_envs: number of independent envs.
    config: :class:`ModelConfig` (robot, joints, contact, time step).
    lidar: :class:`LidarConfig`.
    terrain_samples, max_boxes, max_gaps: terrain capacity per env (defaults fit the
        paper's course from :func:`generate_courses`).
    terrain: initial terrain: a :class:`Terrain` (copied to all envs), a
        :class:`TerrainBatch` with ``n_envs`` rows, or ``None`` for flat ground at y = 0.
    serial: run the env loop on one thread (default: only for n_envs <= 8, where a parallel
        launch's dispatch cost exceeds the work).

    ``ti.init`` must have been called (see :func:`taichi_quad.init`); the float precision
    is Taichi's ``default_fp``.

    The state lives in one flat packed ndarray (``state``, the blocks of ``layout``, from
    :func:`state_layout`) and the terrain in another (``terrain``, a :class:`TerrainField`);
    the kernels (:class:`StepKernels`) take them as arguments, so one compiled kernel set
    serves simulators of every size.  ``leg_points`` (segment, distance) and ``body_points``
    (body frame) are the contact-point tables.
    """

    kernels_class = StepKernels  # a subclass may give its own (with a stage replaced)

    def __init__(self, n_envs: int, config: Optional[ModelConfig] = None, lidar: Optional[LidarConfig] = None,
                 terrain_samples: Optional[int] = None, max_boxes: int = 8, max_gaps: int = 8,
                 terrain: Union[None, Terrain, TerrainBatch] = None, serial: Optional[bool] = None):
        if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs: must be an integer >= 1, got {n_envs!r}")
        self.n_envs = int(n_envs)
        self.serial = bool(self.n_envs <= 8 if serial is None else serial)
        # Taichi's CPU range-for hands out big chunks by default (one thread did all the work
        # at 512 envs); small chunks balance the envs over the threads
        self.block_dim = 8
        self.np_float = np.float64 if ti.lang.impl.get_runtime().default_fp == ti.f64 else np.float32
        self.config = config if config is not None else ModelConfig()
        self.model = Model.from_config(self.config)
        self.lidar_config = lidar if lidar is not None else LidarConfig()
        self.consts = dyn.Constants.from_model(self.model)  # compile-time constants of the stages
        self.lidar_consts = lidar_mod.LidarConstants.from_config(self.lidar_config)
        cfg, m = self.config, self.model
        N = self.n_envs
        self.n_rays = self.lidar_config.n_rays

        # ---- static tables (compile-time constants of the kernels) ----
        f = self.np_float
        self.leg_points = tuple(tuple(float(f(v)) for v in row) for row in m.leg_points)
        self.body_points = tuple(tuple(float(f(v)) for v in row) for row in m.body_points)
        lower = tuple(int(v) for v in m.lower_point_mask)
        angles = tuple(float(f(v)) for v in self.lidar_config.angles_rad)

        # ---- state (n_envs, ...) ----
        self.layout = state_layout(m.n_contact_points)
        self.state = self.layout.allocate(N, ti.lang.impl.get_runtime().default_fp)

        ns = terrain_samples if terrain_samples is not None else CourseConfig().n_samples
        # every contact point lies within this x-distance of the body centre
        reach = max(cfg.body_length / 2, abs(cfg.hip_x) + cfg.upper_length + cfg.lower_length) + 0.5
        self.terrain = TerrainField(N, ns, max_boxes, max_gaps, bound_halfwidth=reach)
        self.kernels = self.kernels_class.shared(self.consts, self.lidar_consts, self.terrain.spec, self.leg_points,
                                                 lower, self.body_points, angles, self.serial, self.block_dim)
        self._all = np.arange(N, dtype=np.int32)
        if terrain is None:
            terrain = Terrain.flat(0.0)
        self.set_terrain(terrain)
        self.blowup_count = 0  # blow-ups seen by step()/tick() since construction
        self._scan = None

    # ==================================================================
    # Public API
    # ==================================================================
    def _ids(self, env_ids) -> np.ndarray:
        return _checks.env_ids(env_ids, self.n_envs)

    def _rows(self, name, arr, n_rows, width) -> np.ndarray:
        return _checks.rows(name, arr, n_rows, width, self.np_float)

    def set_state(self, q, qd=None, env_ids=None) -> None:
        """Set ``q`` (n, 11) and ``qd`` (n, 11, zeros if None) of the envs ``env_ids`` (all if
        None).  Contact anchors, flags, outputs and the blow-up flag of those envs are cleared.
        Joint angles outside the joint limits (when enforced) raise ``ValueError``."""
        ids = self._ids(env_ids)
        q, qd = self._checked_state(len(ids), q, qd)
        if len(ids):
            self.kernels.set_state(self.state, ids, q, qd)

    def _checked_state(self, n, q, qd):
        """(q, qd) as (n, 11) arrays of the simulator's float type (qd zeros if None); a
        ``ValueError`` if a joint angle lies outside its limits (when enforced)."""
        q = self._rows("q", q, n, N_Q)
        qd = np.zeros_like(q) if qd is None else self._rows("qd", qd, n, N_Q)
        cfg = self.config
        if cfg.joint_limits:
            lo = np.array(cfg.joint_lower) - 1e-6
            hi = np.array(cfg.joint_upper) + 1e-6
            bad = (q[:, 3:] < lo) | (q[:, 3:] > hi)
            if bad.any():
                r, j = np.argwhere(bad)[0]
                raise ValueError(
                    f"q: joint {j} of row {r} is {q[r, 3 + j]:.4f} rad, outside its limits "
                    f"[{cfg.joint_lower[j]}, {cfg.joint_upper[j]}]"
                )
        return q, qd

    def get_state(self, env_ids=None):
        """NumPy copies ``(q, qd)``, each (n, 11)."""
        q = np.empty((self.n_envs, N_Q), self.np_float)
        qd = np.empty((self.n_envs, N_Q), self.np_float)
        self.kernels.state_into(self.state, q, qd)
        if env_ids is None:
            return q, qd
        ids = self._ids(env_ids)
        return q[ids], qd[ids]

    def state_into(self, q_out, qd_out) -> None:
        """Write q and qd of all envs into arrays of shape (n_envs, 11) (NumPy or torch)."""
        self.kernels.state_into(self.state, q_out, qd_out)

    def set_targets(self, targets, env_ids=None) -> None:
        """Joint position targets in radians, (n, 8) in the order hip0, knee0, ..., knee3."""
        ids = self._ids(env_ids)
        t = self._rows("targets", targets, len(ids), N_JOINTS)
        if len(ids):
            self._write("target", ids, t)

    def set_body_force(self, force, env_ids=None) -> None:
        """An external force on the body's centre of mass, (n, 3): Fx, Fy in N and a torque in
        Nm, applied at every substep until changed."""
        ids = self._ids(env_ids)
        f = self._rows("force", force, len(ids), 3)
        if len(ids):
            self._write("body_force", ids, f)

    def reset_envs(self, env_ids, q, qd=None, targets=None, body_force=None) -> None:
        """:meth:`set_state` plus, in the same launch, new joint targets (n, 8) and body forces
        (n, 3) for the envs ``env_ids`` (each None: targets = q's joint angles, force = 0)."""
        ids = self._ids(env_ids)
        q, qd = self._checked_state(len(ids), q, qd)
        rows = np.empty((len(ids), _RESET.width), self.np_float)
        c = _RESET.columns
        rows[:, c("q")] = q
        rows[:, c("qd")] = qd
        rows[:, c("targets")] = q[:, 3:] if targets is None else self._rows("targets", targets, len(ids), N_JOINTS)
        rows[:, c("force")] = 0.0 if body_force is None else self._rows("body_force", body_force, len(ids), 3)
        if len(ids):
            self.kernels.reset_rows(self.state, ids, rows)  # set_state's clearing and the controls, one launch

    def read_outputs(self) -> dict:
        """All per-env results of the last call in one launch (NumPy arrays): ``q``, ``qd``
        (n, 11), ``foot_contacts`` (n, 4) bool, ``body_contacts`` (n,) bool, ``blowup`` (n,) bool,
        ``mean_abs_torques``, ``joint_accelerations``, ``joint_acceleration_sq`` (n, 8),
        ``foot_contact_fraction`` (n, 4): the fraction of the call's substeps each lower leg touched.
        (The kernel fills one packed array, of which these are views: each ndarray argument of a
        launch costs about as much as the launch itself, docs/throughput.md.)"""
        packed = np.empty((self.n_envs, _OUT.width), self.np_float)
        self.kernels.read_outputs(self.state, packed)
        out = {k: packed[:, _OUT.columns(k)] for k in _OUT.blocks}
        for k in ("body_contacts", "blowup"):
            out[k] = out[k][:, 0]
        for k in ("foot_contacts", "body_contacts", "blowup"):
            out[k] = out[k] != 0
        return out

    def set_terrain(self, terrain: Union[Terrain, TerrainBatch], env_ids=None) -> None:
        """Give envs a new terrain: a :class:`Terrain` (copied to each) or a
        :class:`TerrainBatch` with one row per env id."""
        ids = self._ids(env_ids)
        if isinstance(terrain, Terrain):
            terrain = TerrainBatch.stack([terrain] * len(ids))
        if not isinstance(terrain, TerrainBatch):
            raise ValueError(f"terrain: expected a Terrain or TerrainBatch, got {type(terrain).__name__}")
        if len(ids):
            self.terrain.write(ids, terrain)

    def random_courses(self, source: Union[np.random.Generator, CoursePool], course: Optional[CourseConfig] = None,
                       env_ids=None) -> TerrainBatch:
        """Install fresh random courses for ``env_ids`` (all if None) and return them.
        ``source``: a NumPy Generator (courses generated now, with ``course``) or a
        :class:`CoursePool` (pre-generated fresh courses, cheaper for frequent small resets)."""
        ids = self._ids(env_ids)
        if isinstance(source, CoursePool):
            return self.terrain.write_from_pool(ids, source) if len(ids) else source.take(0)
        else:
            batch = generate_courses(len(ids), source, course if course is not None else CourseConfig())
        self.set_terrain(batch, ids)
        return batch

    def sync(self) -> None:
        """Wait for all launched kernels to finish (for timing)."""
        ti.sync()

    def step(self, targets=None, n_ticks: Optional[int] = None) -> None:
        """Advance every env by ``n_ticks`` PD ticks (default: one policy step,
        ``config.ticks_per_step``), optionally setting new joint targets first.

        Envs flagged in :attr:`blowup_flags` are frozen until :meth:`set_state` resets them."""
        if targets is not None:
            self.set_targets(targets)
        n = self.config.ticks_per_step if n_ticks is None else int(n_ticks)
        if n < 1:
            raise ValueError(f"n_ticks: must be >= 1, got {n_ticks}")
        self.blowup_count += int(self.kernels.advance(self.state, self.terrain.data, n))

    def tick(self, targets=None) -> None:
        """One PD tick of ``pd_dt`` (10 ms by default)."""
        self.step(targets, n_ticks=1)

    def lidar(self, env_ids=None) -> np.ndarray:
        """Cast the rays; distances / max_range in [0, 1], shape (n_envs, n_rays), or
        (len(env_ids), n_rays) for the selected envs only."""
        if env_ids is None:
            out = np.empty((self.n_envs, self.n_rays), self.np_float)
            self.lidar_into(out)
            return out
        ids = self._ids(env_ids)
        out = np.empty((len(ids), self.n_rays), self.np_float)
        if len(ids):
            self.kernels.lidar_ids(self.state, self.terrain.data, ids, out)
        return out

    def scan(self) -> None:
        """Cast the rays of every env into a device array, no copy back (for timing; see
        :meth:`lidar`)."""
        if self._scan is None:
            self._scan = ti.ndarray(ti.lang.impl.get_runtime().default_fp, (self.n_envs, self.n_rays))
        self.lidar_into(self._scan)

    def lidar_into(self, out) -> None:
        """Cast the rays and write (n_envs, n_rays) normalised distances into ``out``."""
        self.kernels.lidar(self.state, self.terrain.data, out)

    def sdf(self, points, env_ids=None):
        """Terrain SDF of envs ``env_ids`` at ``points`` (n, k, 2): (distance (n, k), normal (n, k, 2))."""
        ids = self._ids(env_ids)
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 3 or p.shape[0] != len(ids) or p.shape[2] != 2:
            raise ValueError(f"points: expected shape ({len(ids)}, k, 2), got {p.shape}")
        d = np.zeros(p.shape[:2], dtype=self.np_float)
        n = np.zeros(p.shape, dtype=self.np_float)
        if len(ids):
            self.kernels.sdf(self.terrain.data, ids, np.ascontiguousarray(p, dtype=self.np_float), d, n)
        return d, n

    # ---- outputs (NumPy copies) ----
    @property
    def foot_contacts(self) -> np.ndarray:
        """(n_envs, 4) bool: a lower-leg contact point touches the terrain (last substep)."""
        return self._read("foot_contact").astype(bool)

    @property
    def body_contacts(self) -> np.ndarray:
        """(n_envs,) bool: a body point touched the terrain at any substep of the last call."""
        return self._read("body_contact").astype(bool)

    @property
    def torques(self) -> np.ndarray:
        """(n_envs, 8) joint torques (Nm) applied in the last PD tick."""
        return self._read("tau")

    @property
    def mean_abs_torques(self) -> np.ndarray:
        """(n_envs, 8) mean |torque| (Nm) over the PD ticks of the last call."""
        return self._read("tau_abs_mean")

    @property
    def joint_accelerations(self) -> np.ndarray:
        """(n_envs, 8) mean joint acceleration (rad/s^2) over the last call: delta qd / time."""
        return self._read("qdd_mean")

    @property
    def joint_acceleration_sq(self) -> np.ndarray:
        """(n_envs, 8) mean over the substeps of the last call of the squared joint
        acceleration (rad^2/s^4), with qdd = (qd_new - qd_old) / dt per substep."""
        return self._read("qdd_sq_mean")

    @property
    def segment_forces(self) -> np.ndarray:
        """(n_envs, 8, 2) world-frame forces (N) of the legs' segment contacts at the last
        substep, slot 2 k + link (link 0 upper, 1 lower leg of leg k)."""
        return self._read("seg_force")

    @property
    def contact_forces(self) -> np.ndarray:
        """(n_envs, n_contact_points, 2) world-frame contact forces (N) at the last substep;
        points are leg-major (leg 0: knee, shin, foot; ...) then the body points."""
        return self._read("contact_force")

    @property
    def blowup_flags(self) -> np.ndarray:
        """(n_envs,) bool: the env's state became non-finite or ran away; it is frozen at its
        last good state until set_state resets it."""
        return self._read("blowup").astype(bool)

    @property
    def targets(self) -> np.ndarray:
        """(n_envs, 8) the joint position targets (rad)."""
        return self._read("target")

    @property
    def body_forces(self) -> np.ndarray:
        """(n_envs, 3) the external force on the body (Fx, Fy in N, torque in Nm)."""
        return self._read("body_force")

    # ---- the packed state, host side ----
    def read_block(self, name: str) -> np.ndarray:
        """A NumPy copy of one block of the state (its names: ``layout.blocks``; e.g. ``q``
        (n_envs, 11), ``anchor`` (n_envs, n_contact_points, 2), ``blowup`` (n_envs,) int32):
        with :meth:`write_block`, what a checkpoint of the simulator keeps."""
        self.layout.block(name)  # a clear error for an unknown name
        return self._read(name)

    def write_block(self, name: str, values, env_ids=None) -> None:
        """Set one block of the state of the envs ``env_ids`` (all if None) from an array shaped
        as :meth:`read_block` gives it (rows of those envs).  No checks of the physics: a
        restore of what :meth:`read_block` read."""
        _start, count, width = self.layout.block(name)
        ids = self._ids(env_ids)
        v = np.asarray(values)
        if v.size != len(ids) * count * width:
            raise ValueError(f"{name}: expected {len(ids)} rows of {count * width} values, got shape {v.shape}")
        if len(ids):
            self._write(name, ids, v)

    def _read(self, name) -> np.ndarray:
        """A NumPy copy of state block ``name``: (n_envs,), (n_envs, count) or (n_envs, count,
        width); integer blocks as int32."""
        start, count, width = self.layout.blocks[name]
        out = np.empty((self.n_envs, count * width), self.np_float)
        self.kernels.read_rows(self.state, self.layout.width, start, self._all, out)
        return self.layout.shaped(name, out, start=0)

    def _write(self, name, ids, rows) -> None:
        """Rows (len(ids), count * width) into state block ``name`` of the envs ``ids``."""
        start, count, width = self.layout.blocks[name]
        vals = np.ascontiguousarray(np.asarray(rows, self.np_float).reshape(len(ids), count * width))
        self.kernels.write_rows(self.state, self.layout.width, start, np.ascontiguousarray(ids, dtype=np.int32), vals)
