"""LiDAR: rays from a point on the body, sphere traced on the terrain SDF.

* :func:`cast`: the Taichi ray march (one ray of one env), called by the simulator's LiDAR
  kernels;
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

    @classmethod
    def from_config(cls, lc: LidarConfig) -> "LidarConstants":
        return cls(origin=tuple(float(v) for v in lc.origin), body_frame=bool(lc.body_frame),
                   max_range=float(lc.max_range), max_steps=int(lc.max_steps), tolerance=float(lc.tolerance),
                   min_step=float(lc.min_step), safe_steps=bool(lc.safe_steps))


@ti.func
def cast(L: ti.template(), terrain: ti.template(), e, x, y, th, ray_angle):
    """Distance / range along the ray at fan angle ``ray_angle`` of env e, whose body centre is
    at (x, y) with pitch th (1 = no hit).  ``terrain``: a :class:`TerrainField`."""
    X = ti.Vector([x, y])
    ang = ray_angle
    o = X + ti.Vector([L.origin[0], L.origin[1]])
    if ti.static(L.body_frame):
        ang += th
        o = X + rotate(th, ti.Vector([L.origin[0], L.origin[1]]))
    dirv = ti.Vector([ti.cos(ang), ti.sin(ang)])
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
