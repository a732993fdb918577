"""Matplotlib drawing of a scene: terrain, obstacles, robot links, LiDAR rays (for examples,
analysis and figures; the env's fast renderer lives elsewhere)."""
import numpy as np

from .lidar import ray_endpoints
from .model import Model
from .terrain import GAP_TOP, Terrain


def terrain_polygon(terrain: Terrain, x_min: float, x_max: float, floor: float):
    """Outline of the heightfield between x_min and x_max (gaps drawn separately)."""
    xs = terrain.x0 + terrain.dx * np.arange(len(terrain.heights))
    keep = (xs >= x_min) & (xs <= x_max)
    xs_in = np.concatenate([[x_min], xs[keep], [x_max]])
    ys = terrain.ground_height(xs_in)
    return np.concatenate([xs_in, [x_max, x_min]]), np.concatenate([ys, [floor, floor]])


def draw_scene(ax, terrain: Terrain, model: Model, q=None, lidar=None, lidar_config=None, x_range=None,
               robot_color="tab:blue", alpha=1.0, draw_terrain=True):
    """Draw one env.  ``q``: (11,) state; ``lidar``: (n_rays,) normalised distances."""
    import matplotlib.patches as mpatches

    if x_range is None:
        cx = 0.0 if q is None else float(q[0])
        x_range = (cx - 12, cx + 25)
    x0, x1 = x_range
    if draw_terrain:
        floor = float(np.min(terrain.heights)) - 10.0
        px, py = terrain_polygon(terrain, x0, x1, floor)
        ax.fill(px, py, color="#b5a27a", lw=0)
        ax.plot(px[:-2], py[:-2], color="#5d4d2b", lw=1.0)
        for gx0, gx1, bottom in terrain.gaps:
            if gx1 > x0 and gx0 < x1:
                top = float(np.max(terrain.ground_height(np.array([gx0, gx1])))) + 1
                ax.add_patch(mpatches.Rectangle((gx0, bottom), gx1 - gx0, min(GAP_TOP, top - bottom),
                                                color="white", lw=0, zorder=2))
                ax.add_patch(mpatches.Rectangle((gx0, floor), gx1 - gx0, bottom - floor, color="#b5a27a", lw=0, zorder=2))
        for bx0, bx1, by0, by1 in terrain.boxes:
            if bx1 > x0 and bx0 < x1:
                ax.add_patch(mpatches.Rectangle((bx0, by0), bx1 - bx0, by1 - by0, color="#7a5c3a", lw=0, zorder=3))
        if np.isfinite(terrain.end_x) and x0 < terrain.end_x < x1:
            ax.axvline(terrain.end_x, color="tab:green", ls="--", lw=1)
    if q is not None:
        q = np.asarray(q, dtype=float)
        fk = model.forward_kinematics(q)
        if lidar is not None and lidar_config is not None:
            o, ends = ray_endpoints(q, lidar, lidar_config)
            for end, frac in zip(ends, lidar):
                ax.plot([o[0], end[0]], [o[1], end[1]], color="tab:red" if frac < 1 else "0.7", lw=0.6,
                        alpha=0.8 * alpha, zorder=4)
        body = np.vstack([fk["body_corners"][0], fk["body_corners"][0][:1]])
        ax.fill(body[:, 0], body[:, 1], color=robot_color, alpha=0.85 * alpha, zorder=5)
        for leg, shade in zip(range(4), (1.0, 0.6, 1.0, 0.6)):  # far legs lighter
            pts = np.stack([fk["hip"][0, leg], fk["knee"][0, leg], fk["foot"][0, leg]])
            ax.plot(pts[:, 0], pts[:, 1], color=robot_color, lw=3 if shade == 1.0 else 2, alpha=shade * alpha,
                    solid_capstyle="round", zorder=6 if shade == 1.0 else 4)
    ax.set_xlim(x0, x1)
    ax.set_aspect("equal")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
