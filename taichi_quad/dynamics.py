"""The physics stages of one substep, as pure ``@ti.func`` functions of explicit arguments.

Both simulators call these and nothing else for their equations:

* :class:`taichi_quad.sim.Simulator` fuses them into one kernel per call (all envs, all
  substeps, contact state kept in fields);
* :class:`taichi_quad.diff.DiffSimulator` calls them from small time-indexed stage kernels
  and differentiates them (Taichi autodiff or hand-written adjoints).

A new physics term goes here, once; the two simulators' glue (``StepKernels._forces`` and
``DiffSimulator._k_forces``) sum the same terms in the same order.

Every function takes ``P``, a :class:`Constants` (compile-time constants of the robot and the
integrator, named as in :class:`~taichi_quad.config.ModelConfig`), as a ``ti.template()``.
Per-env quantities that the differentiable path treats as parameters (total mass, body
inertia, friction, PD gains) are plain arguments.

The stages in the order a substep runs them::

    kinematics(P, q) -> K, cs             leg frames and (cos, sin) of pitch
    mass_blocks(P, K, mtot, Ib) -> A, B, D   the arrowhead mass matrix's blocks
    pd_torque(P, j, ...)                   PD torque of joint j (once per PD tick)
    base_forces, link_force, contact points, contact_law   generalised forces Q
    free_velocity(P, qd, A, B, D, Qb, Qj)  qd + dt M^-1 Q and the momentum
      (implicit contacts: implicit_contact_blocks per contact, implicit_velocity, implicit_external)
    limit_sweeps(P, q, vel, B, Sinv, Dinv) joint speed and position limits as impulses
    project(P, q, qd, vel, pb, Fext, Text, mtot, Ib)   positions, momentum-consistent base

Written so that Taichi's reverse-mode autodiff compiles them quickly: no local matrix is
mutated element by element or re-assigned (each is built once from scalar expressions held in
Python lists). Element stores into local matrices made the AD passes of Taichi 1.7 take
minutes (measured in ``docs/differentiable.md``).

Shapes (per env, inside a kernel): q, qd (11); K (6 x 4); A (3 x 3); B (3 x 8); D (2 x 8, leg
k's 2 x 2 block in columns 2k, 2k + 1); targets, torques (8).
"""
from dataclasses import dataclass
from typing import Tuple

import taichi as ti

from .config import N_JOINTS, N_LEGS, N_Q
from .model import SEG_UPPER, Model


@ti.data_oriented  # so that kernels can alias it (``P = self.consts``) and pass it as a template
@dataclass(frozen=True)
class Constants:
    """Compile-time constants of the stages, from a :class:`Model` (names as the config's;
    the inertias and hip points from the model)."""

    dt: float  # s, physics substep
    pd_dt: float  # s, PD tick
    substeps: int  # per PD tick
    upper_length: float
    lower_length: float
    upper_mass: float
    lower_mass: float
    total_mass: float
    body_inertia: float
    upper_inertia: float
    lower_inertia: float
    gravity: float
    hips: Tuple[Tuple[float, float], ...]  # (4, 2) body frame
    kp: Tuple[float, ...]
    kd: Tuple[float, ...]
    torque_limit: Tuple[float, ...]
    joint_lower: Tuple[float, ...]
    joint_upper: Tuple[float, ...]
    joint_speed_limit: Tuple[float, ...]
    joint_limits: bool
    speed_limits: bool
    fixed_base: bool
    contact_stiffness: float
    contact_damping: float
    friction_stiffness: float
    friction_damping: float
    friction: float
    body_friction: float
    n_leg_points: int
    n_body_points: int
    segment_contacts: bool
    segment_radius: float
    body_outline: bool
    body_half: Tuple[float, float]  # half length, half height
    implicit_contacts: bool = False  # ModelConfig.contact_integrator == "implicit"
    contact_theta: float = 1.0

    @classmethod
    def from_model(cls, model: Model) -> "Constants":
        cfg = model.config
        return cls(
            dt=cfg.dt, pd_dt=cfg.pd_dt, substeps=cfg.substeps, upper_length=cfg.upper_length,
            lower_length=cfg.lower_length, upper_mass=cfg.upper_mass, lower_mass=cfg.lower_mass,
            total_mass=cfg.total_mass, body_inertia=model.body_inertia, upper_inertia=model.upper_inertia,
            lower_inertia=model.lower_inertia, gravity=cfg.gravity,
            hips=tuple(tuple(float(v) for v in h) for h in model.hips), kp=tuple(cfg.kp), kd=tuple(cfg.kd),
            torque_limit=tuple(cfg.torque_limit), joint_lower=tuple(cfg.joint_lower),
            joint_upper=tuple(cfg.joint_upper), joint_speed_limit=tuple(cfg.joint_speed_limit),
            joint_limits=bool(cfg.joint_limits), speed_limits=bool(cfg.speed_limits), fixed_base=bool(cfg.fixed_base),
            contact_stiffness=cfg.contact_stiffness, contact_damping=cfg.contact_damping,
            friction_stiffness=cfg.friction_stiffness, friction_damping=cfg.friction_damping, friction=cfg.friction,
            body_friction=cfg.body_friction, n_leg_points=model.n_leg_points, n_body_points=model.n_body_points,
            segment_contacts=bool(cfg.segment_contacts), segment_radius=float(cfg.segment_radius),
            body_outline=bool(cfg.body_outline), body_half=(0.5 * cfg.body_length, 0.5 * cfg.body_height),
            implicit_contacts=cfg.contact_integrator == "implicit",
            contact_theta=float(cfg.contact_theta) if cfg.contact_integrator == "implicit" else 1.0,
        )

    @property
    def n_contact_points(self) -> int:
        return N_LEGS * self.n_leg_points + self.n_body_points


# ----------------------------------------------------------------------------- 2-D helpers
@ti.func
def perp(v):
    return ti.Vector([-v[1], v[0]])


@ti.func
def cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


@ti.func
def rotate(th, v):
    c = ti.cos(th)
    s = ti.sin(th)
    return ti.Vector([c * v[0] - s * v[1], s * v[0] + c * v[1]])


# ----------------------------------------------------------------------------- kinematics
@ti.func
def kinematics(P: ti.template(), q):
    """Kinematics at q: K (6x4), column k = [rh, u1, u2] of leg k (hip point relative to
    the body centre, unit vectors along the upper and lower leg), and (cos, sin) of pitch."""
    th = q[2]
    c = ti.cos(th)
    s = ti.sin(th)
    Kv = [0.0] * (6 * N_LEGS)  # Kv[6 k + i] = K[i, k]: scalar variables
    for k in ti.static(range(N_LEGS)):
        rh, u1, u2 = leg_kinematics(c, s, th, P.hips[k][0], P.hips[k][1], q[3 + 2 * k], q[4 + 2 * k])
        Kv[6 * k + 0] = rh[0]
        Kv[6 * k + 1] = rh[1]
        Kv[6 * k + 2] = u1[0]
        Kv[6 * k + 3] = u1[1]
        Kv[6 * k + 4] = u2[0]
        Kv[6 * k + 5] = u2[1]
    K = ti.Matrix([[Kv[6 * k + i] for k in ti.static(range(N_LEGS))] for i in ti.static(range(6))])
    return K, ti.Vector([c, s])


@ti.func
def leg_kinematics(c, s, th, hx, hy, q_hip, q_knee):
    """One leg's frame (rh, u1, u2) from the pitch (cos c, sin s, angle th), its hip point
    (hx, hy) in the body frame and its joint angles."""
    p1 = th + q_hip
    p2 = p1 + q_knee
    return (ti.Vector([c * hx - s * hy, s * hx + c * hy]), ti.Vector([ti.sin(p1), -ti.cos(p1)]),
            ti.Vector([ti.sin(p2), -ti.cos(p2)]))


@ti.func
def leg_frame(k: ti.template(), K):
    """(rh, u1, u2) of leg k: hip offset from the body centre, unit upper and lower leg."""
    return ti.Vector([K[0, k], K[1, k]]), ti.Vector([K[2, k], K[3, k]]), ti.Vector([K[4, k], K[5, k]])


@ti.func
def leg_point(P: ti.template(), seg, dist, u1, u2):
    """Offsets of the point ``dist`` metres down segment ``seg`` (0 upper, 1 lower) of a leg:
    r1 from the hip and r2 from the knee (zero on the upper leg)."""
    lower = seg != SEG_UPPER
    r2x = ti.select(lower, dist * u2[0], 0.0)
    r2y = ti.select(lower, dist * u2[1], 0.0)
    r1 = ti.Vector([ti.select(lower, P.upper_length * u1[0] + r2x, dist * u1[0]),
                    ti.select(lower, P.upper_length * u1[1] + r2y, dist * u1[1])])
    return r1, ti.Vector([r2x, r2y])


@ti.func
def leg_contact_point(P: ti.template(), k: ti.template(), lp, K, q, qd):
    """Contact point ``lp`` = (segment, distance) of leg k: offsets r0 (from the body
    centre), r1 (from the hip), r2 (from the knee), world position and velocity."""
    rh, u1, u2 = leg_frame(k, K)
    return leg_point_state(P, rh, u1, u2, lp, q, qd, qd[3 + 2 * k], qd[4 + 2 * k])


@ti.func
def leg_point_state(P: ti.template(), rh, u1, u2, lp, q, qd, w_hip, w_knee):
    """:func:`leg_contact_point` from the leg's frame and joint speeds."""
    r1, r2 = leg_point(P, int(lp[0]), lp[1], u1, u2)
    r0 = rh + r1
    v = ti.Vector([qd[0], qd[1]]) + qd[2] * perp(r0) + w_hip * perp(r1) + w_knee * perp(r2)
    return r0, r1, r2, ti.Vector([q[0], q[1]]) + r0, v


@ti.func
def body_contact_point(bp, cs, q, qd):
    """Body contact point ``bp`` (body frame): offset r0 from the centre, position, velocity."""
    r0 = ti.Vector([cs[0] * bp[0] - cs[1] * bp[1], cs[1] * bp[0] + cs[0] * bp[1]])
    v = ti.Vector([qd[0], qd[1]]) + qd[2] * perp(r0)
    return r0, ti.Vector([q[0], q[1]]) + r0, v


# ----------------------------------------------------------------------------- mass matrix
@ti.func
def mass_blocks(P: ti.template(), K, mtot, Ib):
    """Mass-matrix blocks: A (3x3 base), B (3x8 base-joint), D (2x8: leg k's 2x2 block in
    columns 2k, 2k+1).  ``mtot``: the robot's total mass, ``Ib``: the body's inertia (the
    forward kernel passes the constants, the differentiable path its parameters)."""
    a02 = 0.0
    a12 = 0.0
    a22 = Ib
    Bc = [0.0] * (3 * N_JOINTS)  # Bc[3 column + row]: scalar variables
    Dc = [0.0] * (2 * N_JOINTS)  # Dc[2 column + row]
    for k in ti.static(range(N_LEGS)):
        rh = ti.Vector([K[0, k], K[1, k]])
        u1 = ti.Vector([K[2, k], K[3, k]])
        u2 = ti.Vector([K[4, k], K[5, k]])
        for link in ti.static(range(2)):
            m = ti.static(P.upper_mass if link == 0 else P.lower_mass)
            I = ti.static(P.upper_inertia if link == 0 else P.lower_inertia)
            r1, r2 = leg_point(P, link, ti.static(0.5 * (P.upper_length if link == 0 else P.lower_length)), u1, u2)
            r0 = rh + r1
            c0 = perp(r0)
            c1 = perp(r1)
            a02 = a02 + m * c0[0]
            a12 = a12 + m * c0[1]
            a22 = a22 + (m * c0.dot(c0) + I)
            ca = ti.static(2 * k)
            Bc[3 * ca] = Bc[3 * ca] + m * c1[0]
            Bc[3 * ca + 1] = Bc[3 * ca + 1] + m * c1[1]
            Bc[3 * ca + 2] = Bc[3 * ca + 2] + (m * c0.dot(c1) + I)
            Dc[2 * ca] = Dc[2 * ca] + (m * c1.dot(c1) + I)
            if ti.static(link == 1):
                c2 = perp(r2)
                cb = ti.static(2 * k + 1)
                Bc[3 * cb] = Bc[3 * cb] + m * c2[0]
                Bc[3 * cb + 1] = Bc[3 * cb + 1] + m * c2[1]
                Bc[3 * cb + 2] = Bc[3 * cb + 2] + (m * c0.dot(c2) + I)
                Dc[2 * cb] = Dc[2 * cb] + (m * c1.dot(c2) + I)
                Dc[2 * ca + 1] = Dc[2 * ca + 1] + (m * c1.dot(c2) + I)
                Dc[2 * cb + 1] = Dc[2 * cb + 1] + (m * c2.dot(c2) + I)
    A = ti.Matrix([[mtot, 0.0, a02], [0.0, mtot, a12], [a02, a12, a22]])
    B = ti.Matrix([[Bc[3 * j + i] for j in ti.static(range(N_JOINTS))] for i in ti.static(range(3))])
    D = ti.Matrix([[Dc[2 * j + i] for j in ti.static(range(N_JOINTS))] for i in ti.static(range(2))])
    return A, B, D


# ----------------------------------------------------------------------------- forces
@ti.func
def pd_torque(P: ti.template(), j: ti.template(), target, q, qd, kp, kd):
    """PD torque of joint j, clipped to its torque limit."""
    u = kp * (target - q[3 + j]) - kd * qd[3 + j]
    return ti.min(ti.max(u, -P.torque_limit[j]), P.torque_limit[j])


@ti.func
def base_forces(P: ti.template(), bf, mtot):
    """Start of the force sums: (Qb, Fext, Text) from the external body force ``bf``
    (Fx, Fy, torque) and all of gravity's linear part (``mtot``: the total mass)."""
    Qb = ti.Vector([bf[0], bf[1] + mtot * P.gravity, bf[2]])
    Fext = ti.Vector([bf[0], bf[1] + mtot * P.gravity])
    return Qb, Fext, bf[2]


@ti.func
def link_force(P: ti.template(), k: ti.template(), link: ti.template(), K, qd):
    """Gravity's torques and the velocity-product (centripetal) forces of link ``link``
    (0 upper, 1 lower) of leg k: increments (dQb (3), dText, dQa, dQk) of the base forces,
    the external torque and the leg's two joint forces."""
    ja = ti.static(3 + 2 * k)
    rh, u1, u2 = leg_frame(k, K)
    w0 = qd[2]
    w1 = w0 + qd[ja]
    w2 = w1 + qd[ja + 1]
    m = ti.static(P.upper_mass if link == 0 else P.lower_mass)
    r1, r2 = leg_point(P, link, ti.static(0.5 * (P.upper_length if link == 0 else P.lower_length)), u1, u2)
    avp = -w0 * w0 * rh - w1 * w1 * (r1 - r2) - w2 * w2 * r2
    r0 = rh + r1
    Fi = -m * avp
    Fg = m * ti.Vector([0.0, P.gravity])
    F = Fi + Fg
    return ti.Vector([Fi[0], Fi[1], cross(r0, F)]), cross(r0, Fg), cross(r1, F), cross(r2, F)


@ti.func
def contact_wrench(F, r0, r1, r2):
    """What a contact force F at a point with offsets r0 (from the body centre), r1 (from
    the hip), r2 (from the knee) adds: (dQb (3), dText, dQa, dQk).  A body point uses dQb
    and dText only.  Point and segment contacts of ``StepKernels._forces`` both add through it."""
    t0 = cross(r0, F)
    return ti.Vector([F[0], F[1], t0]), t0, cross(r1, F), cross(r2, F)


@ti.func
def contact_law(P: ti.template(), p, v, d, n, a_prev, was, mu):
    """The penalty contact law at a point p (velocity v) at signed distance d < 0 with
    outward normal n: a normal spring-damper (force >= 0) and a tangential stick spring
    from the anchor (``a_prev`` when the point was already in contact, else p itself) capped
    by Coulomb's ``mu`` * f_n; sliding, the stick spring stretches no further than Coulomb
    allows.  Returns (force, new anchor, sliding: 1 where Coulomb's cap holds the friction)."""
    vn = v[0] * n[0] + v[1] * n[1]
    fn = ti.max(-P.contact_stiffness * d - P.contact_damping * vn, 0.0)
    tx = n[1]
    ty = -n[0]
    ax = ti.select(was != 0, a_prev[0], p[0])
    ay = ti.select(was != 0, a_prev[1], p[1])
    s0 = (p[0] - ax) * tx + (p[1] - ay) * ty
    ft0 = -P.friction_stiffness * s0 - P.friction_damping * (v[0] * tx + v[1] * ty)
    fmax = mu * fn
    ft = ti.min(ti.max(ft0, -fmax), fmax)
    s = ti.select(ft != ft0, -ft / P.friction_stiffness, s0)
    return (ti.Vector([fn * n[0] + ft * tx, fn * n[1] + ft * ty]), ti.Vector([p[0] - s * tx, p[1] - s * ty]),
            ti.select(ft != ft0, 1, 0))


@ti.func
def segment_corner(a, u, length, c):
    """Corner c against the segment from a along unit u of ``length``: (s, rel, cr): the
    clamped coordinate of the closest point, c minus that point, and cross(u, c - a) (> 0:
    the corner is on the segment's left)."""
    rel = c - a
    s = ti.min(ti.max(rel[0] * u[0] + rel[1] * u[1], 0.0), length)
    return s, rel - s * u, u[0] * rel[1] - u[1] * rel[0]


@ti.func
def nearest_corner(P: ti.template(), T: ti.template(), e, a, u, length, c_lo, c_hi):
    """The corner a leg segment (from a along unit u, ``length``) newly touches: among env e's
    terrain corners ``[c_lo, c_hi)`` (``T``, the terrain's kernel view) the nearest within the
    capsule's radius, and the side of the axis it lies on (+-1); (-1, 1.0) if none is."""
    ci = -1
    side = 1.0
    best = P.segment_radius
    mid_x = a[0] + 0.5 * length * u[0]
    half_x = 0.5 * length * ti.abs(u[0]) + P.segment_radius
    for c in range(c_lo, c_hi):
        w = T.corners[e, c]
        if ti.abs(w[0] - mid_x) <= half_x:
            _s, off, cr = segment_corner(a, u, length, w)
            dist = ti.sqrt(off[0] * off[0] + off[1] * off[1])
            if dist < best:
                best = dist
                ci = c
                side = ti.select(cr >= 0.0, 1.0, -1.0)
    return ci, side


@ti.func
def segment_contact_geometry(P: ti.template(), u, s, off, cr, side, length):
    """Penetration d (< 0: touching) and the terrain's outward normal n at a leg capsule of
    radius ``segment_radius`` touching a corner: on the segment's interior the distance is
    measured on the side the corner touched first (``side`` = +-1), so a corner pushed
    across the axis gives a deeper penetration, never a release; beyond an end, radially."""
    # branch-free (both sides, then a select): Taichi's reverse mode of a branch that
    # assigns a local gave wrong gradients; the radial distance's square root is guarded so
    # that the side not taken stays finite (exact wherever the radial side is taken)
    interior = (s > 0.0) & (s < length)
    dist = ti.sqrt(ti.max(off[0] * off[0] + off[1] * off[1], 1e-18))
    pu = perp(u)
    d = ti.select(interior, side * cr - P.segment_radius, dist - P.segment_radius)
    w = ti.max(dist, 1e-9)
    n = ti.Vector([ti.select(interior, -side * pu[0], -off[0] / w), ti.select(interior, -side * pu[1], -off[1] / w)])
    return d, n


@ti.func
def segment_contact_law(P: ti.template(), u, v, d, n, s, s_anchor, mu):
    """The penalty law of a segment contact: the normal spring-damper and a tangential stick
    spring along the leg from the material coordinate ``s_anchor`` that touched first to the
    one touching now (``s``), capped by Coulomb.  Returns (force on the leg, new anchor,
    sliding: 1 where Coulomb's cap holds the friction)."""
    vn = v[0] * n[0] + v[1] * n[1]
    fn = ti.max(-P.contact_stiffness * d - P.contact_damping * vn, 0.0)
    ft0 = -P.friction_stiffness * (s_anchor - s) - P.friction_damping * (v[0] * u[0] + v[1] * u[1])
    fmax = mu * fn
    ft = ti.min(ti.max(ft0, -fmax), fmax)
    sa = ti.select(ft != ft0, s - ft / P.friction_stiffness, s_anchor)
    return fn * n + ft * u, sa, ti.select(ft != ft0, 1, 0)


@ti.func
def body_low(P: ti.template(), q, cs):
    """The lowest y of the body's rectangle at q (pitch cosine and sine ``cs``): no body point
    lies below it."""
    return q[1] - ti.abs(cs[1]) * P.body_half[0] - ti.abs(cs[0]) * P.body_half[1]


@ti.func
def point_in_body(P: ti.template(), cs, X, w):
    """Whether world point w lies inside the body's rectangle (centre X, (cos, sin) cs)."""
    dx = w[0] - X[0]
    dy = w[1] - X[1]
    lx = cs[0] * dx + cs[1] * dy
    ly = -cs[1] * dx + cs[0] * dy
    return ti.abs(lx) < P.body_half[0] and ti.abs(ly) < P.body_half[1]


# ----------------------------------------------------------------------------- the solve
@ti.func
def leg_schur(k: ti.template(), B, D, Qj):
    """Leg k's part of the Schur complement: (B_k D_k^-1 B_k^T, B_k D_k^-1 Qj_k, D_k^-1)."""
    Dk = ti.Matrix([[D[0, 2 * k], D[0, 2 * k + 1]], [D[1, 2 * k], D[1, 2 * k + 1]]])
    Di = Dk.inverse()
    Bk = ti.Matrix([[B[i, 2 * k], B[i, 2 * k + 1]] for i in ti.static(range(3))])
    BD = Bk @ Di
    return BD @ Bk.transpose(), BD @ ti.Vector([Qj[2 * k], Qj[2 * k + 1]]), Di


@ti.func
def solve(P: ti.template(), A, B, D, Qb, Qj):
    """Exact solve of the arrowhead system [[A, B], [B^T, blockdiag(D_k)]] a = [Qb, Qj].
    Returns (a_base (3), a_joints (8), S^-1 (3x3), D^-1 (2x8, leg k's block in columns 2k, 2k+1))."""
    S0, r0, D0 = leg_schur(0, B, D, Qj)
    S1, r1, D1 = leg_schur(1, B, D, Qj)
    S2, r2, D2 = leg_schur(2, B, D, Qj)
    S3, r3, D3 = leg_schur(3, B, D, Qj)
    Dis = (D0, D1, D2, D3)
    S = A - S0 - S1 - S2 - S3
    r = Qb - r0 - r1 - r2 - r3
    ab = ti.Vector([0.0, 0.0, 0.0])
    Sinv = ti.Matrix.zero(float, 3, 3)
    if ti.static(not P.fixed_base):
        Sinv = S.inverse()
        ab = S.inverse() @ r
    aj = [0.0] * N_JOINTS
    for k in ti.static(range(N_LEGS)):
        rk0 = Qj[2 * k] - B[0, 2 * k] * ab[0] - B[1, 2 * k] * ab[1] - B[2, 2 * k] * ab[2]
        rk1 = Qj[2 * k + 1] - B[0, 2 * k + 1] * ab[0] - B[1, 2 * k + 1] * ab[1] - B[2, 2 * k + 1] * ab[2]
        aj[2 * k] = Dis[k][0, 0] * rk0 + Dis[k][0, 1] * rk1
        aj[2 * k + 1] = Dis[k][1, 0] * rk0 + Dis[k][1, 1] * rk1
    Dinv = ti.Matrix([[Dis[j // 2][i, j % 2] for j in ti.static(range(N_JOINTS))] for i in ti.static(range(2))])
    return ab, ti.Vector(aj), Sinv, Dinv


@ti.func
def joint_response(k: ti.template(), i: ti.template(), B, Sinv, Dinv):
    """Column 3 + 2k + i of M^-1: the velocity change of all 11 DoF per unit generalised
    impulse on joint (leg k, 0 = hip / 1 = knee), from the factors of :func:`solve`."""
    d0 = Dinv[0, 2 * k + i]
    d1 = Dinv[1, 2 * k + i]
    r = ti.Vector([-(B[m, 2 * k] * d0 + B[m, 2 * k + 1] * d1) for m in ti.static(range(3))])
    ab = Sinv @ r
    x = [ab[0], ab[1], ab[2]] + [0.0] * N_JOINTS
    for leg in ti.static(range(N_LEGS)):
        r0 = -(B[0, 2 * leg] * ab[0] + B[1, 2 * leg] * ab[1] + B[2, 2 * leg] * ab[2])
        r1 = -(B[0, 2 * leg + 1] * ab[0] + B[1, 2 * leg + 1] * ab[1] + B[2, 2 * leg + 1] * ab[2])
        if ti.static(leg == k):
            if ti.static(i == 0):
                r0 = r0 + 1.0
            else:
                r1 = r1 + 1.0
        x[3 + 2 * leg] = Dinv[0, 2 * leg] * r0 + Dinv[0, 2 * leg + 1] * r1
        x[4 + 2 * leg] = Dinv[1, 2 * leg] * r0 + Dinv[1, 2 * leg + 1] * r1
    return ti.Vector(x)


@ti.func
def momentum(qd, A, B):
    """The base rows of M qd: linear momentum (2) and angular momentum about the body centre."""
    vb = ti.Vector([qd[0], qd[1], qd[2]])
    vj = ti.Vector([qd[3 + j] for j in ti.static(range(N_JOINTS))])
    return A @ vb + B @ vj


@ti.func
def free_velocity(P: ti.template(), qd, A, B, D, Qb, Qj):
    """Velocity after an unconstrained Euler step, qd + dt M^-1 Q; also the momentum pb
    (linear (2), angular about the body centre) at qd and the solve's factors."""
    dt = P.dt
    vb = ti.Vector([qd[0], qd[1], qd[2]])
    vj = ti.Vector([qd[3 + j] for j in ti.static(range(N_JOINTS))])
    pb = momentum(qd, A, B)
    ab, aj, Sinv, Dinv = solve(P, A, B, D, Qb, Qj)
    vel = ti.Vector([vb[i] + dt * ab[i] for i in ti.static(range(3))] +
                    [vj[j] + dt * aj[j] for j in ti.static(range(N_JOINTS))])
    return vel, pb, Sinv, Dinv


# ----------------------------------------------------------------------------- implicit contacts
@ti.func
def jacobian_row(d, r0, r1, r2):
    """d^T J of a contact point with offsets r0 (from the body centre), r1 (from the hip), r2
    (from the knee), as :func:`contact_wrench` maps a force: the base part (3) and the leg's
    (hip, knee) part.  A body point uses the base part only."""
    return ti.Vector([d[0], d[1], cross(r0, d)]), ti.Vector([cross(r1, d), cross(r2, d)])


@ti.func
def implicit_contact_blocks(P: ti.template(), n, t, v, d, stick, r0, r1, r2):
    """A touching contact's spring-dampers, linearised for the implicit integrator
    (``ModelConfig.contact_integrator = "implicit"``).  The force is taken at the fraction
    theta (``contact_theta``) of the substep, F + theta (dF/dv (v+ - v) + dt dF/dx v+), along the
    normal n (while the normal force is compressive) and along the tangent t (while the contact
    also sticks: ``stick`` = 1), so the substep solves (M + G) dv = dt (Q + R) with
    G = theta sum J^T d (dt c + dt^2 k) d^T J and R = -theta dt sum J^T d k (d . v).  v: the
    point's velocity, d < 0 its penetration.  Returns this contact's part of G as blocks (base
    3 x 3, base-leg 3 x 2, leg 2 x 2) and of R (base 3, leg 2)."""
    dt = P.dt
    th = ti.static(P.contact_theta)
    vn = v[0] * n[0] + v[1] * n[1]
    vt = v[0] * t[0] + v[1] * t[1]
    on = -P.contact_stiffness * d - P.contact_damping * vn > 0.0
    st = on and stick != 0
    wn = ti.select(on, th * (dt * P.contact_damping + dt * dt * P.contact_stiffness), 0.0)
    wt = ti.select(st, th * (dt * P.friction_damping + dt * dt * P.friction_stiffness), 0.0)
    g = (ti.select(on, -th * dt * P.contact_stiffness * vn, 0.0) * n +
         ti.select(st, -th * dt * P.friction_stiffness * vt, 0.0) * t)
    bn, ln = jacobian_row(n, r0, r1, r2)
    bt, lt = jacobian_row(t, r0, r1, r2)
    gb, _gt, ga, gk = contact_wrench(g, r0, r1, r2)
    return (wn * bn.outer_product(bn) + wt * bt.outer_product(bt),
            wn * bn.outer_product(ln) + wt * bt.outer_product(lt),
            wn * ln.outer_product(ln) + wt * lt.outer_product(lt), gb, ti.Vector([ga, gk]))


@ti.func
def implicit_velocity(P: ti.template(), qd, A, B, D, Qb, Qj, dA, dB, dD, Rb, Rj):
    """:func:`free_velocity` of the implicit integrator: qd + dt (M + G)^-1 (Q + R), G in blocks
    (dA, dB, dD) and R (Rb, Rj) summed from :func:`implicit_contact_blocks`.  Also the momentum
    pb at qd (with M itself) and the factors of M + G, which the limit stage takes (a limit
    impulse then moves the robot as the stiffened contacts let it)."""
    vel, _pb, Sinv, Dinv = free_velocity(P, qd, A + dA, B + dB, D + dD, Qb + Rb, Qj + Rj)
    return vel, momentum(qd, A, B), Sinv, Dinv


@ti.func
def implicit_external(P: ti.template(), qd, vel, dA, dB, Rb):
    """The implicit part of the contacts' external force on the robot, for :func:`project`: the
    base rows of R - G (vel - qd) / dt (linear force (2), torque about the body centre), with
    vel the limited velocity (a limit impulse is internal: its base rows are zero)."""
    dvb = ti.Vector([vel[i] - qd[i] for i in ti.static(range(3))])
    dvj = ti.Vector([vel[3 + j] - qd[3 + j] for j in ti.static(range(N_JOINTS))])
    c = Rb - (dA @ dvb + dB @ dvj) / P.dt
    return ti.Vector([c[0], c[1]]), c[2]


# ----------------------------------------------------------------------------- joint limits
@ti.func
def velocity_bounds(P: ti.template(), q):
    """Allowed joint-speed interval (lo, hi) (8 each): the speed limit (paper Alg. 2) and
    the speed that lands the joint exactly on its position limit within one substep."""
    dt = P.dt
    vlo = [0.0] * N_JOINTS
    vhi = [0.0] * N_JOINTS
    for j in ti.static(range(N_JOINTS)):
        lo = -1.0e30
        hi = 1.0e30
        if ti.static(P.speed_limits):
            lo = -P.joint_speed_limit[j]
            hi = P.joint_speed_limit[j]
        if ti.static(P.joint_limits):
            hi = ti.min(hi, ti.max((P.joint_upper[j] - q[3 + j]) / dt, 0.0))
            lo = ti.max(lo, ti.min((P.joint_lower[j] - q[3 + j]) / dt, 0.0))
        vlo[j] = lo
        vhi[j] = hi
    return ti.Vector(vlo), ti.Vector(vhi)


@ti.func
def limit_sweeps(P: ti.template(), q, vel, B, Sinv, Dinv):
    """Joint speed and position limits applied to the velocity ``vel`` at q.  Violations
    are removed by impulses along the joint (internal: momentum is kept; inelastic: energy
    can only drop), two projected Gauss-Seidel sweeps, then an exact clamp of the remainder.
    Returns the limited velocity and a record for the adjoint (``DiffSimulator._b_limits``):
    the impulse of sweep s on joint j at index 8 s + j (16), the bound it hit there (-1 lower,
    1 upper, 0 none) and the bound the final clamp applied per joint (8)."""
    imp = ti.Vector.zero(float, 2 * N_JOINTS)
    side = ti.Vector.zero(ti.i32, 2 * N_JOINTS)
    clamp = ti.Vector.zero(ti.i32, N_JOINTS)
    if ti.static(P.speed_limits or P.joint_limits):
        vlo, vhi = velocity_bounds(P, q)
        # the second sweep reuses the response columns the first one computed (same values:
        # they depend on q only); a forward-only cache (no autodiff runs through this function)
        cols = ti.Matrix.zero(float, N_JOINTS, N_Q)
        have = ti.Vector.zero(ti.i32, N_JOINTS)
        active = 1
        for sweep in ti.static(range(2)):
            if active:
                active = 0
                for k in ti.static(range(N_LEGS)):
                    for i in ti.static(range(2)):
                        j = ti.static(2 * k + i)
                        cur = vel[3 + j]
                        tgt = ti.min(ti.max(cur, vlo[j]), vhi[j])
                        if tgt != cur:
                            x = ti.Vector.zero(float, N_Q)
                            if ti.static(sweep == 0):
                                x = joint_response(k, i, B, Sinv, Dinv)
                                for m in ti.static(range(N_Q)):
                                    cols[j, m] = x[m]
                                have[j] = 1
                            else:
                                if have[j]:
                                    x = ti.Vector([cols[j, m] for m in ti.static(range(N_Q))])
                                else:
                                    x = joint_response(k, i, B, Sinv, Dinv)
                            im = (tgt - cur) / x[3 + j]
                            vel += im * x
                            imp[sweep * N_JOINTS + j] = im
                            side[sweep * N_JOINTS + j] = 1 if tgt == vhi[j] else -1
                            active = 1
        for j in ti.static(range(N_JOINTS)):
            if vel[3 + j] > vhi[j]:
                clamp[j] = 1
            elif vel[3 + j] < vlo[j]:
                clamp[j] = -1
            vel[3 + j] = ti.min(ti.max(vel[3 + j], vlo[j]), vhi[j])
    return vel, imp, side, clamp


@ti.func
def limit_velocity(P: ti.template(), q, vel, B, Sinv, Dinv):
    """Joint speed and position limits applied to the velocity ``vel`` at q (see
    :func:`limit_sweeps`)."""
    vel_out, _imp, _side, _clamp = limit_sweeps(P, q, vel, B, Sinv, Dinv)
    return vel_out


# ----------------------------------------------------------------------------- integration
@ti.func
def project(P: ti.template(), q, qd, vel, pb, Fext, Text, mtot, Ib):
    """Integrate positions with ``vel`` and set the base velocity from the momentum pb
    advanced by the external impulses.  Returns q, qd and the kinematics and mass blocks at
    the new q."""
    dt = P.dt
    vb_new = ti.Vector([vel[0], vel[1], vel[2]])
    vj_new = ti.Vector([vel[3 + j] for j in ti.static(range(N_JOINTS))])
    qb = [q[0], q[1], q[2]]
    if ti.static(not P.fixed_base):
        for i in ti.static(range(3)):
            qb[i] = q[i] + dt * vb_new[i]
    q_new = ti.Vector(qb + [q[3 + j] + dt * vj_new[j] for j in ti.static(range(N_JOINTS))])
    K1, cs1 = kinematics(P, q_new)
    A1, B1, D1 = mass_blocks(P, K1, mtot, Ib)
    vbp = [0.0, 0.0, 0.0]
    if ti.static(not P.fixed_base):
        # base velocity from momentum advanced by the external impulses only
        Pm = ti.Vector([pb[0], pb[1]]) + dt * Fext
        L = pb[2] + dt * Text - dt * cross(ti.Vector([vb_new[0], vb_new[1]]), Pm)
        vb_proj = A1.inverse() @ (ti.Vector([Pm[0], Pm[1], L]) - B1 @ vj_new)
        for i in ti.static(range(3)):
            vbp[i] = vb_proj[i]
    qd_new = ti.Vector(vbp + [vj_new[j] for j in ti.static(range(N_JOINTS))])
    return q_new, qd_new, K1, cs1, A1, B1, D1

