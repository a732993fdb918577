"""A fast headless renderer: NumPy rasterisation of one env (terrain, obstacles, links, LiDAR)."""
import numpy as np

from ..config import LidarConfig
from ..lidar import ray_endpoints
from ..model import Model
from ..terrain import Terrain

SKY = np.array([235, 242, 250], np.uint8)
GROUND = np.array([181, 162, 122], np.uint8)
STUMP = np.array([122, 92, 58], np.uint8)
BODY = np.array([40, 110, 180], np.uint8)
NEAR_LEG = np.array([30, 80, 150], np.uint8)
FAR_LEG = np.array([120, 160, 205], np.uint8)
RAY_HIT = np.array([215, 60, 50], np.uint8)
RAY_MISS = np.array([170, 170, 170], np.uint8)
END_LINE = np.array([40, 160, 60], np.uint8)


class Renderer:
    """Draws one env at ``width x height`` pixels; the camera follows the body.

    ``view_width``: metres of terrain across the image; the vertical scale is the same.
    """

    def __init__(self, width: int = 600, height: int = 400, view_width: float = 40.0, behind: float = 12.0):
        if width < 16 or height < 16:
            raise ValueError("width/height: at least 16 pixels")
        self.w, self.h = int(width), int(height)
        self.ppm = self.w / view_width  # pixels per metre
        self.behind = behind
        self._cols = np.arange(self.w) + 0.5
        self._rows = np.arange(self.h) + 0.5

    def render(self, terrain: Terrain, model: Model, q, lidar=None, lidar_config: LidarConfig = None) -> np.ndarray:
        q = np.asarray(q, dtype=np.float64)
        x_left = q[0] - self.behind
        ground_here = float(terrain.ground_height(np.array([q[0]]))[0])
        y_bottom = ground_here - 0.3 * self.h / self.ppm
        img = np.empty((self.h, self.w, 3), np.uint8)
        img[:] = SKY
        xs = x_left + self._cols / self.ppm  # world x of each column
        ys = y_bottom + (self.h - self._rows) / self.ppm  # world y of each row (row 0 = top)
        hcol = terrain.ground_height(xs)
        for gx0, gx1, bottom in terrain.gaps:
            hcol = np.where((xs > gx0) & (xs < gx1), bottom, hcol)
        img[ys[:, None] < hcol[None, :]] = GROUND
        for bx0, bx1, by0, by1 in terrain.boxes:
            c0, c1 = self._col(bx0, x_left), self._col(bx1, x_left)
            r0, r1 = self._row(by1, y_bottom), self._row(by0, y_bottom)
            if c1 > 0 and c0 < self.w and r1 > 0 and r0 < self.h:
                img[max(r0, 0):min(r1, self.h), max(c0, 0):min(c1, self.w)] = STUMP
        if np.isfinite(terrain.end_x):
            c = self._col(terrain.end_x, x_left)
            if 0 <= c < self.w:
                img[:, max(c - 1, 0):c + 1] = END_LINE
        fk = model.forward_kinematics(q)
        to_px = lambda p: np.array([(p[0] - x_left) * self.ppm, self.h - (p[1] - y_bottom) * self.ppm])  # noqa: E731
        if lidar is not None and lidar_config is not None:
            self._rays(img, q, np.asarray(lidar), lidar_config, to_px)
        lw_near = max(2.0, 0.22 * self.ppm)
        for leg in (1, 3):  # far legs behind the body
            self._leg(img, fk, leg, to_px, FAR_LEG, 0.8 * lw_near)
        self._polygon(img, np.array([to_px(p) for p in fk["body_corners"][0]]), BODY)
        for leg in (0, 2):
            self._leg(img, fk, leg, to_px, NEAR_LEG, lw_near)
        return img

    # ---- helpers ----
    def _col(self, x, x_left):
        return int(round((x - x_left) * self.ppm))

    def _row(self, y, y_bottom):
        return int(round(self.h - (y - y_bottom) * self.ppm))

    def _leg(self, img, fk, leg, to_px, color, width):
        pts = [to_px(fk[k][0, leg]) for k in ("hip", "knee", "foot")]
        self._segment(img, pts[0], pts[1], width, color)
        self._segment(img, pts[1], pts[2], width, color)

    def _segment(self, img, a, b, width, color):
        r = width / 2
        lo = np.floor(np.minimum(a, b) - r).astype(int)
        hi = np.ceil(np.maximum(a, b) + r).astype(int)
        c0, c1 = max(lo[0], 0), min(hi[0], self.w)
        r0, r1 = max(lo[1], 0), min(hi[1], self.h)
        if c0 >= c1 or r0 >= r1:
            return
        X, Y = np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)
        d = b - a
        L2 = max(float(d @ d), 1e-12)
        t = np.clip(((X - a[0]) * d[0] + (Y - a[1]) * d[1]) / L2, 0, 1)
        dist2 = (X - a[0] - t * d[0]) ** 2 + (Y - a[1] - t * d[1]) ** 2
        img[r0:r1, c0:c1][dist2 <= r * r] = color

    def _polygon(self, img, P, color):
        lo = np.floor(P.min(0)).astype(int)
        hi = np.ceil(P.max(0)).astype(int)
        c0, c1 = max(lo[0], 0), min(hi[0], self.w)
        r0, r1 = max(lo[1], 0), min(hi[1], self.h)
        if c0 >= c1 or r0 >= r1:
            return
        X, Y = np.meshgrid(np.arange(c0, c1) + 0.5, np.arange(r0, r1) + 0.5)
        inside = np.ones(X.shape, bool)
        n = len(P)
        area = sum(P[i, 0] * P[(i + 1) % n, 1] - P[(i + 1) % n, 0] * P[i, 1] for i in range(n))
        sgn = 1.0 if area > 0 else -1.0
        for i in range(n):
            a, b = P[i], P[(i + 1) % n]
            inside &= sgn * ((b[0] - a[0]) * (Y - a[1]) - (b[1] - a[1]) * (X - a[0])) >= 0
        img[r0:r1, c0:c1][inside] = color

    def _rays(self, img, q, lidar, lc, to_px):
        o, ends = ray_endpoints(q, lidar, lc)
        n = max(2, int(lc.max_range * self.ppm))
        t = np.linspace(0.0, 1.0, n)
        for end, frac in zip(ends, lidar):
            px = to_px(o[:, None] + np.outer(end - o, t))
            cols = px[0].astype(int)
            rows = px[1].astype(int)
            ok = (cols >= 0) & (cols < self.w) & (rows >= 0) & (rows < self.h)
            img[rows[ok], cols[ok]] = RAY_HIT if frac < 1.0 else RAY_MISS
