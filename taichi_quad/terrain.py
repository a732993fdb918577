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
The same SDF (one Taichi function, :meth:`TerrainField.sdf`) serves contacts and LiDAR;
:func:`sdf_numpy` is a NumPy twin for tests, plots and rendering.

Build a custom terrain from arrays (``Terrain(heights=..., x0=..., dx=..., boxes=...,
gaps=...)``) or from a list of primitives (:meth:`Terrain.from_primitives`), batch several
with :meth:`TerrainBatch.stack`, and hand the batch to :meth:`Simulator.set_terrain`.
"""

from dataclasses import dataclass, field
from typing import Optional, Sequence, Union

import numpy as np

try:  # Taichi is only needed for the on-device field
    import taichi as ti
except ImportError:  # pragma: no cover
    ti = None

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


# ----------------------------------------------------------------------
# Course generator (paper section 4.2)
# ----------------------------------------------------------------------
@dataclass
class CourseConfig:
    """The paper's course: ~93 m, flat start pad, rough or flat ground, 5 evenly spaced
    obstacles, each a gap or a stump of random size.  Sizes are our choice (paper silent)."""

    rough: bool = True
    length: float = 200 * 14 / 30  # m, BipedalWalker: 200 steps of 14/30 m = 93.3 m
    dx: float = 14 / 30  # m, heightfield spacing (BipedalWalker's TERRAIN_STEP)
    start_pad: float = 18.0  # m of flat ground at the start
    tail: float = 30.0  # m of flat ground after the end (so success is not a cliff)
    lead: float = 10.0  # m of flat ground before x = 0
    roughness: float = 1.0  # x BipedalWalker's random-walk amplitude (1/30 m per step)
    n_obstacles: int = 5
    first_obstacle: float = 26.0  # m, centre of the first obstacle
    last_obstacle: float = 86.0  # m, centre of the last obstacle
    p_gap: float = 0.5  # probability that an obstacle is a gap (else a stump)
    gap_width: tuple = (1.5, 4.0)  # m
    gap_depth: float = 8.0  # m, deeper than a leg: a robot in a pit falls
    stump_height: tuple = (0.5, 2.0)  # m above the local ground
    stump_width: tuple = (1.0, 3.0)  # m
    flat_margin: float = 1.5  # m of level ground on each side of an obstacle

    @property
    def n_samples(self) -> int:
        return int(np.ceil((self.lead + self.length + self.tail) / self.dx)) + 1

    @property
    def obstacle_centres(self) -> np.ndarray:
        if self.n_obstacles == 1:
            return np.array([self.first_obstacle])
        return np.linspace(self.first_obstacle, self.last_obstacle, self.n_obstacles)


def generate_courses(n: int, rng: np.random.Generator, cfg: CourseConfig = CourseConfig()) -> TerrainBatch:
    """``n`` independent random courses, vectorised over envs."""
    if n < 0:
        raise ValueError(f"n: must be >= 0, got {n}")
    ns = cfg.n_samples
    xs = -cfg.lead + cfg.dx * np.arange(ns)
    heights = np.zeros((n, ns))
    if cfg.rough and cfg.roughness > 0:
        # BipedalWalker's smooth random walk, one per env, with its 0.8 velocity damping and
        # its 0.01 restoring drift towards the base height.
        y = np.zeros(n)
        vel = np.zeros(n)
        noise = rng.uniform(-1.0, 1.0, size=(ns, n)) * cfg.roughness / 30.0
        for i in range(ns):
            if cfg.start_pad < xs[i] < cfg.length + cfg.tail * 0.5:
                vel = 0.8 * vel + 0.01 * cfg.roughness * np.sign(-y) + noise[i]
                y = y + vel
            heights[:, i] = y
    centres = cfg.obstacle_centres
    k = len(centres)
    is_gap = rng.uniform(size=(n, k)) < cfg.p_gap
    gw = rng.uniform(*cfg.gap_width, size=(n, k))
    sh = rng.uniform(*cfg.stump_height, size=(n, k))
    sw = rng.uniform(*cfg.stump_width, size=(n, k))
    boxes = np.zeros((n, max(k, 1), 4))
    gaps = np.zeros((n, max(k, 1), 3))
    n_boxes = np.zeros(n, dtype=np.int32)
    n_gaps = np.zeros(n, dtype=np.int32)
    for j, c in enumerate(centres):
        half = np.where(is_gap[:, j], gw[:, j], sw[:, j]) / 2
        # level the ground around the obstacle so its size means what it says
        lo, hi = c - half - cfg.flat_margin, c + half + cfg.flat_margin
        sel = (xs >= lo[:, None]) & (xs <= hi[:, None])
        ic = np.clip(np.searchsorted(xs, c), 0, ns - 1)
        level = heights[:, ic].copy()
        heights = np.where(sel, level[:, None], heights)
        g = np.nonzero(is_gap[:, j])[0]
        gaps[g, n_gaps[g]] = np.stack([c - half[g], c + half[g], level[g] - cfg.gap_depth], -1)
        n_gaps[g] += 1
        b = np.nonzero(~is_gap[:, j])[0]
        boxes[b, n_boxes[b]] = np.stack([c - half[b], c + half[b], level[b] - 2.0, level[b] + sh[b, j]], -1)
        n_boxes[b] += 1
    return TerrainBatch(
        heights=heights, x0=np.full(n, -cfg.lead), dx=np.full(n, cfg.dx), boxes=boxes, n_boxes=n_boxes,
        gaps=gaps, n_gaps=n_gaps, end_x=np.full(n, cfg.length),
    )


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


class CoursePool:
    """Fresh random courses handed out without generation cost per reset: courses are
    generated ``size`` at a time (vectorised) and each one is used once."""

    def __init__(self, rng: np.random.Generator, cfg: "CourseConfig" = None, size: int = 256):
        self.rng = rng
        self.cfg = cfg if cfg is not None else CourseConfig()
        self.size = int(size)
        self._batch = None
        self._next = 0

    def take(self, k: int) -> "TerrainBatch":
        parts = []
        while k > 0:
            if self._batch is None or self._next >= self._batch.n:
                self._batch = generate_courses(max(self.size, k), self.rng, self.cfg)
                self._next = 0
            m = min(k, self._batch.n - self._next)
            parts.append(self._batch.rows(slice(self._next, self._next + m)))
            self._next += m
            k -= m
        return parts[0] if len(parts) == 1 else TerrainBatch.concat(parts)


# ----------------------------------------------------------------------
# NumPy SDF (reference twin of TerrainField.sdf)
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


# ----------------------------------------------------------------------
# Taichi side
# ----------------------------------------------------------------------
if ti is not None:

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
            err = self.capacity_error(batch)
            if err:
                raise ValueError(f"set_terrain: {err}")
            n = len(env_ids)
            if batch.n != n:
                raise ValueError(f"set_terrain: {batch.n} terrains for {n} env ids")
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
            f = np.float64 if self.h.dtype == ti.f64 else np.float32
            self._write(
                np.ascontiguousarray(env_ids, dtype=np.int32), h.astype(f), np.asarray(batch.x0, f),
                np.asarray(batch.dx, f), boxes.astype(f), batch.n_boxes.astype(np.int32), gaps.astype(f),
                batch.n_gaps.astype(np.int32), end.astype(f), hb.astype(f),
            )

        @ti.kernel
        def _write(self, ids: ti.types.ndarray(), h: ti.types.ndarray(), x0: ti.types.ndarray(),
                   dx: ti.types.ndarray(), boxes: ti.types.ndarray(), nb: ti.types.ndarray(),
                   gaps: ti.types.ndarray(), ng: ti.types.ndarray(), end: ti.types.ndarray(),
                   hb: ti.types.ndarray()):
            ti.loop_config(serialize=True)  # few rows: a parallel launch costs more than the copy
            for r in range(ids.shape[0]):
                e = ids[r]
                for i in range(self.n_samples):
                    self.h[e, i] = h[r, i]
                    self.hbound[e, i] = hb[r, i]
                self.x0[e] = x0[r]
                self.dx[e] = dx[r]
                for b in range(self.max_boxes):
                    self.boxes[e, b] = ti.Vector([boxes[r, b, 0], boxes[r, b, 1], boxes[r, b, 2], boxes[r, b, 3]])
                for g in range(self.max_gaps):
                    self.gaps[e, g] = ti.Vector([gaps[r, g, 0], gaps[r, g, 1], gaps[r, g, 2]])
                self.n_boxes[e] = nb[r]
                self.n_gaps[e] = ng[r]
                self.end_x[e] = end[r]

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
