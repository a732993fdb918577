"""A gait prior: a periodic footfall pattern as open-loop joint targets, to which an env adds
the policy's action as a residual (``EnvConfig(gait_prior=...)``; after "Policies Modulating
Trajectory Generators", Iscen et al. 2018, without the modulation of the generator).

Each leg follows the same cycle, shifted by its touchdown phase (``analysis.gait.PATTERNS``:
Hildebrand's patterns in this robot's leg order, 0/1 front near/far, 2/3 rear near/far).  In a
cycle of ``1 / freq`` seconds the leg's phase theta runs 0 .. 1; theta = 0 is the touchdown:

* stance, theta in [0, duty): the hip sweeps from ``hip0 + hip_amp`` (forward) to
  ``hip0 - hip_amp`` as a half cosine, the knee at its stance angle: the foot pushes back;
* swing, theta in [duty, 1): the hip returns as a half cosine and the knee bends by up to
  ``knee_amp`` (a half sine) to lift the foot.

The stance angles are the env's start stance (``DEFAULT_STANCE``).  ``analysis/scripted_gaits.py``
forces these patterns without a policy (``taichi_quad.analysis.scripted``).
"""
import numpy as np

from ..analysis.gait import PATTERNS
from ..config import DEFAULT_STANCE


def prior_pattern(name: str):
    """The touchdown phases (4,) and own duty factor of the pattern ``name`` (a key of
    ``PATTERNS``; underscores may stand for its spaces, ``transverse_gallop``)."""
    key = str(name).replace("_", " ")
    if key not in PATTERNS:
        raise ValueError(f"gait_prior: unknown pattern {name!r}; known: {', '.join(PATTERNS)} (or '' for none)")
    phases, duty = PATTERNS[key]
    return np.asarray(phases, float), float(duty)


def pattern_phase(t, phases, freq) -> np.ndarray:
    """Each leg's phase theta in [0, 1) (n, 4) at time ``t`` (s; a number, or one per robot
    (n,)): 0 at its touchdown, ``phases`` (n, 4) its touchdown phases (cycles), ``freq`` (n,) Hz."""
    phases = np.atleast_2d(np.asarray(phases, float))
    freq = np.asarray(freq, float).reshape(-1, 1)
    t = np.asarray(t, float).reshape(-1, 1)
    return np.mod(freq * t - phases, 1.0)


def _check_cycle(freq, duty) -> None:
    if np.any(np.asarray(freq, float) <= 0) or np.any((np.asarray(duty) <= 0) | (np.asarray(duty) >= 1)):
        raise ValueError("freq: must be > 0; duty: must be in (0, 1)")


def pattern_stance(t, phases, freq, duty) -> np.ndarray:
    """Which legs (n, 4) the pattern has in stance at time ``t``: theta < ``duty`` (n,)."""
    duty = np.asarray(duty, float).reshape(-1, 1)
    _check_cycle(freq, duty)
    return pattern_phase(t, phases, freq) < duty


def pattern_targets(t, phases, freq, duty, hip_amp, knee_amp, stance=DEFAULT_STANCE) -> np.ndarray:
    """Joint targets (n, 8) at time ``t`` (s; a number, or one per robot (n,)) of n robots:
    ``phases`` (n, 4) touchdown phases (cycles), ``freq`` (n,) stride frequency (Hz), ``duty``
    (n,) stance fraction in (0, 1), ``hip_amp`` (n,) and ``knee_amp`` (n,) (rad).  Order: hip,
    knee of leg 0, 1, 2, 3."""
    phases = np.atleast_2d(np.asarray(phases, float))
    freq, duty, hip_amp, knee_amp = (np.asarray(v, float).reshape(-1, 1) for v in (freq, duty, hip_amp, knee_amp))
    _check_cycle(freq, duty)
    theta = pattern_phase(t, phases, freq)  # (n, 4)
    stance_part = theta < duty
    u_st = np.clip(theta / duty, 0.0, 1.0)
    u_sw = np.clip((theta - duty) / (1.0 - duty), 0.0, 1.0)
    hip = np.where(stance_part, hip_amp * np.cos(np.pi * u_st), -hip_amp * np.cos(np.pi * u_sw)) + stance[0]
    knee = stance[1] - np.where(stance_part, 0.0, knee_amp * np.sin(np.pi * u_sw))
    out = np.empty((theta.shape[0], 8))
    out[:, 0::2] = hip
    out[:, 1::2] = knee
    return out
