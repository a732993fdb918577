"""The 44-D observation layout, defined once (the paper's order; docs/paper.md).

``OBS_LAYOUT`` maps a block name to its slice; ``OBS_NAMES`` names every one of the 44
entries.  All entries are float32, in SI units except the contact flags (0/1) and the LiDAR
(distance / range in [0, 1])::

    0:4    body: pitch (rad), pitch rate (rad/s), vx (m/s), vy (m/s)
    4:20   joints hip0, knee0, hip1, ..., knee3: angle (rad), velocity (rad/s), interleaved
    20:24  lower-leg ground contact flags of legs 0..3
    24:44  LiDAR: 20 rays from the body, forward-down, distance / range

and the 8-D action (one position target per joint in [-1, 1], mapped onto the joint limits by
:func:`action_to_targets`).
"""
from collections import OrderedDict

import numpy as np

from ..config import JOINT_NAMES, N_JOINTS, N_LEGS

N_RAYS = 20

OBS_LAYOUT = OrderedDict(
    body=slice(0, 4),
    joints=slice(4, 20),
    contacts=slice(20, 24),
    lidar=slice(24, 24 + N_RAYS),
)
OBS_DIM = 24 + N_RAYS

OBS_NAMES = (
    ("pitch", "pitch_rate", "vx", "vy")
    + tuple(f"{j}_{q}" for j in JOINT_NAMES for q in ("angle", "velocity"))
    + tuple(f"contact{k}" for k in range(N_LEGS))
    + tuple(f"lidar{r}" for r in range(N_RAYS))
)
assert len(OBS_NAMES) == OBS_DIM

ACTION_DIM = N_JOINTS  # one position target per joint, in JOINT_NAMES order
ACTION_NAMES = JOINT_NAMES


def obs_index(name: str) -> int:
    """Index of a named entry, e.g. ``obs_index("knee2_angle")``."""
    return OBS_NAMES.index(name)


def action_to_targets(actions, lower, upper) -> np.ndarray:
    """Joint position targets for actions in [-1, 1], mapped affinely onto the joint limits
    ``lower``, ``upper`` (8 each): target = lower + (a + 1) / 2 (upper - lower)."""
    lower, upper = np.asarray(lower), np.asarray(upper)
    return lower + 0.5 * (np.asarray(actions) + 1.0) * (upper - lower)


def targets_to_action(targets, lower, upper) -> np.ndarray:
    """The inverse of :func:`action_to_targets`."""
    lower, upper = np.asarray(lower), np.asarray(upper)
    return 2 * (np.asarray(targets) - lower) / (upper - lower) - 1

# m ahead of the body's front face (the LiDAR's origin): where a privileged observation
# (EnvConfig.privileged) samples the terrain's height, one point per LiDAR slot
PRIVILEGED_AHEAD = np.linspace(1.0, 20.0, 20)


# EnvConfig(privileged_points="obstacles"): the LiDAR's 20 slots hold the next 4 obstacles that
# end ahead of the body's hind face, 4 numbers each (stump 1 / gap 0; near and far edge from the
# hind face; the base's height above the stump's top or a gap's landing), then the base's height
# above the surface at 4 points under the body, at these fractions of its half length
PRIVILEGED_OBSTACLES = 4
PRIVILEGED_UNDER = np.array([-1.0, -1.0 / 3.0, 1.0 / 3.0, 1.0])


def privileged_footprint(lidar, height: float) -> np.ndarray:
    """(n_rays,) m ahead of the LiDAR's origin where its rays, level body, meet flat ground
    ``height`` below the origin; a ray that reaches no ground within its range gives the
    horizontal distance of its end.  The points of ``EnvConfig(privileged_points="lidar")``."""
    if not (np.isfinite(height) and height > 0):
        raise ValueError(f"height: the LiDAR's origin must be above the ground, got {height!r}")
    down = -np.deg2rad(np.linspace(lidar.angle_min, lidar.angle_max, lidar.n_rays))  # > 0: below level
    reach = lidar.max_range * np.sin(down)
    with np.errstate(divide="ignore"):
        hit = height / np.tan(down)
    return np.where((down > 0) & (reach >= height), hit, lidar.max_range * np.cos(down))
