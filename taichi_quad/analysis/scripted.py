"""Scripted gaits: a footfall pattern forced on the robot by open-loop joint targets, to measure
what a gait costs this robot without a policy that chose it.

Each leg follows one hip sweep and knee lift cycle, shifted by its touchdown phase: the pure
generator is :func:`taichi_quad.envs.prior.pattern_targets` (an env's gait prior uses it too).
:func:`run` drives a batch of envs on flat ground with one parameter set per env and measures
each with the evaluations' own gait metrics (``gait.batch_gait``: speed, Froude number, cost of
transport, the gait name the classifier gives the footfalls it sees).
"""
from typing import Dict, Sequence

import numpy as np

from ..envs.prior import pattern_targets  # noqa: F401  (the generator; an env's gait prior uses it too)
from . import gait as gait_mod
from .anticipation import step_alive

KEYS = ("freq", "duty", "hip_amp", "knee_amp")


def grid(patterns: Sequence[str], freqs, duties, hip_amps, knee_amps) -> Dict[str, np.ndarray]:
    """Every combination of the patterns (names of ``gait.PATTERNS``) and parameters, as arrays
    of one entry per combination: ``pattern`` (names), ``phases`` (n, 4) and :data:`KEYS`.  A
    duty of None takes the pattern's own."""
    unknown = [p for p in patterns if p not in gait_mod.PATTERNS]
    if unknown:
        raise ValueError(f"patterns: unknown {unknown}; known: {', '.join(gait_mod.PATTERNS)}")
    rows = []
    for p in patterns:
        ph, own = gait_mod.PATTERNS[p]
        for f in freqs:
            for d in duties:
                for h in hip_amps:
                    for k in knee_amps:
                        rows.append((p, ph, f, own if d is None else d, h, k))
    if not rows:
        raise ValueError("grid: no combination (an empty list of patterns or values)")
    p, ph, f, d, h, k = zip(*rows)
    return dict(pattern=np.array(p), phases=np.array(ph, float), freq=np.array(f, float), duty=np.array(d, float),
                hip_amp=np.array(h, float), knee_amp=np.array(k, float))


def run(params: Dict[str, np.ndarray], seconds: float = 12.0, settle_s: float = 3.0, seed: int = 0,
        progress=None) -> dict:
    """Drive one robot per entry of ``params`` (:func:`grid`) on flat ground for ``seconds``
    with its scripted targets (updated every policy step, 25 Hz), autoreset off: a robot that
    falls stays down.  Returns per robot ``fell`` and the gait of its time after ``settle_s``
    (``gait.batch_gait``'s per-episode dicts, None where it fell before 2 s of that were left),
    and the run's settings.  ``progress``: called with (step, steps)."""
    import taichi_quad as tq
    from ..envs.vector import ensure_taichi

    ensure_taichi()
    n = len(params["freq"])
    env = tq.QuadVecEnv(num_envs=n, rough=False, autoreset_mode="disabled")
    env.reset(seed=seed)
    env.set_course(tq.Terrain.from_primitives([tq.Flat(0.0)]))
    dt = env.config.model.step_dt
    steps = int(round(seconds / dt))
    contact, x, joints, power = [], [], [], []
    alive = np.ones(n, bool)
    length = np.full(n, steps)
    fell = np.zeros(n, bool)
    for t in range(steps):
        if not alive.any():
            break
        tg = pattern_targets(t * dt, params["phases"], params["freq"], params["duty"], params["hip_amp"],
                             params["knee_amp"])
        a = np.clip(env.targets_to_action(tg), -1.0, 1.0).astype(np.float32)
        _obs, _r, term, trunc, info = env.step(a) if alive.all() else step_alive(env, a, alive)
        st = env.state()
        contact.append(st["foot_contacts"].astype(bool) & alive[:, None])
        x.append(st["q"][:, 0].copy())
        joints.append(st["q"][:, 3:].copy())
        power.append(np.where(alive, np.asarray(info["power"], float), 0.0))
        ended = alive & (np.asarray(term) | np.asarray(trunc))
        fell |= ended & np.asarray(info["fell"], bool)
        length[ended] = t + 1
        alive &= ~ended
        if progress is not None:
            progress(t + 1, steps)
    ga = gait_mod.batch_gait_args(env.config.model, dt)
    per, _summary = gait_mod.batch_gait(np.array(contact), np.array(x), np.array(joints), np.array(power), length,
                                        settle_s=settle_s, **ga)
    env.close()
    return dict(fell=fell, steps=length, gait=per, seconds=seconds, settle_s=settle_s, policy_dt=dt,
                mass=float(ga["mass"]), leg_length=float(ga["leg_length"]))


def best_per_pattern(params: dict, result: dict, min_speed: float = 0.5, fast: float = 4.0) -> dict:
    """For each pattern: how many of its runs stayed up and moved forward at >= ``min_speed``
    m/s (``moving``), how many the classifier named as the pattern forced
    (``named_as_forced``), and the run of lowest cost of transport among the moving ones
    (``best``) and among those that also held the pattern (``best_held``): its parameters,
    speed, Froude number, cost of transport, stride CV, duty and the name it was given;
    ``best_held_fast``: the same among the held runs at >= ``fast`` m/s."""
    out = {}
    for p in dict.fromkeys(params["pattern"].tolist()):
        idx = np.nonzero(params["pattern"] == p)[0]
        moving = [i for i in idx if not result["fell"][i] and result["gait"][i] is not None
                  and result["gait"][i]["speed"] >= min_speed and np.isfinite(result["gait"][i]["cost_of_transport"])]
        held = [i for i in moving if result["gait"][i]["gait"] == p]
        named = sum(1 for i in idx if result["gait"][i] is not None and result["gait"][i]["gait"] == p)

        def cheapest(ids):
            if not ids:
                return None
            i = min(ids, key=lambda j: result["gait"][j]["cost_of_transport"])
            g = result["gait"][i]
            return dict({k: float(params[k][i]) for k in KEYS}, speed=g["speed"], froude=g["froude"],
                        cost_of_transport=g["cost_of_transport"], gait=g["gait"], stride_cv=g["stride_cv"],
                        duty_mean=g["duty_mean"])

        out[p] = dict(runs=int(len(idx)), moving=len(moving), named_as_forced=int(named), best=cheapest(moving),
                      best_held=cheapest(held),
                      best_held_fast=cheapest([i for i in held if result["gait"][i]["speed"] >= fast]))
    return out
