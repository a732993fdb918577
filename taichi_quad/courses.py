"""Random courses (paper section 4.2): the course description and its vectorised generator.

:class:`CourseConfig` holds every size the paper leaves open (our choices); :func:`generate_courses`
draws ``n`` independent courses as one :class:`~taichi_quad.terrain.TerrainBatch`;
:class:`CoursePool` hands out fresh courses without generation cost per reset.
"""
from dataclasses import dataclass

import numpy as np

from .terrain import TerrainBatch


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


class CoursePool:
    """Fresh random courses handed out without generation cost per reset: courses are
    generated ``size`` at a time (vectorised) and each one is used once."""

    def __init__(self, rng: np.random.Generator, cfg: CourseConfig = None, size: int = 256):
        self.rng = rng
        self.cfg = cfg if cfg is not None else CourseConfig()
        self.size = int(size)
        self._batch = None
        self._next = 0

    def take(self, k: int) -> TerrainBatch:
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
