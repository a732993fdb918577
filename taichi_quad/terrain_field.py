"""The per-env terrain on the device: two packed ndarrays, and the SDF as a ``ti.func``.

Shapes are (n_envs, ...).  :meth:`TerrainField.write` takes a
:class:`~taichi_quad.terrain.TerrainBatch` (NumPy) and uploads it with its height-bound and
corner tables; kernels take the two arrays as arguments and read them through a
:class:`TerrainView` (one compiled kernel for every env count, :mod:`taichi_quad.packed`).
"""
from dataclasses import dataclass
from typing import Optional

import numpy as np
import taichi as ti

from .packed import Layout
from .terrain import GAP_TOP, TerrainBatch, height_bounds, terrain_corners


# the per-env terrain's packed float row (TerrainField.tables): its blocks, in order
def terrain_layout(n_samples: int, max_boxes: int, max_gaps: int) -> Layout:
    """The blocks of one env's terrain row: padded heights, x0, dx, boxes (x0, x1, y0, y1),
    gaps (x0, x1, floor), end x, height bounds, corners (x, y), then the counts (boxes, gaps,
    corners; integer blocks)."""
    return Layout([("h", n_samples, 1), ("x0", 1, 1), ("dx", 1, 1), ("boxes", max_boxes, 4), ("gaps", max_gaps, 3),
                   ("end_x", 1, 1), ("hbound", n_samples, 1), ("corners", 4 * max_boxes + 2 * max_gaps, 2),
                   ("n_boxes", 1, 1, "i"), ("n_gaps", 1, 1, "i"), ("n_corners", 1, 1, "i")])


N_COUNTS = 3  # the integer blocks at the end of a terrain row


class TerrainField:
    """Per-env terrain on the device: one flat ndarray ``data`` of rows of :func:`terrain_layout`;
    kernels read it through a :class:`TerrainView` (``spec.view(data)``)."""

    def __init__(self, n_envs: int, n_samples: int, max_boxes: int, max_gaps: int,
                 bound_halfwidth: float = 10.0):
        """``bound_halfwidth``: the height bound at x bounds the solid's height over
        [x - bound_halfwidth, x + bound_halfwidth] (m)."""
        if n_samples < 2:
            raise ValueError("n_samples: need at least 2 heightfield samples")
        self.n_envs = n_envs
        self.spec = TerrainSpec(int(n_samples), max(1, int(max_boxes)), max(1, int(max_gaps)), float(bound_halfwidth))
        self.n_samples = self.spec.n_samples
        self.max_boxes = self.spec.max_boxes
        self.max_gaps = self.spec.max_gaps
        # convex corners the legs' segment contacts test: every box corner and the two top
        # corners of every gap (where its walls meet the ground)
        self.max_corners = self.spec.max_corners
        self.bound_halfwidth = self.spec.bound_halfwidth
        self.layout = self.spec.layout
        self._width = self.layout.width - N_COUNTS  # the float columns tables() packs
        self.dtype = ti.lang.impl.get_runtime().default_fp
        self.data = self.layout.allocate(n_envs, self.dtype)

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
        return (self.n_samples, self.max_boxes, self.max_gaps, self.bound_halfwidth, str(self.dtype))

    def tables(self, batch: TerrainBatch) -> list:
        """The arrays :meth:`write` uploads for ``batch``, one row per terrain: the floats
        (padded heights, x0, dx, boxes, gaps, end, height bounds, corners) packed into one
        (n, width) array, and the box, gap and corner counts as one (n, 3) int array: the rows
        of the device arrays themselves.  A :class:`CoursePool` keeps them per batch."""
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
        f = np.float64 if self.dtype == ti.f64 else np.float32
        floats = np.concatenate([h, np.asarray(batch.x0).reshape(n, 1), np.asarray(batch.dx).reshape(n, 1),
                                 boxes.reshape(n, -1), gaps.reshape(n, -1), end.reshape(n, 1), hb,
                                 corners.reshape(n, -1)], axis=1).astype(f)
        if floats.shape[1] != self._width:  # the kernels' offsets would be wrong
            raise ValueError(f"terrain tables of {floats.shape[1]} values per env, expected {self._width}")
        ints = np.stack([batch.n_boxes, batch.n_gaps, n_corners], axis=1).astype(np.int32)
        return [floats, ints]

    def _upload(self, env_ids, tables):
        if len(env_ids):
            floats, ints = (np.ascontiguousarray(t) for t in tables)
            _write_rows(np.ascontiguousarray(env_ids, dtype=np.int32), floats, ints, self.data)

    def to_numpy(self) -> dict:
        """Every block as NumPy arrays, (n_envs, ...): ``h``, ``hbound`` (n, samples),
        ``x0``, ``dx``, ``end_x`` (n,), ``boxes`` (n, max_boxes, 4), ``gaps`` (n, max_gaps, 3),
        ``corners`` (n, max_corners, 2), ``n_boxes``, ``n_gaps``, ``n_corners`` (n,)."""
        rows = self.data.to_numpy().reshape(self.n_envs, -1)
        return {name: self.layout.shaped(name, rows) for name in self.layout.blocks}


@ti.kernel
def _write_rows(ids: ti.types.ndarray(), f: ti.types.ndarray(), nums: ti.types.ndarray(),
                data: ti.types.ndarray()):
    """Row r of ``f`` and of ``nums`` (as :meth:`TerrainField.tables` packs them) into env ids[r]
    of the flat ``data`` (rows of the floats, then the counts as floats)."""
    ti.loop_config(serialize=True)  # few rows: a parallel launch costs more than the copy
    W = f.shape[1] + N_COUNTS
    for r in range(ids.shape[0]):
        e = ids[r]
        for i in range(f.shape[1]):
            data[e * W + i] = f[r, i]
        for i in ti.static(range(N_COUNTS)):
            data[e * W + f.shape[1] + i] = ti.cast(nums[r, i], float)


@dataclass(frozen=True)
class TerrainSpec:
    """The capacities of a :class:`TerrainField` (compile-time constants of the kernels)."""

    n_samples: int
    max_boxes: int
    max_gaps: int
    bound_halfwidth: float

    @property
    def max_corners(self) -> int:
        return 4 * self.max_boxes + 2 * self.max_gaps

    @property
    def layout(self) -> Layout:
        return terrain_layout(self.n_samples, self.max_boxes, self.max_gaps)

    def view(self, data) -> "TerrainView":
        """Inside a kernel: the terrain ndarray argument as a :class:`TerrainView`."""
        return TerrainView(self, data)


@ti.data_oriented
class TerrainView:
    """The terrain of every env inside a kernel, built there (``ti.static([spec.view(data)])[0]``)
    from the ndarray argument: blocks ``h``, ``x0``, ``dx``, ``boxes``, ``gaps``, ``end_x``,
    ``hbound``, ``corners``, ``n_boxes``, ``n_gaps``, ``n_corners`` indexed as fields
    (:mod:`taichi_quad.packed`), the capacities as constants, the SDF as a ``ti.func``."""

    def __init__(self, spec: TerrainSpec, data):
        self.n_samples = spec.n_samples
        self.max_boxes = spec.max_boxes
        self.max_gaps = spec.max_gaps
        self.max_corners = spec.max_corners
        self.bound_halfwidth = spec.bound_halfwidth
        v = spec.layout.view(data)
        for name in spec.layout.blocks:
            setattr(self, name, getattr(v, name))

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
