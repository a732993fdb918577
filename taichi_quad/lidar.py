"""LiDAR: rays from a point on the body, sphere traced on the terrain SDF.

* :func:`cast`: one ray of one env, called by the simulator's LiDAR kernels: the ray march
  below, or with ``LidarConfig(method="exact")`` the analytic intersection :func:`cast_exact`;
* :func:`ray_origins`: the rays' origins and world angles in NumPy, for drawing and
  rendering.

A ray starts at ``LidarConfig.origin`` (body frame when ``body_frame``), at the fan angle plus
the body's pitch.  It first skips straight down to the terrain's local height bound (nothing
is hit above it), then marches by the SDF distance, at least ``min_step`` per step, for at
most ``max_steps`` steps.  A step longer than the SDF distance is taken only if the SDF at
its end proves (1-Lipschitz: d_start + d_end >= step) that no solid lies between, so no
feature, however thin, is stepped over; otherwise the ray steps by the distance alone.
After a step into the solid, regula falsi (Illinois) on the last interval finds the crossing
(exact on straight pieces).  The reading is distance / range in
[0, 1]; 1 means nothing was hit within ``max_range``.
"""
from dataclasses import dataclass
from typing import Tuple

import numpy as np
import taichi as ti

from .config import LidarConfig
from .dynamics import rotate

REFINE_ITERATIONS = 12  # regula-falsi iterations after a ray steps inside the terrain


@ti.data_oriented
@dataclass(frozen=True)
class LidarConstants:
    """Compile-time constants of the ray march, from a :class:`LidarConfig` (same names)."""

    origin: Tuple[float, float]
    body_frame: bool
    max_range: float
    max_steps: int
    tolerance: float
    min_step: float
    safe_steps: bool = True
    refine_iterations: int = REFINE_ITERATIONS
    method: str = "march"

    @classmethod
    def from_config(cls, lc: LidarConfig) -> "LidarConstants":
        return cls(origin=tuple(float(v) for v in lc.origin), body_frame=bool(lc.body_frame),
                   max_range=float(lc.max_range), max_steps=int(lc.max_steps), tolerance=float(lc.tolerance),
                   min_step=float(lc.min_step), safe_steps=bool(lc.safe_steps), method=str(lc.method))


@ti.func
def cast(L: ti.template(), terrain: ti.template(), e, x, y, th, ray_angle):
    """Distance / range along the ray at fan angle ``ray_angle`` of env e, whose body centre is
    at (x, y) with pitch th (1 = no hit).  ``terrain``: a :class:`~taichi_quad.terrain_field.TerrainView`.  The ray
    march, or with ``method="exact"`` :func:`cast_exact`."""
    res = 1.0
    if ti.static(L.method == "exact"):
        res = cast_exact(L, terrain, e, x, y, th, ray_angle)
    else:
        res = _march(L, terrain, e, x, y, th, ray_angle)
    return res


@ti.func
def _ray(L: ti.template(), x, y, th, ray_angle):
    """The ray's origin and unit direction."""
    X = ti.Vector([x, y])
    ang = ray_angle
    o = X + ti.Vector([L.origin[0], L.origin[1]])
    if ti.static(L.body_frame):
        ang += th
        o = X + rotate(th, ti.Vector([L.origin[0], L.origin[1]]))
    return o, ti.Vector([ti.cos(ang), ti.sin(ang)])


CELL_EPS = 1e-3  # of a heightfield cell: round-off at x ~ 100 m in float32 is ~1e-5 cells
MAX_SEGMENTS = 4096  # a bound on the exact cast's walk (the range over the smallest cell, plus the gaps' edges)


@ti.func
def _slab(o, u, x0, x1, y0, y1, R):
    """The first t in [0, R] where the ray o + t u is inside the rectangle [x0, x1] x [y0, y1]
    (R if none): the slab test."""
    lo = 0.0
    hi = R
    for k in ti.static(range(2)):
        a = x0 if k == 0 else y0
        b = x1 if k == 0 else y1
        if ti.abs(u[k]) < 1e-12:
            if o[k] < a or o[k] > b:
                lo = R + 1.0
        else:
            ta = (a - o[k]) / u[k]
            tb = (b - o[k]) / u[k]
            lo = ti.max(lo, ti.min(ta, tb))
            hi = ti.min(hi, ti.max(ta, tb))
    res = R
    if lo <= hi and lo <= R:
        res = lo
    return res


@ti.func
def _surface(terrain: ti.template(), e, x, xm):
    """The top of the solid ground (boxes aside) at x, on the walk's piece whose midpoint is
    xm: the heightfield, or inside a gap (at xm) the gap's floor where it lies lower."""
    h, _slope = terrain.ground(e, x)
    for g in range(terrain.n_gaps[e]):
        gp = terrain.gaps[e, g]
        if gp[0] <= xm and xm <= gp[1]:
            h = ti.min(h, gp[2])
    return h


@ti.func
def cast_exact(L: ti.template(), terrain: ti.template(), e, x, y, th, ray_angle):
    """:func:`cast` by analytic intersection: the solid is the heightfield (linear between its
    samples, flat beyond its ends) less the gaps, plus the boxes.  The ray walks the pieces
    between the heightfield's sample points and the gaps' edges, on each of which the ground's
    top is one straight line (the heightfield, or a gap's floor), and takes the first crossing,
    or a wall where a piece starts above the ray; each box is a slab test.  Exact where a gap's
    floor lies below the heightfield over the gap's width (as the course generator makes them)."""
    o, u = _ray(L, x, y, th, ray_angle)
    R = L.max_range
    best = R
    for b in range(terrain.n_boxes[e]):
        bx = terrain.boxes[e, b]
        best = ti.min(best, _slab(o, u, bx[0], bx[1], bx[2], bx[3], R))
    x0 = terrain.x0[e]
    dxc = terrain.dx[e]
    # start where the ray comes down to the terrain's local height bound (nothing lies above it)
    t = 0.0
    hb = terrain.height_bound(e, o[0])
    if u[1] < 0.0 and o[1] > hb:
        reach = terrain.bound_halfwidth / ti.max(ti.abs(u[0]), 1e-6)
        t = ti.min(ti.min((o[1] - hb) / -u[1], reach), best)
    xa = o[0] + t * u[0]
    for _it in range(MAX_SEGMENTS):
        if t >= best:
            break
        # the piece [xa, xb]: up to the next sample point or gap edge ahead; x is carried from
        # piece to piece (not recomputed from t), so an edge once reached is behind the ray
        t_next = best
        xb = xa
        if ti.abs(u[0]) > 1e-12:
            c = (xa - x0) / dxc
            xb = x0 + (ti.floor(c + CELL_EPS) + 1.0) * dxc
            if u[0] < 0.0:
                xb = x0 + (ti.ceil(c - CELL_EPS) - 1.0) * dxc
            for g in range(terrain.n_gaps[e]):
                gp = terrain.gaps[e, g]
                for k in ti.static(range(2)):
                    edge = gp[k]
                    if (edge - xa) * u[0] > 0.0 and (edge - xb) * u[0] < 0.0:
                        xb = edge
            t_b = (xb - o[0]) / u[0]
            if t_b < best:
                t_next = t_b
            else:
                xb = o[0] + best * u[0]
        xm = 0.5 * (xa + xb)
        fa = o[1] + t * u[1] - _surface(terrain, e, xa, xm)
        fb = o[1] + t_next * u[1] - _surface(terrain, e, xb, xm)
        if fa <= 0.0:
            best = t
        elif fb <= 0.0:
            best = t + fa / (fa - fb) * (t_next - t)
        t = t_next
        xa = xb
    return ti.min(best, R) / R


@ti.func
def _march(L: ti.template(), terrain: ti.template(), e, x, y, th, ray_angle):
    """The sphere-traced ray (the default method)."""
    o, dirv = _ray(L, x, y, th, ray_angle)
    R = L.max_range
    t = 0.0
    # skip straight down to the terrain's local height bound: nothing is hit above it
    hb = terrain.height_bound(e, o[0])
    if dirv[1] < 0.0 and o[1] > hb:
        reach = terrain.bound_halfwidth / ti.max(ti.abs(dirv[0]), 1e-6)
        t = ti.min(ti.min((o[1] - hb) / -dirv[1], reach), R)
    lo = t
    dlo = 0.0
    res = R
    for _it in range(L.max_steps):
        d, _n = terrain.sdf(e, o + t * dirv)
        if d < L.tolerance:
            res = t
            if d < 0.0 and t > 0.0:
                # stepped inside: regula falsi (Illinois) on [lo, t], exact on flat pieces
                a = lo
                fa = dlo
                b = t
                fb = d
                side = 0
                for _b in range(L.refine_iterations):
                    mid = b - fb * (b - a) / (fb - fa)
                    dm, _nm = terrain.sdf(e, o + mid * dirv)
                    if ti.abs(dm) < L.tolerance * 0.1:
                        a = mid
                        b = mid
                        break
                    if dm < 0.0:
                        b = mid
                        fb = dm
                        if side == -1:
                            fa *= 0.5
                        side = -1
                    else:
                        a = mid
                        fa = dm
                        if side == 1:
                            fb *= 0.5
                        side = 1
                res = 0.5 * (a + b)
            break
        if t >= R:
            break
        lo = t
        dlo = d
        step = ti.max(d, L.min_step)
        if ti.static(L.safe_steps) and d < L.min_step:
            step = d
            # a forced step beyond the safe distance d: keep it only where the SDF at its end
            # rules out solid on the way (or lands inside, which the next iteration refines)
            t1 = ti.min(t + L.min_step, R)
            d1, _n1 = terrain.sdf(e, o + t1 * dirv)
            if d1 < 0.0 or d + d1 >= t1 - t:
                step = t1 - t
        t = ti.min(t + step, R)
    return ti.min(res, R) / R


def ray_origins(q, lidar_config: LidarConfig):
    """World-frame ray origins (n, 2) and ray angles (n, n_rays) in radians for states q
    (n, 11) or (11,) (then shapes (2,) and (n_rays,))."""
    q = np.asarray(q, dtype=np.float64)
    single = q.ndim == 1
    q = np.atleast_2d(q)
    lc = lidar_config
    ox, oy = lc.origin
    th = q[:, 2] if lc.body_frame else np.zeros(len(q))
    c, s = np.cos(th), np.sin(th)
    o = q[:, :2] + np.stack([c * ox - s * oy, s * ox + c * oy], -1)
    ang = lc.angles_rad[None, :] + th[:, None]
    return (o[0], ang[0]) if single else (o, ang)


def ray_endpoints(q, lidar, lidar_config: LidarConfig):
    """Origin (2,) and the (n_rays, 2) points where the rays of one state q (11,) with readings
    ``lidar`` (n_rays,) (distance / range) end."""
    o, ang = ray_origins(q, lidar_config)
    d = np.asarray(lidar, dtype=np.float64) * lidar_config.max_range
    return o, o[None, :] + d[:, None] * np.stack([np.cos(ang), np.sin(ang)], -1)
