"""Random courses (paper section 4.2): the course description and its vectorised generator.

:class:`CourseConfig` holds every size the paper leaves open (our choices); :func:`generate_courses`
draws ``n`` independent courses as one :class:`~taichi_quad.terrain.TerrainBatch`;
:class:`CoursePool` hands out fresh courses without generation cost per reset.

Named presets (:data:`COURSES`, :func:`course_config`):

* ``default``: the paper-sized course of ``TaichiQuad-v0`` (gaps 1.5-4 m, stumps 0.5-2 m);
* ``challenging``: the course of ``TaichiQuadChallenging-v0``, obstacles sized so that the robot has to
  see them (gaps 3-7 m against a 9.1 m body, stumps 1.5-3 m against a knee ~1.7 m above the
  ground); docs/challenging.md says how the ranges were chosen.

A course can also be drawn at a *difficulty level* in [0, 1] (the terrain curriculum): the
obstacle size ranges are interpolated from ``easy_*`` (level 0) to the config's own (level 1).
"""
import dataclasses
from dataclasses import dataclass
from typing import Optional

import numpy as np

from .terrain import TerrainBatch


def _finite_nonnegative(name: str, v) -> float:
    """``v`` as a float, or a ``ValueError`` naming ``name`` unless it is a finite number >= 0."""
    if isinstance(v, bool) or not isinstance(v, (int, float, np.number)) or not (np.isfinite(v) and v >= 0):
        raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
    return float(v)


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
    # level-0 ranges of the terrain curriculum (``generate_courses(..., level=...)``); the
    # config's own ranges are level 1.  None: the same as level 1.
    easy_gap_width: Optional[tuple] = None
    easy_stump_height: Optional[tuple] = None
    # a course family's difficulty d (None: draw from the ranges above, as the default and
    # challenging presets do): gap widths and stump heights are drawn from easy + d (hard -
    # easy), the easy_* ranges at d = 0 and gap_width / stump_height at d = 1, extrapolated
    # beyond 1 (ranges_at_difficulty); the curriculum's levels then run from 0 to d
    difficulty: Optional[float] = None
    # m: each obstacle's centre moves by a uniform draw in [-spacing_jitter, +spacing_jitter]
    spacing_jitter: float = 0.0

    def __post_init__(self):
        for name in ("gap_width", "stump_height", "stump_width", "easy_gap_width", "easy_stump_height"):
            v = getattr(self, name)
            if v is None:
                continue
            v = tuple(float(x) for x in v)
            if len(v) != 2 or not (np.all(np.isfinite(v)) and 0 < v[0] <= v[1]):
                raise ValueError(f"{name}: expected a range (lo, hi) with 0 < lo <= hi, got {getattr(self, name)!r}")
            setattr(self, name, v)
        if not 0.0 <= self.p_gap <= 1.0:
            raise ValueError(f"p_gap: must be in [0, 1], got {self.p_gap!r}")
        if not isinstance(self.n_obstacles, int) or self.n_obstacles < 0:
            raise ValueError(f"n_obstacles: must be an integer >= 0, got {self.n_obstacles!r}")
        if self.difficulty is not None:
            self.difficulty = _finite_nonnegative("difficulty", self.difficulty)
        self.spacing_jitter = _finite_nonnegative("spacing_jitter", self.spacing_jitter)
        if self.n_obstacles >= 2:
            # every obstacle is levelled over its width + flat_margin on each side: the widest
            # two, each moved toward the other by the jitter, must still leave ground between
            spacing = (self.last_obstacle - self.first_obstacle) / (self.n_obstacles - 1)
            (_g0, g1), _s = self.ranges_at_difficulty(self.difficulty) if self.difficulty is not None else \
                (self.gap_width, self.stump_height)
            widest = max(g1, self.stump_width[1]) + 2 * self.flat_margin
            if spacing - 2 * self.spacing_jitter - widest <= 0:
                raise ValueError(
                    f"these ranges leave no ground between obstacles: {self.n_obstacles} obstacles "
                    f"{spacing:.1f} m apart, each up to {widest:.1f} m with its flat margins, moved up to "
                    f"{self.spacing_jitter:.1f} m (fewer obstacles, narrower gaps or less jitter)")

    def replace(self, **changes) -> "CourseConfig":
        return dataclasses.replace(self, **changes)

    def ranges_at(self, level):
        """(gap_width lo, hi), (stump_height lo, hi) at difficulty ``level`` (array in [0, 1])."""
        level = np.clip(np.asarray(level, dtype=np.float64), 0.0, 1.0)
        out = []
        for hard, easy in ((self.gap_width, self.easy_gap_width), (self.stump_height, self.easy_stump_height)):
            easy = hard if easy is None else easy
            out.append((easy[0] + level * (hard[0] - easy[0]), easy[1] + level * (hard[1] - easy[1])))
        return out

    def ranges_at_difficulty(self, d):
        """(gap_width lo, hi), (stump_height lo, hi) at difficulty ``d`` (a number or array >= 0):
        easy + d (hard - easy), extrapolated beyond d = 1 (each bound kept >= 0.05 m)."""
        d = np.asarray(d, dtype=np.float64)
        out = []
        for hard, easy in ((self.gap_width, self.easy_gap_width), (self.stump_height, self.easy_stump_height)):
            easy = hard if easy is None else easy
            out.append(tuple(np.maximum(0.05, e + d * (h - e)) for e, h in zip(easy, hard)))
        return out

    @property
    def n_samples(self) -> int:
        return int(np.ceil((self.lead + self.length + self.tail) / self.dx)) + 1

    @property
    def obstacle_centres(self) -> np.ndarray:
        if self.n_obstacles == 1:
            return np.array([self.first_obstacle])
        return np.linspace(self.first_obstacle, self.last_obstacle, self.n_obstacles)


def generate_courses(n: int, rng: np.random.Generator, cfg: CourseConfig = CourseConfig(), level=None) -> TerrainBatch:
    """``n`` independent random courses, vectorised over envs.  ``level`` (a number or (n,)
    array in [0, 1]; None = 1) draws gap widths and stump heights from the curriculum's
    interpolated ranges (:meth:`CourseConfig.ranges_at`)."""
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
    if cfg.difficulty is not None:  # a course family: the level scales its difficulty
        d = cfg.difficulty * (1.0 if level is None else np.clip(np.broadcast_to(level, (n,)), 0.0, 1.0))
        (g0, g1), (s0, s1) = cfg.ranges_at_difficulty(np.broadcast_to(d, (n,))[:, None])
        gw = g0 + (g1 - g0) * rng.uniform(size=(n, k))
        sh = s0 + (s1 - s0) * rng.uniform(size=(n, k))
    elif level is None:
        gw = rng.uniform(*cfg.gap_width, size=(n, k))
        sh = rng.uniform(*cfg.stump_height, size=(n, k))
    else:
        (g0, g1), (s0, s1) = cfg.ranges_at(np.broadcast_to(level, (n,))[:, None])
        gw = g0 + (g1 - g0) * rng.uniform(size=(n, k))
        sh = s0 + (s1 - s0) * rng.uniform(size=(n, k))
    sw = rng.uniform(*cfg.stump_width, size=(n, k))
    # each env's obstacle centres (n, k): the preset's, moved by the jitter (no draw without one)
    at = np.broadcast_to(centres, (n, k)).astype(np.float64)
    if cfg.spacing_jitter > 0:
        at = at + rng.uniform(-cfg.spacing_jitter, cfg.spacing_jitter, size=(n, k))
    rows = np.arange(n)
    boxes = np.zeros((n, max(k, 1), 4))
    gaps = np.zeros((n, max(k, 1), 3))
    n_boxes = np.zeros(n, dtype=np.int32)
    n_gaps = np.zeros(n, dtype=np.int32)
    for j in range(k):
        c = at[:, j]
        half = np.where(is_gap[:, j], gw[:, j], sw[:, j]) / 2
        # level the ground around the obstacle so its size means what it says
        lo, hi = c - half - cfg.flat_margin, c + half + cfg.flat_margin
        sel = (xs >= lo[:, None]) & (xs <= hi[:, None])
        ic = np.clip(np.searchsorted(xs, c), 0, ns - 1)
        level = heights[rows, ic].copy()
        heights = np.where(sel, level[:, None], heights)
        g = np.nonzero(is_gap[:, j])[0]
        gaps[g, n_gaps[g]] = np.stack([c[g] - half[g], c[g] + half[g], level[g] - cfg.gap_depth], -1)
        n_gaps[g] += 1
        b = np.nonzero(~is_gap[:, j])[0]
        boxes[b, n_boxes[b]] = np.stack([c[b] - half[b], c[b] + half[b], level[b] - 2.0, level[b] + sh[b, j]], -1)
        n_boxes[b] += 1
    return TerrainBatch(
        heights=heights, x0=np.full(n, -cfg.lead), dx=np.full(n, cfg.dx), boxes=boxes, n_boxes=n_boxes,
        gaps=gaps, n_gaps=n_gaps, end_x=np.full(n, cfg.length),
    )


class CoursePool:
    """Fresh random courses handed out without generation cost per reset: courses are
    generated ``size`` at a time (vectorised) and each one is used once.  ``level``: the
    curriculum difficulty the pool's courses are drawn at (None: the config's own ranges)."""

    def __init__(self, rng: np.random.Generator, cfg: CourseConfig = None, size: int = 256, level=None):
        self.rng = rng
        self.cfg = cfg if cfg is not None else CourseConfig()
        self.size = int(size)
        self.level = level
        self._batch = None
        self._next = 0
        self._tables = {}  # TerrainField.table_key() -> tables of the current batch

    def take(self, k: int) -> TerrainBatch:
        """The next ``k`` fresh courses."""
        parts = [batch.rows(sel) for batch, sel in self.take_parts(k)]
        return parts[0] if len(parts) == 1 else TerrainBatch.concat(parts)

    def take_parts(self, k: int):
        """The next ``k`` fresh courses as (pool batch, slice) pieces (more than one where a
        new batch had to be generated).  The pool batches are the pool's own: read, not write."""
        parts = []
        while k > 0:
            if self._batch is None or self._next >= self._batch.n:
                self._batch = generate_courses(max(self.size, k), self.rng, self.cfg, level=self.level)
                self._next = 0
                self._tables = {}
            m = min(k, self._batch.n - self._next)
            parts.append((self._batch, slice(self._next, self._next + m)))
            self._next += m
            k -= m
        return parts

    def tables(self, field, batch: TerrainBatch, sel: slice) -> list:
        """``field.tables(batch.rows(sel))``: for the pool's current batch sliced from tables
        computed once per batch and field layout (:meth:`TerrainField.table_key`); for the
        rows left of an older batch (a take that crossed a refill) computed for those rows."""
        if batch is not self._batch:
            return field.tables(batch.rows(sel))
        key = field.table_key()
        if key not in self._tables:
            self._tables[key] = field.tables(batch)
        return [t[sel] for t in self._tables[key]]


# The named presets.  ``challenging``: see docs/challenging.md for the calibration.
COURSES = {
    "default": CourseConfig(),
    "challenging": CourseConfig(gap_width=(3.0, 7.0), stump_height=(1.5, 3.0), easy_gap_width=(1.5, 4.0),
                                easy_stump_height=(0.5, 2.0)),
    # a family with one difficulty knob (course.difficulty, default 1; docs/challenging.md,
    # "The vision course"): at d = 0 the default course's sizes, at d = 1 gaps up to beyond the
    # hip spacing (8.1 m) and stumps up to above the body's underside (4.7 m), d > 1
    # extrapolated; 4 obstacles, 20 m apart, each moved up to 1.5 m
    "vision": CourseConfig(difficulty=1.0, easy_gap_width=(1.5, 4.0), easy_stump_height=(0.5, 2.0),
                           gap_width=(5.0, 9.0), stump_height=(2.5, 5.0), n_obstacles=4, spacing_jitter=1.5),
}


def course_config(course="default", **overrides) -> CourseConfig:
    """The :class:`CourseConfig` of preset ``course`` (a name of :data:`COURSES`, or a
    CourseConfig), with field overrides."""
    if isinstance(course, CourseConfig):
        base = course
    elif course in COURSES:
        base = COURSES[course]
    else:
        raise ValueError(f"course: expected one of {', '.join(COURSES)} or a CourseConfig, got {course!r}")
    return dataclasses.replace(base, **overrides)


def parse_course_kw(text: str) -> dict:
    """``"gap_width=7,9,n_obstacles=3"`` -> ``{"gap_width": (7.0, 9.0), "n_obstacles": 3}``: keys
    of :class:`CourseConfig`, a range field (``gap_width``, ``stump_height``, ...) taking two
    numbers and every other field one; a value without a key continues the range before it.
    Unknown keys and malformed values are a ``ValueError`` naming them."""
    known = {f.name: f for f in dataclasses.fields(CourseConfig)}
    ranges = {n for n, f in known.items() if "tuple" in str(f.type)}
    items, key = {}, None
    for tok in filter(None, (t.strip() for t in str(text).split(","))):
        if "=" in tok:
            key, val = (t.strip() for t in tok.split("=", 1))
            if key not in known:
                raise ValueError(f"course_kw: unknown key {key!r}; known: {', '.join(sorted(known))}")
            if key in items:
                raise ValueError(f"course_kw: {key!r} given twice")
            items[key] = [val]
        elif key is None:
            raise ValueError(f"course_kw: expected key=value, got {tok!r}")
        else:
            items[key].append(tok)
    out = {}
    for k, vals in items.items():
        want = 2 if k in ranges else 1
        if len(vals) != want:
            raise ValueError(f"course_kw: {k} takes {'a range lo,hi' if want == 2 else 'one value'}, got {','.join(vals)!r}")
        try:
            if k in ranges:
                out[k] = tuple(float(v) for v in vals)
            elif known[k].type in (bool, "bool"):
                if vals[0].lower() not in ("true", "false"):
                    raise ValueError
                out[k] = vals[0].lower() == "true"
            elif known[k].type in (int, "int"):
                out[k] = int(vals[0])
            else:
                out[k] = float(vals[0])
        except ValueError:
            raise ValueError(f"course_kw: {k}={','.join(vals)!r} is not a {known[k].type}") from None
    return out
