"""Terrain as a signed distance function (SDF): a heightfield, boxes (stumps) and gaps (pits).

The solid is ``(heightfield minus gaps) union boxes``:

* heightfield: ``n`` samples ``h[i]`` at ``x0 + i * dx``, linearly interpolated, solid below;
  beyond either end the terrain continues flat at the end height.
* gap ``(x0, x1, y_bottom)``: removes the solid for ``x0 < x < x1`` above ``y_bottom``
  (a pit with vertical walls and a floor).
* box ``(x0, x1, y0, y1)``: a solid rectangle (a stump when it sits on the ground).

The SDF is negative inside the solid.  The heightfield part is the usual first-order
distance ``(y - h(x)) / sqrt(1 + h'(x)^2)`` (exact for straight pieces); CSG with min/max
gives a distance bound near corners, which is all that contacts and sphere tracing need.
The same SDF (one Taichi function, :meth:`taichi_quad.terrain_field.TerrainView.sdf`) serves
contacts and LiDAR; :func:`sdf_numpy` here is its NumPy twin for tests, plots and rendering.
This module is NumPy only: the description of terrains.  The random courses of the paper are
in :mod:`taichi_quad.courses`, the on-device array in :mod:`taichi_quad.terrain_field`.

Build a custom terrain from arrays (``Terrain(heights=..., x0=..., dx=..., boxes=...,
gaps=...)``) or from a list of primitives (:meth:`Terrain.from_primitives`), batch several
with :meth:`TerrainBatch.stack`, and hand the batch to :meth:`Simulator.set_terrain`.
"""

from dataclasses import dataclass, field
from typing import Optional, Sequence, Union

import numpy as np

GAP_TOP = 1.0e3  # m, a gap's removal box reaches this far above its floor


@dataclass(frozen=True)
class Box:
    """A solid rectangle [x0, x1] x [y0, y1] (metres)."""

    x0: float
    x1: float
    y0: float
    y1: float


@dataclass(frozen=True)
class Gap:
    """A pit: no ground for x0 < x < x1 above ``bottom`` (metres)."""

    x0: float
    x1: float
    bottom: float


@dataclass(frozen=True)
class Heightfield:
    """Ground heights ``heights[i]`` at ``x0 + i * dx`` (metres)."""

    heights: Sequence[float]
    x0: float = 0.0
    dx: float = 1.0


@dataclass(frozen=True)
class Flat:
    """Flat ground at height ``y`` (metres)."""

    y: float = 0.0


Primitive = Union[Box, Gap, Heightfield, Flat]


@dataclass
class Terrain:
    """One env's terrain.  ``end_x`` is where the course ends (success line), metres."""

    heights: np.ndarray
    x0: float = 0.0
    dx: float = 1.0
    boxes: np.ndarray = field(default_factory=lambda: np.zeros((0, 4)))
    gaps: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    end_x: float = float("inf")

    def __post_init__(self):
        self.heights = np.asarray(self.heights, dtype=np.float64).reshape(-1)
        self.boxes = np.asarray(self.boxes, dtype=np.float64).reshape(-1, 4)
        self.gaps = np.asarray(self.gaps, dtype=np.float64).reshape(-1, 3)
        if self.heights.size < 2:
            raise ValueError(f"heights: need at least 2 samples, got {self.heights.size}")
        if not np.all(np.isfinite(self.heights)):
            raise ValueError("heights: must be finite")
        if not (np.isfinite(self.dx) and self.dx > 0):
            raise ValueError(f"dx: must be a finite number > 0, got {self.dx!r}")
        if not np.isfinite(self.x0):
            raise ValueError(f"x0: must be finite, got {self.x0!r}")
        if not np.all(np.isfinite(self.boxes)) or np.any(self.boxes[:, 1] <= self.boxes[:, 0]) or np.any(
            self.boxes[:, 3] <= self.boxes[:, 2]
        ):
            raise ValueError("boxes: each row (x0, x1, y0, y1) needs finite values with x0 < x1 and y0 < y1")
        if not np.all(np.isfinite(self.gaps)) or np.any(self.gaps[:, 1] <= self.gaps[:, 0]):
            raise ValueError("gaps: each row (x0, x1, bottom) needs finite values with x0 < x1")

    @classmethod
    def flat(cls, y: float = 0.0, **kw) -> "Terrain":
        return cls(heights=np.array([y, y]), x0=0.0, dx=1.0, **kw)

    @classmethod
    def from_primitives(cls, prims: Sequence[Primitive], end_x: float = float("inf")) -> "Terrain":
        """Build from a list of :class:`Heightfield`/:class:`Flat` (at most one), :class:`Box`
        and :class:`Gap` objects.  Without a ground primitive the ground is flat at y = 0."""
        ground = [p for p in prims if isinstance(p, (Heightfield, Flat))]
        if len(ground) > 1:
            raise ValueError("from_primitives: at most one Heightfield or Flat ground")
        unknown = [p for p in prims if not isinstance(p, (Heightfield, Flat, Box, Gap))]
        if unknown:
            raise ValueError(f"from_primitives: unknown primitive {unknown[0]!r}")
        g = ground[0] if ground else Flat(0.0)
        if isinstance(g, Flat):
            heights, x0, dx = np.array([g.y, g.y]), 0.0, 1.0
        else:
            heights, x0, dx = np.asarray(g.heights, dtype=np.float64), g.x0, g.dx
        boxes = np.array([[b.x0, b.x1, b.y0, b.y1] for b in prims if isinstance(b, Box)]).reshape(-1, 4)
        gaps = np.array([[p.x0, p.x1, p.bottom] for p in prims if isinstance(p, Gap)]).reshape(-1, 3)
        return cls(heights=heights, x0=x0, dx=dx, boxes=boxes, gaps=gaps, end_x=end_x)

    def ground_height(self, x) -> np.ndarray:
        """Heightfield height (gaps and boxes ignored) at x."""
        return _hf_height(self.heights, self.x0, self.dx, np.asarray(x, dtype=np.float64))[0]

    def sdf(self, points) -> np.ndarray:
        """NumPy SDF at points (..., 2)."""
        return sdf_numpy(self, points)[0]


@dataclass
class TerrainBatch:
    """Terrains of ``n`` envs padded to common capacities (arrays shaped (n, ...))."""

    heights: np.ndarray  # (n, n_samples)
    x0: np.ndarray  # (n,)
    dx: np.ndarray  # (n,)
    boxes: np.ndarray  # (n, max_boxes, 4)
    n_boxes: np.ndarray  # (n,)
    gaps: np.ndarray  # (n, max_gaps, 3)
    n_gaps: np.ndarray  # (n,)
    end_x: np.ndarray  # (n,)

    @property
    def n(self) -> int:
        return self.heights.shape[0]

    @classmethod
    def stack(cls, terrains: Sequence[Terrain], n_samples: Optional[int] = None, max_boxes: Optional[int] = None,
              max_gaps: Optional[int] = None) -> "TerrainBatch":
        """Pad terrains to common sizes.  A shorter heightfield is extended with its last height."""
        terrains = list(terrains)
        if not terrains:
            raise ValueError("stack: no terrains")
        ns = n_samples or max(t.heights.size for t in terrains)
        mb = max_boxes if max_boxes is not None else max(len(t.boxes) for t in terrains)
        mg = max_gaps if max_gaps is not None else max(len(t.gaps) for t in terrains)
        n = len(terrains)
        heights = np.zeros((n, ns))
        boxes = np.zeros((n, max(mb, 1), 4))
        gaps = np.zeros((n, max(mg, 1), 3))
        for i, t in enumerate(terrains):
            if t.heights.size > ns:
                raise ValueError(f"terrain {i}: {t.heights.size} height samples exceed the capacity {ns}")
            if len(t.boxes) > mb or len(t.gaps) > mg:
                raise ValueError(f"terrain {i}: {len(t.boxes)} boxes / {len(t.gaps)} gaps exceed the capacity {mb} / {mg}")
            heights[i, : t.heights.size] = t.heights
            heights[i, t.heights.size:] = t.heights[-1]
            boxes[i, : len(t.boxes)] = t.boxes
            gaps[i, : len(t.gaps)] = t.gaps
        return cls(
            heights=heights,
            x0=np.array([t.x0 for t in terrains], dtype=np.float64),
            dx=np.array([t.dx for t in terrains], dtype=np.float64),
            boxes=boxes,
            n_boxes=np.array([len(t.boxes) for t in terrains], dtype=np.int32),
            gaps=gaps,
            n_gaps=np.array([len(t.gaps) for t in terrains], dtype=np.int32),
            end_x=np.array([t.end_x for t in terrains], dtype=np.float64),
        )

    def rows(self, sel) -> "TerrainBatch":
        """A batch of the selected rows (slice, index array or mask)."""
        return TerrainBatch(self.heights[sel], self.x0[sel], self.dx[sel], self.boxes[sel], self.n_boxes[sel],
                            self.gaps[sel], self.n_gaps[sel], self.end_x[sel])

    @classmethod
    def concat(cls, parts: Sequence["TerrainBatch"]) -> "TerrainBatch":
        if len({p.heights.shape[1] for p in parts}) != 1 or len({p.boxes.shape[1] for p in parts}) != 1 or len(
                {p.gaps.shape[1] for p in parts}) != 1:
            return cls.stack([p[i] for p in parts for i in range(p.n)])
        return cls(*[np.concatenate([getattr(p, f) for p in parts]) for f in
                     ("heights", "x0", "dx", "boxes", "n_boxes", "gaps", "n_gaps", "end_x")])

    def __getitem__(self, i: int) -> Terrain:
        """The i-th env's terrain (padding dropped)."""
        return Terrain(
            heights=self.heights[i].copy(), x0=float(self.x0[i]), dx=float(self.dx[i]),
            boxes=self.boxes[i, : self.n_boxes[i]].copy(), gaps=self.gaps[i, : self.n_gaps[i]].copy(),
            end_x=float(self.end_x[i]),
        )


def surface_heights(batch: TerrainBatch, x, rows=None) -> np.ndarray:
    """The height of the terrain's top surface at ``x`` ((m, k) world x, m) for the ``rows``
    (m indices, default all) of ``batch``: the heightfield's, a gap's floor where ``x`` is over a
    gap, and a box's top where ``x`` is over a box (NumPy, vectorised)."""
    rows = np.arange(batch.n) if rows is None else np.asarray(rows)
    x = np.asarray(x, dtype=np.float64)
    h = batch.heights[rows]
    ns = h.shape[1]
    x0, dx = batch.x0[rows][:, None], batch.dx[rows][:, None]
    u = (x - x0) / dx
    i = np.clip(np.floor(u), 0, ns - 2).astype(np.int64)
    t = np.clip(u - i, 0.0, 1.0)
    r = np.arange(len(rows))[:, None]
    y = h[r, i] + t * (h[r, i + 1] - h[r, i])
    for g in range(batch.gaps.shape[1]):
        gx0, gx1, floor = (batch.gaps[rows, g, c][:, None] for c in range(3))
        over = (g < batch.n_gaps[rows])[:, None] & (x >= gx0) & (x <= gx1)
        y = np.where(over, np.minimum(y, floor), y)
    for b in range(batch.boxes.shape[1]):
        bx0, bx1, _bottom, top = (batch.boxes[rows, b, c][:, None] for c in range(4))
        over = (b < batch.n_boxes[rows])[:, None] & (x >= bx0) & (x <= bx1)
        y = np.where(over, np.maximum(y, top), y)
    return y


def next_obstacles(batch: TerrainBatch, x_from, k: int, rows=None):
    """The first ``k`` obstacles (boxes and gaps) of each of the ``rows`` (m indices, default
    all) of ``batch`` that end beyond ``x_from`` ((m,) world x, m), in order of their near edge.
    Returns ``(stump, x0, x1, top)``, each (m, k): True for a box, False for a gap; its near
    and far edge; its top (a box's) or the surface just beyond its far edge (a gap's, where the
    robot lands). Slots past the last obstacle hold ``x0 = x1 = top = inf`` (NumPy, vectorised)."""
    if not (isinstance(k, int) and k >= 1):
        raise ValueError(f"k: must be an integer >= 1, got {k!r}")
    rows = np.arange(batch.n) if rows is None else np.asarray(rows)
    x_from = np.asarray(x_from, dtype=np.float64).reshape(-1, 1)
    mb, mg = batch.boxes.shape[1], batch.gaps.shape[1]
    boxes, gaps = batch.boxes[rows], batch.gaps[rows]
    x0 = np.concatenate([boxes[:, :, 0], gaps[:, :, 0]], axis=1)
    x1 = np.concatenate([boxes[:, :, 1], gaps[:, :, 1]], axis=1)
    landing = surface_heights(batch, gaps[:, :, 1] + 1e-3, rows)
    top = np.concatenate([boxes[:, :, 3], landing], axis=1)
    stump = np.concatenate([np.ones((len(rows), mb), bool), np.zeros((len(rows), mg), bool)], axis=1)
    real = np.concatenate([np.arange(mb)[None, :] < batch.n_boxes[rows][:, None],
                           np.arange(mg)[None, :] < batch.n_gaps[rows][:, None]], axis=1)
    keep = real & (x1 > x_from)
    x0, x1, top = (np.where(keep, a, np.inf) for a in (x0, x1, top))
    if x0.shape[1] < k:  # fewer obstacle slots than asked for: pad
        pad = k - x0.shape[1]
        x0, x1, top = (np.pad(a, ((0, 0), (0, pad)), constant_values=np.inf) for a in (x0, x1, top))
        stump = np.pad(stump, ((0, 0), (0, pad)))
    order = np.argsort(x0, axis=1, kind="stable")[:, :k]
    pick = lambda a: np.take_along_axis(a, order, axis=1)  # noqa: E731
    x0, x1, top, stump = pick(x0), pick(x1), pick(top), pick(stump)
    return stump & np.isfinite(x0), x0, x1, top


def height_bounds(h, x0, dx, boxes, n_boxes, halfwidth):
    """For each sample i of each row, the highest solid point within x_i +- (halfwidth + dx):
    heightfield samples and box tops (gaps only remove material).  Shapes (n, n_samples)."""
    h = np.asarray(h, dtype=np.float64)
    n, ns = h.shape
    dx = np.asarray(dx, dtype=np.float64)
    out = np.empty_like(h)
    for w in np.unique(np.ceil(halfwidth / dx).astype(int) + 2):  # rows sharing a window size
        rows = np.nonzero(np.ceil(halfwidth / dx).astype(int) + 2 == w)[0]
        padded = np.pad(h[rows], ((0, 0), (w, w)), mode="edge")
        out[rows] = np.lib.stride_tricks.sliding_window_view(padded, 2 * w + 1, axis=1).max(-1)
    xs = np.asarray(x0, dtype=np.float64)[:, None] + dx[:, None] * np.arange(ns)
    reach = halfwidth + 2 * dx[:, None]
    for b in range(boxes.shape[1]):
        live = (b < np.asarray(n_boxes))[:, None]
        near = live & (xs + reach >= boxes[:, b, 0:1]) & (xs - reach <= boxes[:, b, 1:2])
        out = np.where(near, np.maximum(out, boxes[:, b, 3:4]), out)
    return out + 1e-6


def terrain_corners(h, x0, dx, boxes, n_boxes, gaps, n_gaps):
    """Convex corners per row: the 4 corners of each live box and the 2 top corners of each
    live gap (its edges at the heightfield's height), packed first and sorted by x; shapes
    (n, 4 B + 2 G, 2) and (n,) counts."""
    n, nb = boxes.shape[0], boxes.shape[1]
    ng = gaps.shape[1]
    out = np.zeros((n, 4 * nb + 2 * ng, 2))
    live = np.zeros((n, 4 * nb + 2 * ng), bool)
    for j, (ix, iy) in enumerate(((0, 2), (1, 2), (0, 3), (1, 3))):
        out[:, j:4 * nb:4, 0] = boxes[:, :, ix]
        out[:, j:4 * nb:4, 1] = boxes[:, :, iy]
        live[:, j:4 * nb:4] = np.arange(nb)[None, :] < np.asarray(n_boxes)[:, None]
    ns = h.shape[1]
    for j in range(2):
        x = gaps[:, :, j]
        u = (x - x0[:, None]) / dx[:, None]
        i = np.clip(np.floor(u), 0, ns - 2).astype(np.int64)
        t = np.clip(u - i, 0.0, 1.0)
        rows = np.arange(n)[:, None]
        y = h[rows, i] + t * (h[rows, i + 1] - h[rows, i])
        sl = slice(4 * nb + j, None, 2)
        out[:, sl, 0] = x
        out[:, sl, 1] = y
        live[:, sl] = np.arange(ng)[None, :] < np.asarray(n_gaps)[:, None]
    # live corners first, sorted by x (the simulator scans only those within the robot's reach)
    key = np.where(live, out[:, :, 0], np.inf)
    order = np.argsort(key, axis=1, kind="stable")
    out = np.take_along_axis(out, order[:, :, None], axis=1)
    return out, live.sum(1).astype(np.int32)


def terrain_corners_of(batch: "TerrainBatch"):
    """:func:`terrain_corners` of a :class:`TerrainBatch`: (n, 4 B + 2 G, 2) and (n,) counts."""
    return terrain_corners(batch.heights, batch.x0, batch.dx, batch.boxes, batch.n_boxes, batch.gaps, batch.n_gaps)


# ----------------------------------------------------------------------
# NumPy SDF (reference twin of TerrainView.sdf)
# ----------------------------------------------------------------------
def _hf_height(h, x0, dx, x):
    n = h.shape[-1]
    u = (x - x0) / dx
    i = np.clip(np.floor(u), 0, n - 2).astype(np.int64)
    t = np.clip(u - i, 0.0, 1.0)
    h0, h1 = h[i], h[i + 1]
    inside = (u >= 0) & (u <= n - 1)
    slope = np.where(inside, (h1 - h0) / dx, 0.0)
    return h0 + t * (h1 - h0), slope


def _rect_sdf(p, lo, hi):
    c = (lo + hi) / 2
    hs = (hi - lo) / 2
    d = np.abs(p - c) - hs
    outside = np.linalg.norm(np.maximum(d, 0), axis=-1)
    inside = np.minimum(np.max(d, axis=-1), 0)
    return outside + inside


def sdf_numpy(terrain: Terrain, points):
    """(distance, normal) of the terrain at ``points`` (..., 2); normals by central differences."""
    p = np.asarray(points, dtype=np.float64)

    def d_of(pp):
        h, slope = _hf_height(terrain.heights, terrain.x0, terrain.dx, pp[..., 0])
        d = (pp[..., 1] - h) / np.sqrt(1 + slope**2)
        for x0, x1, yb in terrain.gaps:
            d = np.maximum(d, -_rect_sdf(pp, np.array([x0, yb]), np.array([x1, yb + GAP_TOP])))
        for x0, x1, y0, y1 in terrain.boxes:
            d = np.minimum(d, _rect_sdf(pp, np.array([x0, y0]), np.array([x1, y1])))
        return d

    d = d_of(p)
    eps = 1e-5
    ex, ey = np.array([eps, 0.0]), np.array([0.0, eps])
    n = np.stack([(d_of(p + ex) - d_of(p - ex)) / (2 * eps), (d_of(p + ey) - d_of(p - ey)) / (2 * eps)], -1)
    return d, n
