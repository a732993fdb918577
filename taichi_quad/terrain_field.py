"""The per-env terrain on the device: a Taichi field with the SDF as a ``ti.func``.

Shapes are (n_envs, ...).  :meth:`TerrainField.write` takes a
:class:`~taichi_quad.terrain.TerrainBatch` (NumPy) and uploads it with its height-bound table.
"""
from typing import Optional

import numpy as np
import taichi as ti

from .terrain import GAP_TOP, TerrainBatch, height_bounds, terrain_corners


@ti.data_oriented
class TerrainField:
    """Per-env terrain on the device, shapes (n_envs, ...), with the SDF as a ``ti.func``."""

    def __init__(self, n_envs: int, n_samples: int, max_boxes: int, max_gaps: int,
                 bound_halfwidth: float = 10.0):
        """``bound_halfwidth``: :meth:`height_bound` at x bounds the solid's height over
        [x - bound_halfwidth, x + bound_halfwidth] (m)."""
        if n_samples < 2:
            raise ValueError("n_samples: need at least 2 heightfield samples")
        self.n_envs = n_envs
        self.n_samples = n_samples
        self.max_boxes = max(1, max_boxes)
        self.max_gaps = max(1, max_gaps)
        self.h = ti.field(float, shape=(n_envs, n_samples))
        self.x0 = ti.field(float, shape=n_envs)
        self.dx = ti.field(float, shape=n_envs)
        self.boxes = ti.Vector.field(4, float, shape=(n_envs, self.max_boxes))
        self.n_boxes = ti.field(ti.i32, shape=n_envs)
        self.gaps = ti.Vector.field(3, float, shape=(n_envs, self.max_gaps))
        self.n_gaps = ti.field(ti.i32, shape=n_envs)
        self.end_x = ti.field(float, shape=n_envs)
        self.hbound = ti.field(float, shape=(n_envs, n_samples))
        # convex corners the legs' segment contacts test: every box corner and the two top
        # corners of every gap (where its walls meet the ground)
        self.max_corners = 4 * self.max_boxes + 2 * self.max_gaps
        self.corners = ti.Vector.field(2, float, shape=(n_envs, self.max_corners))
        self.n_corners = ti.field(ti.i32, shape=n_envs)
        # the packed row of one env's course (tables, _write): the first column of each block
        self._col = {}
        at = 0
        for name, w in (("h", n_samples), ("x0", 1), ("dx", 1), ("boxes", 4 * self.max_boxes),
                        ("gaps", 3 * self.max_gaps), ("end", 1), ("hbound", n_samples), ("corners", 2 * self.max_corners)):
            self._col[name] = at
            at += w
        self._width = at
        self.bound_halfwidth = float(bound_halfwidth)
        self.dx.fill(1.0)

    def capacity_error(self, batch: TerrainBatch) -> Optional[str]:
        if batch.heights.shape[1] > self.n_samples:
            return f"{batch.heights.shape[1]} heightfield samples > capacity {self.n_samples}"
        if int(batch.n_boxes.max(initial=0)) > self.max_boxes:
            return f"{int(batch.n_boxes.max())} boxes > capacity {self.max_boxes}"
        if int(batch.n_gaps.max(initial=0)) > self.max_gaps:
            return f"{int(batch.n_gaps.max())} gaps > capacity {self.max_gaps}"
        return None

    def write(self, env_ids: np.ndarray, batch: TerrainBatch):
        """Write ``batch`` (one row per id) into the envs ``env_ids``."""
        if batch.n != len(env_ids):
            raise ValueError(f"set_terrain: {batch.n} terrains for {len(env_ids)} env ids")
        self._upload(env_ids, self.tables(batch))

    def write_from_pool(self, env_ids: np.ndarray, pool) -> TerrainBatch:
        """Write fresh courses from a :class:`~taichi_quad.courses.CoursePool` into the envs
        ``env_ids`` and return them.  The same as ``write(env_ids, pool.take(len(env_ids)))``,
        but the derived tables (height bounds, corners) come from one
        computation per pool batch, kept by the pool, instead of one per reset."""
        env_ids = np.asarray(env_ids)
        parts = pool.take_parts(len(env_ids))
        start = 0
        for parent, sel in parts:
            m = sel.stop - sel.start
            self._upload(env_ids[start:start + m], pool.tables(self, parent, sel))
            start += m
        return TerrainBatch.concat([parent.rows(sel) for parent, sel in parts]) if len(parts) > 1 else \
            parts[0][0].rows(parts[0][1])

    def table_key(self):
        """What the derived tables depend on besides the terrain: capacities, height-bound
        width, float type."""
        return (self.n_samples, self.max_boxes, self.max_gaps, self.bound_halfwidth, str(self.h.dtype))

    def tables(self, batch: TerrainBatch) -> list:
        """The arrays :meth:`write` uploads for ``batch``, one row per terrain: the floats
        (padded heights, x0, dx, boxes, gaps, end, height bounds, corners) packed into one
        (n, width) array, and the box, gap and corner counts as one (n, 3) int array.  Packed
        because each ndarray argument of a launch costs about as much as the launch itself
        (docs/throughput.md), and here, where a :class:`CoursePool` keeps the result per batch."""
        err = self.capacity_error(batch)
        if err:
            raise ValueError(f"set_terrain: {err}")
        n = batch.n
        h = np.empty((n, self.n_samples))
        h[:, : batch.heights.shape[1]] = batch.heights
        h[:, batch.heights.shape[1]:] = batch.heights[:, -1:]
        boxes = np.zeros((n, self.max_boxes, 4))
        boxes[:, : batch.boxes.shape[1]] = batch.boxes[:, : self.max_boxes]
        gaps = np.zeros((n, self.max_gaps, 3))
        gaps[:, : batch.gaps.shape[1]] = batch.gaps[:, : self.max_gaps]
        end = np.where(np.isfinite(batch.end_x), batch.end_x, 1e30)
        hb = height_bounds(h, np.asarray(batch.x0, np.float64), np.asarray(batch.dx, np.float64), boxes,
                           batch.n_boxes, self.bound_halfwidth)
        corners, n_corners = terrain_corners(h, np.asarray(batch.x0, np.float64), np.asarray(batch.dx, np.float64),
                                             boxes, batch.n_boxes, gaps, batch.n_gaps)
        f = np.float64 if self.h.dtype == ti.f64 else np.float32
        floats = np.concatenate([h, np.asarray(batch.x0).reshape(n, 1), np.asarray(batch.dx).reshape(n, 1),
                                 boxes.reshape(n, -1), gaps.reshape(n, -1), end.reshape(n, 1), hb,
                                 corners.reshape(n, -1)], axis=1).astype(f)
        if floats.shape[1] != self._width:  # the kernel's offsets would be wrong
            raise ValueError(f"terrain tables of {floats.shape[1]} values per env, expected {self._width}")
        ints = np.stack([batch.n_boxes, batch.n_gaps, n_corners], axis=1).astype(np.int32)
        return [floats, ints]

    def _upload(self, env_ids, tables):
        if len(env_ids):
            self._write(np.ascontiguousarray(env_ids, dtype=np.int32), *[np.ascontiguousarray(t) for t in tables])

    @ti.kernel
    def _write(self, ids: ti.types.ndarray(), f: ti.types.ndarray(), nums: ti.types.ndarray()):
        """Row r of ``f`` and of ``nums`` (as :meth:`tables` packs them) into env ids[r]."""
        ti.loop_config(serialize=True)  # few rows: a parallel launch costs more than the copy
        S = ti.static(self.n_samples)
        o_h = ti.static(self._col["h"])
        o_x0 = ti.static(self._col["x0"])
        o_dx = ti.static(self._col["dx"])
        o_box = ti.static(self._col["boxes"])
        o_gap = ti.static(self._col["gaps"])
        o_end = ti.static(self._col["end"])
        o_hb = ti.static(self._col["hbound"])
        o_cor = ti.static(self._col["corners"])
        for r in range(ids.shape[0]):
            e = ids[r]
            for i in range(S):
                self.h[e, i] = f[r, o_h + i]
                self.hbound[e, i] = f[r, o_hb + i]
            self.x0[e] = f[r, o_x0]
            self.dx[e] = f[r, o_dx]
            for b in range(self.max_boxes):
                k = o_box + 4 * b
                self.boxes[e, b] = ti.Vector([f[r, k], f[r, k + 1], f[r, k + 2], f[r, k + 3]])
            for g in range(self.max_gaps):
                k = o_gap + 3 * g
                self.gaps[e, g] = ti.Vector([f[r, k], f[r, k + 1], f[r, k + 2]])
            for c in range(self.max_corners):
                k = o_cor + 2 * c
                self.corners[e, c] = ti.Vector([f[r, k], f[r, k + 1]])
            self.end_x[e] = f[r, o_end]
            self.n_boxes[e] = nums[r, 0]
            self.n_gaps[e] = nums[r, 1]
            self.n_corners[e] = nums[r, 2]

    @ti.func
    def ground(self, e, x):
        """Heightfield height and slope at x for env e."""
        u = (x - self.x0[e]) / self.dx[e]
        i = ti.min(ti.max(ti.floor(u, ti.i32), 0), self.n_samples - 2)
        t = ti.min(ti.max(u - i, 0.0), 1.0)
        h0 = self.h[e, i]
        h1 = self.h[e, i + 1]
        slope = (h1 - h0) / self.dx[e]
        if u < 0.0 or u > self.n_samples - 1:
            slope = 0.0
        return h0 + t * (h1 - h0), slope

    @ti.func
    def height_bound(self, e, x):
        """An upper bound of the solid's height within bound_halfwidth of x (+inf off the
        heightfield's range)."""
        u = (x - self.x0[e]) / self.dx[e]
        b = 1.0e30
        if u >= 0.0 and u <= self.n_samples - 1:
            b = self.hbound[e, ti.cast(u + 0.5, ti.i32)]
        return b

    @ti.func
    def sdf(self, e, p):
        """Signed distance (negative inside) and outward unit normal at point p of env e."""
        h, slope = self.ground(e, p[0])
        inv = 1.0 / ti.sqrt(1.0 + slope * slope)
        d = (p[1] - h) * inv
        n = ti.Vector([-slope * inv, inv])
        for g in range(self.n_gaps[e]):
            gp = self.gaps[e, g]
            # a gap |x|-distance dx_out away from p can only win when -d > dx_out
            dx_out = ti.max(gp[0] - p[0], p[0] - gp[1])
            if dx_out < -d:
                dg, ngp = rect_sdf(p, ti.Vector([gp[0], gp[2]]), ti.Vector([gp[1], gp[2] + GAP_TOP]))
                if -dg > d:
                    d = -dg
                    n = -ngp
        for b in range(self.n_boxes[e]):
            bx = self.boxes[e, b]
            # a box at x-distance dx_out (>= its distance) can only win when dx_out < d
            dx_out = ti.max(bx[0] - p[0], p[0] - bx[1])
            if dx_out < d:
                db, nb = rect_sdf(p, ti.Vector([bx[0], bx[2]]), ti.Vector([bx[1], bx[3]]))
                if db < d:
                    d = db
                    n = nb
        return d, n


@ti.func
def rect_sdf(p, lo, hi):
    """Exact signed distance of point p to the rectangle [lo, hi] and its gradient."""
    c = 0.5 * (lo + hi)
    hs = 0.5 * (hi - lo)
    rel = p - c
    sx = 1.0 if rel[0] >= 0 else -1.0
    sy = 1.0 if rel[1] >= 0 else -1.0
    qx = ti.abs(rel[0]) - hs[0]
    qy = ti.abs(rel[1]) - hs[1]
    d = 0.0
    n = ti.Vector([0.0, 1.0])
    if qx > 0 or qy > 0:
        ox = ti.max(qx, 0.0)
        oy = ti.max(qy, 0.0)
        d = ti.sqrt(ox * ox + oy * oy)
        n = ti.Vector([sx * ox, sy * oy]) / ti.max(d, 1e-12)
    elif qx > qy:
        d = qx
        n = ti.Vector([sx, 0.0])
    else:
        d = qy
        n = ti.Vector([0.0, sy])
    return d, n
