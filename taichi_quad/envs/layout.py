"""The 44-D observation layout, defined once (SPEC.md "Observation").

``OBS_LAYOUT`` maps a block name to its slice; ``OBS_NAMES`` names every one of the 44
entries.  All entries are float32, in SI units except the contact flags (0/1) and the LiDAR
(distance / range in [0, 1])::

    0:4    body: pitch (rad), pitch rate (rad/s), vx (m/s), vy (m/s)
    4:20   joints hip0, knee0, hip1, ..., knee3: angle (rad), velocity (rad/s), interleaved
    20:24  lower-leg ground contact flags of legs 0..3
    24:44  LiDAR: 20 rays from the body, forward-down, distance / range
"""
from collections import OrderedDict

from ..config import JOINT_NAMES, N_LEGS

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

# finer views used by plots and normalisation
JOINT_ANGLES = slice(4, 20, 2)
JOINT_VELOCITIES = slice(5, 20, 2)


def obs_index(name: str) -> int:
    """Index of a named entry, e.g. ``obs_index("knee2_angle")``."""
    return OBS_NAMES.index(name)
