"""Gait analysis of a recorded episode: pure functions of arrays, no plotting.

``d`` below is a rollout dict (:func:`taichi_quad.analysis.rollout.collect`): ``t`` (T+1,),
``q`` (T+1, 11), ``contact_frac`` (T, 4), ``torque``, ``joint_acc`` (T, 8), the terrain fields,
``step_dt``.  Contacts are per policy step (T, 4) booleans, legs 0/1 front near/far, 2/3 rear
near/far.
"""
import numpy as np

from ..config import N_JOINTS

# ----------------------------------------------------------------------
def stance_intervals(contact, t):
    """[(t_start, t_end), ...] of the runs where ``contact`` (T,) is true."""
    c = np.asarray(contact, bool).astype(int)
    edges = np.diff(np.concatenate([[0], c, [0]]))
    starts, ends = np.nonzero(edges == 1)[0], np.nonzero(edges == -1)[0]
    dt = t[1] - t[0] if len(t) > 1 else 1.0
    return [(t[s], t[e - 1] + dt) for s, e in zip(starts, ends)]


def gait_stats(contact, dt, duty=None):
    """Stride period (s), duty factor per leg and touchdown phase of each leg relative to leg 0
    (cycles in [0, 1)), from per-step foot contacts (T, 4).  ``duty`` defaults to the fraction
    of steps in contact.  NaN where there are too few strides."""
    c = np.asarray(contact, bool)
    td = [np.nonzero(np.diff(c[:, k].astype(int)) == 1)[0] + 1 for k in range(c.shape[1])]
    duty = c.mean(0) if duty is None else np.asarray(duty)
    periods = [np.median(np.diff(x)) * dt for x in td if len(x) >= 3]
    if len(td[0]) < 3 or not periods:
        return dict(period=np.nan, duty=duty, phase=np.full(c.shape[1], np.nan), n_strides=len(td[0]), stride_cv=np.nan)
    period = float(np.median(periods))
    iv = np.concatenate([np.diff(x) * dt for x in td if len(x) >= 3])
    stride_cv = float(np.std(iv) / np.mean(iv))  # 0 for a perfectly regular gait
    phase = np.zeros(c.shape[1])
    for k in range(1, c.shape[1]):
        if len(td[k]) == 0:
            phase[k] = np.nan
            continue
        # each touchdown of leg k against the latest touchdown of leg 0 before it
        rel = []
        for i in td[k]:
            prev = td[0][td[0] <= i]
            if len(prev):
                rel.append(((i - prev[-1]) * dt / period) % 1.0)
        ang = 2 * np.pi * np.array(rel)
        phase[k] = (np.angle(np.mean(np.exp(1j * ang))) / (2 * np.pi)) % 1.0 if rel else np.nan
    return dict(period=period, duty=duty, phase=phase, n_strides=len(td[0]), stride_cv=stride_cv)


G = 9.81  # m/s^2, the default; evaluations pass the simulator's own (ModelConfig.gravity: 10)


def touchdowns(contact) -> list:
    """Per leg, the step indices where its contact rises (T, n_legs) -> [array, ...]."""
    c = np.asarray(contact, bool)
    return [np.nonzero(np.diff(c[:, k].astype(int)) == 1)[0] + 1 for k in range(c.shape[1])]


def leg_metrics(contact, dt, foot_x=None) -> dict:
    """Per leg, over its complete strides (touchdown to next touchdown): ``duty`` (stance share of
    those strides), ``period`` (median stride time, s), ``stride_cv`` (std / mean of the stride
    times: 0 for a regular gait), ``stride_length`` (median distance the foot's touchdown point
    moved per stride, m; needs ``foot_x`` (T, n_legs)) and ``strides``.  NaN for a leg with fewer
    than 2 complete strides."""
    c = np.asarray(contact, bool)
    n_legs = c.shape[1]
    out = {k: np.full(n_legs, np.nan) for k in ("duty", "period", "stride_cv", "stride_length")}
    out["strides"] = np.zeros(n_legs, int)
    for k, td in enumerate(touchdowns(c)):
        if len(td) < 3:
            out["strides"][k] = max(len(td) - 1, 0)
            continue
        iv = np.diff(td) * dt
        out["strides"][k] = len(iv)
        out["duty"][k] = c[td[0]:td[-1], k].mean()
        out["period"][k] = float(np.median(iv))
        out["stride_cv"][k] = float(np.std(iv) / np.mean(iv))
        if foot_x is not None:
            out["stride_length"][k] = float(np.median(np.diff(np.asarray(foot_x)[td, k])))
    return out


def froude(speed, leg_length: float, g: float = G) -> float:
    """The Froude number v^2 / (g L) of a speed (m/s) for legs ``leg_length`` m long."""
    if not leg_length > 0:
        raise ValueError(f"leg_length: must be > 0, got {leg_length!r}")
    return float(speed) ** 2 / (g * leg_length)


def cost_of_transport(energy: float, mass: float, distance: float, g: float = G) -> float:
    """Mechanical energy (J) / (m g distance): dimensionless; NaN where the robot did not move
    forward."""
    if not mass > 0:
        raise ValueError(f"mass: must be > 0, got {mass!r}")
    return float(energy) / (mass * g * distance) if distance > 0 else float("nan")


def limit_fractions(joints, lower, upper, margin: float = 0.05) -> np.ndarray:
    """Per joint, the fraction of the steps (T, n_joints) within ``margin`` rad of a limit."""
    j = np.asarray(joints)
    return ((j - np.asarray(lower) < margin) | (np.asarray(upper) - j < margin)).mean(0)


def episode_gait(contact, dt, *, foot_x=None, joints=None, limits=None, distance=None, power=None, mass=None,
                 leg_length=None, margin: float = 0.05, g: float = G) -> dict:
    """The gait of one episode (per-step arrays from after it settled): the per-leg metrics
    (:func:`leg_metrics`), the touchdown phases of legs 1-3 relative to leg 0 and the gait's
    name (:func:`gait_stats`, :func:`classify_gait`), and where the inputs are given: the mean
    speed (``distance`` m over the steps), its Froude number (``leg_length``), the cost of
    transport (``power`` (T,) W, ``mass`` kg) and the fraction of time each joint spent within
    ``margin`` of a limit (``joints`` (T, 8), ``limits`` (lower, upper))."""
    c = np.asarray(contact, bool)
    st = gait_stats(c, dt)
    out = dict(legs={k: v.tolist() for k, v in leg_metrics(c, dt, foot_x).items()},
               phase=np.asarray(st["phase"]).tolist(), period=st["period"], stride_cv=st["stride_cv"],
               gait=classify_gait(st), seconds=len(c) * dt)
    if distance is not None:
        out["speed"] = float(distance) / (len(c) * dt)
        if leg_length is not None:
            out["froude"] = froude(out["speed"], leg_length, g)
        if power is not None and mass is not None:
            out["cost_of_transport"] = cost_of_transport(float(np.sum(power)) * dt, mass, float(distance), g)
    if joints is not None and limits is not None:
        out["at_limit"] = limit_fractions(joints, limits[0], limits[1], margin).tolist()
    return out


def _near(a, b, tol=0.12):
    d = abs(((a - b) + 0.5) % 1.0 - 0.5)
    return d <= tol


def classify_gait(stats, max_cv: float = 0.35) -> str:
    """Name the gait from footfall phases (legs 0/1 front near/far, 2/3 rear near/far).  When the
    touchdown intervals vary by more than ``max_cv`` (coefficient of variation) the name is
    prefixed "irregular", e.g. "irregular, pronk-like"."""
    name = _classify(stats)
    cv = stats.get("stride_cv", 0.0)
    if name not in ("no periodic gait", "irregular") and np.isfinite(cv) and cv > max_cv:
        return f"irregular, {name}-like"
    return name


def _classify(stats) -> str:
    ph, duty = stats["phase"], stats["duty"]
    if not np.isfinite(stats["period"]) or np.any(~np.isfinite(ph)):
        return "no periodic gait"
    f1, r0, r1 = ph[1], ph[2], ph[3]
    front_together = _near(f1, 0.0)
    rear_together = _near(r0, r1)
    if front_together and rear_together:
        return "pronk" if _near(r0, 0.0) else "bound"
    if _near(f1, 0.5) and _near(r0, r1 + 0.5):
        if _near(r1, 0.0):
            return "trot"  # diagonal pairs (front near + rear far) together
        if _near(r0, 0.0):
            return "pace"  # same-side pairs together
    if np.mean(duty) > 0.5 and not front_together and not rear_together:
        return "walk"
    if front_together or rear_together:
        return "half-bound"
    # gallop: each pair's feet land close together but not at once
    fl = abs(((f1 + 0.5) % 1.0) - 0.5)
    rl = abs(((r1 - r0 + 0.5) % 1.0) - 0.5)
    if fl < 0.4 and rl < 0.4:
        # transverse: the lead leg is on the same side front and rear; rotary: opposite
        front_lead_far = ((f1 + 0.5) % 1.0) - 0.5 < 0  # leg 1 lands before leg 0
        rear_lead_far = ((r1 - r0 + 0.5) % 1.0) - 0.5 < 0
        return "transverse gallop" if front_lead_far == rear_lead_far else "rotary gallop"
    return "irregular"


SETTLE_S = 1.5  # s: the start of an episode left out of its gait (the robot drops and gets going)
GAIT_KEYS = ("stride_cv", "duty_mean", "speed", "froude", "cost_of_transport", "at_limit_max")


def batch_gait_args(model_cfg, dt: float) -> dict:
    """The robot's part of :func:`batch_gait`'s arguments from its ``ModelConfig``: the
    per-step ``dt``, joint limits, total mass, leg length (upper + lower) and gravity."""
    m = model_cfg
    return dict(dt=dt, limits=(np.array(m.joint_lower), np.array(m.joint_upper)), mass=m.total_mass,
                leg_length=m.upper_length + m.lower_length, g=abs(m.gravity))


def batch_gait(contact, x, joints, power, steps, dt: float, limits, mass: float, leg_length: float,
               settle_s: float = SETTLE_S, margin: float = 0.05, g: float = G):
    """The gait of each episode of a batch, and their summary: per step t and env, ``contact``
    (T, n, 4) foot contacts, ``x`` (T, n) body x, ``joints`` (T, n, 8), ``power`` (T, n) W;
    ``steps`` (n,) the episode lengths.  Each episode is cut to its steps after ``settle_s``.
    Per episode a dict of :func:`episode_gait` scalars (gait name, median stride CV over the
    legs, mean duty, speed, Froude number, cost of transport, worst joint's time at a limit),
    None for one too short (fewer than 2 s left).  The summary: episodes measured, medians of
    those scalars, per joint the mean time at a limit, the names' counts, the most common name
    and its share.  Stride length here is the body's advance per stride (speed x period)."""
    T, n = np.shape(x)
    s0 = int(round(settle_s / dt))
    per, at_limit = [], []
    for i in range(n):
        L = int(min(steps[i], T))
        if L - s0 < int(round(2.0 / dt)):
            per.append(None)
            continue
        sl = slice(s0, L)
        e = episode_gait(contact[sl, i], dt, foot_x=np.repeat(x[sl, i][:, None], contact.shape[2], axis=1),
                         joints=joints[sl, i], limits=limits, distance=float(x[L - 1, i] - x[s0, i]),
                         power=power[sl, i], mass=mass, leg_length=leg_length, margin=margin, g=g)
        legs = e["legs"]
        cv = [v for v in legs["stride_cv"] if np.isfinite(v)]
        du = [v for v in legs["duty"] if np.isfinite(v)]
        per.append(dict(gait=e["gait"], stride_cv=float(np.median(cv)) if cv else None,
                        duty_mean=float(np.mean(du)) if du else None, duty=legs["duty"],
                        stride_length=legs["stride_length"], phase=e["phase"], speed=e["speed"],
                        froude=e["froude"], cost_of_transport=e["cost_of_transport"],
                        at_limit_max=float(np.max(e["at_limit"]))))
        at_limit.append(e["at_limit"])
    ok = [p for p in per if p is not None]
    summary = dict(episodes=len(ok), settle_s=settle_s)
    for k in GAIT_KEYS:
        v = [p[k] for p in ok if p[k] is not None and np.isfinite(p[k])]
        summary[f"{k}_median"] = float(np.median(v)) if v else None
    summary["at_limit_mean"] = np.mean(at_limit, 0).tolist() if at_limit else None
    names = {}
    for p in ok:
        names[p["gait"]] = names.get(p["gait"], 0) + 1
    summary["gaits"] = dict(sorted(names.items(), key=lambda kv: -kv[1]))
    top = max(sorted(names.items()), key=lambda kv: kv[1]) if names else (None, 0)  # a tie: the first name
    summary["dominant_gait"], summary["dominant_share"] = top[0], (top[1] / len(ok) if ok else None)
    return per, summary


# Hildebrand's footfall patterns in this robot's leg order (0/1 front near/far, 2/3 rear
# near/far): touchdown phase of each leg in the stride, and a duty factor typical of the gait
# (walks above 0.5, runs below).  Lateral-sequence walk: rear near, front near a quarter cycle
# later, then the far side half a cycle after each.
PATTERNS = {
    "walk": ((0.0, 0.5, 0.75, 0.25), 0.65),
    "trot": ((0.0, 0.5, 0.5, 0.0), 0.4),
    "pace": ((0.0, 0.5, 0.0, 0.5), 0.4),
    "bound": ((0.0, 0.0, 0.5, 0.5), 0.3),
    "half-bound": ((0.0, 0.2, 0.55, 0.55), 0.3),
    "transverse gallop": ((0.0, 0.2, 0.5, 0.7), 0.3),
    "rotary gallop": ((0.0, 0.2, 0.7, 0.5), 0.3),
    "pronk": ((0.0, 0.0, 0.0, 0.0), 0.3),
}


def synthetic_footfalls(phases, duty: float, period: float, steps: int, dt: float, jitter: float = 0.0,
                        irregular: float = 0.0, rng=None) -> np.ndarray:
    """Foot contacts (steps, 4) of a gait with touchdown ``phases`` (cycles) and ``duty``: each
    touchdown moved by a normal draw of ``jitter`` cycles, and each stride's length scaled by
    exp(normal(0, ``irregular``)) (0: a metronome)."""
    rng = np.random.default_rng() if rng is None else rng
    c = np.zeros((steps, len(phases)), bool)
    t_end = steps * dt
    starts, t = [], -period
    while t < t_end + period:
        starts.append(t)
        t += period * float(np.exp(rng.normal(0.0, irregular))) if irregular > 0 else period
    for s, nxt in zip(starts[:-1], starts[1:]):
        length = nxt - s
        for k, ph in enumerate(phases):
            t0 = s + (ph + rng.normal(0.0, jitter) if jitter > 0 else ph) * length
            i0, i1 = int(round(t0 / dt)), int(round((t0 + duty * length) / dt))
            c[max(i0, 0):max(min(i1, steps), 0), k] = True
    return c


def confusion(n: int = 100, jitter: float = 0.03, irregular_sd: float = 0.5, steps: int = 300, dt: float = 0.04,
              period: float = 0.8, seed: int = 0) -> dict:
    """{true gait: {name given: count}} of :func:`classify_gait` on ``n`` synthetic episodes of
    each of :data:`PATTERNS` (touchdowns jittered by ``jitter`` cycles, the stride period
    ``period`` s) and of "irregular" (the bound with stride lengths scaled by
    exp(normal(0, ``irregular_sd``))); a name with the "irregular, " prefix counts as
    "irregular"."""
    rng = np.random.default_rng(seed)
    out = {}
    cases = [(g, ph, d, 0.0) for g, (ph, d) in PATTERNS.items()] + [("irregular", PATTERNS["bound"][0], 0.3, irregular_sd)]
    for true, ph, d, irr in cases:
        row = out.setdefault(true, {})
        for _ in range(n):
            c = synthetic_footfalls(ph, d, period, steps, dt, jitter, irr, rng)
            name = classify_gait(gait_stats(c, dt))
            name = "irregular" if name.startswith("irregular") else name
            row[name] = row.get(name, 0) + 1
    return out


def obstacle_spans(d):
    """[(kind, x0, x1)] of the course's gaps and stumps, sorted by x."""
    spans = [("gap", g[0], g[1]) for g in d["terrain_gaps"]] + [("stump", b[0], b[1]) for b in d["terrain_boxes"]]
    return sorted(spans, key=lambda s: s[1])


def time_spans(d, x0, x1, margin=0.0):
    """Time interval when the body centre is within [x0 - margin, x1 + margin] (or None)."""
    x = d["q"][:, 0]
    inside = np.nonzero((x >= x0 - margin) & (x <= x1 + margin))[0]
    if len(inside) == 0:
        return None
    return d["t"][inside[0]], d["t"][inside[-1]]


def steady_window(d, length=3.0):
    """Up to ``length`` s on plain ground (body more than 6 m before / 3 m past any obstacle,
    after the first 1.5 s): the first clear stretch that long, else the longest one."""
    t, x = d["t"], d["q"][:, 0]
    clear = t > 1.5
    for _, a, b in obstacle_spans(d):
        clear &= ~((x > a - 6) & (x < b + 3))
    n = max(2, int(round(length / d["step_dt"])))
    best, run = (0, 0), 0
    for i, ok in enumerate(clear):
        run = run + 1 if ok else 0
        if run >= n:
            return t[i - n + 1], t[i]
        if run > best[1]:
            best = (i - run + 1, run)
    if best[1] >= 2:
        return t[best[0]], t[best[0] + best[1] - 1]
    return t[0], t[-1]


def step_contacts(d):
    """Per policy step (T, 4): did the leg touch the ground during the step (from the substep
    contact fraction if recorded, else the end-of-step flag)."""
    if "contact_frac" in d:
        return d["contact_frac"] > 0
    return d["foot_contact"][1:]


def stance_swing_stats(d):
    """Per joint: mean |torque| and RMS joint acceleration in stance and in swing of its leg."""
    contact = np.repeat(step_contacts(d), 2, axis=1)  # leg touched the ground during the step, per joint
    out = {}
    for key, arr, f in (("torque", d["torque"], lambda v: np.mean(np.abs(v))),
                        ("joint_acc", d["joint_acc"], lambda v: np.sqrt(np.mean(v**2)))):
        st = np.array([f(arr[contact[:, j], j]) if contact[:, j].any() else np.nan for j in range(N_JOINTS)])
        sw = np.array([f(arr[~contact[:, j], j]) if (~contact[:, j]).any() else np.nan for j in range(N_JOINTS)])
        out[key] = (st, sw)
    return out


def map_series(summary: dict, terrain: str = "rough") -> dict:
    """The gait map's points from a sweep summary (``rows[*]["gait"]``, :func:`taichi_quad.sweep.gait_summary`):
    {group: [point, ...]}, each experiment's group its name without the ``_v<speed>`` part
    (``gait_v4_w1`` -> ``gait_w1``), each point the means over seeds (and t half-widths, 0 where
    there is none) of speed, Froude number, cost of transport (``cot``), duty factor and stride
    CV, its dominant gait and how many seeds share it; points sorted by speed."""
    import re

    out = {}
    for name, r in summary["rows"].items():
        g = (r.get("gait") or {}).get(terrain)
        if not g or g["speed_median"]["mean"] is None:
            continue
        p = dict(name=name, gait=g["dominant_gait"], seeds_with_it=g["seeds_with_it"], seeds=len(r["seeds"]))
        for k, key in (("speed", "speed_median"), ("froude", "froude_median"), ("cot", "cost_of_transport_median"),
                       ("duty", "duty_mean_median"), ("cv", "stride_cv_median")):
            p[k], p[k + "_ci"] = g[key]["mean"], g[key]["ci95"] or 0.0
        out.setdefault(re.sub(r"_v[0-9.]+(?=_|$)", "", name), []).append(p)
    return {k: sorted(v, key=lambda p: p["speed"]) for k, v in out.items()}


def reference_point(evaluation: dict, terrain: str = "rough") -> dict:
    """One evaluated policy as a point beside the gait map (an ``rl/evaluate.py`` JSON's gait
    block on ``terrain``): speed, Froude number, cost of transport (``cot``), duty factor,
    stride CV (medians over its episodes), its dominant gait and that gait's share."""
    g = (evaluation.get(terrain) or {}).get("gait")
    if not g or g.get("speed_median") is None:
        raise ValueError(f"no gait on {terrain!r} courses in this evaluation (rl/evaluate.py measures it)")
    return dict(speed=g["speed_median"], froude=g["froude_median"], cot=g["cost_of_transport_median"],
                duty=g["duty_mean_median"], cv=g["stride_cv_median"], gait=g["dominant_gait"],
                share=g["dominant_share"])
