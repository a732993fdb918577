"""Does the robot see what is coming?  Batched episodes of policies on fresh courses, cut into
per-obstacle records (size, passed or not, take-off and landing around a gap), footfalls
against the distance to the next obstacle, and the gait statistics of issue 16 (stride
regularity, duty factors, time at the joint limits).

:func:`collect` runs ``episodes`` deterministic episodes (one per env, like
:func:`taichi_quad.rl.evaluate.run_episodes`) and keeps per step the body x, the feet's world
positions, the lower-leg contacts and the joint angles; :func:`obstacle_records`,
:func:`footfalls` and :func:`gait_summary` reduce that.  ``analysis/anticipation.py`` draws the
figure.
"""
from dataclasses import dataclass

import numpy as np

from ..config import N_LEGS
from ..stats import wilson
from .gait import classify_gait, gait_stats

LIMIT_MARGIN = 0.05  # rad: "at a joint limit" means within this of it
PASS_MARGIN = 4.0  # m: an obstacle is passed once the body centre is this far beyond its far edge
MEET_MARGIN = 10.0  # m: an obstacle is met once the body centre came this close to its near edge
# size bins of the per-obstacle pass counts every evaluation reports (gap width, stump height; m)
GAP_EDGES = tuple(np.round(np.arange(0.0, 12.01, 0.5), 2).tolist())
STUMP_EDGES = tuple(np.round(np.arange(0.0, 7.01, 0.25), 2).tolist())


@dataclass
class Batch:
    """Per step t (0 = reset) and env: ``x`` (T+1, n), ``feet`` (T+1, n, 4, 2), ``contact``
    (T+1, n, 4) bool, ``joints`` (T+1, n, 8); ``steps`` (n,) the episode lengths, ``success``
    and ``fell`` (n,), ``terrains`` (n) the courses, ``limits`` (lower (8,), upper (8,)),
    ``step_dt`` s."""

    x: np.ndarray
    feet: np.ndarray
    contact: np.ndarray
    joints: np.ndarray
    steps: np.ndarray
    success: np.ndarray
    fell: np.ndarray
    terrains: list
    limits: tuple
    step_dt: float
    label: str = ""


def collect(policy, episodes: int = 200, seed: int = 2**20 + 5000, rough: bool = True, course: str = "",
            blind=None, label: str = "") -> Batch:
    """``episodes`` deterministic episodes of ``policy`` (a checkpoint or exported policy) on
    fresh courses from ``seed`` (by default validation seeds, not the test set), of preset
    ``course`` (default: the policy's own).  ``blind``: override the policy's blindness."""
    import taichi_quad as tq
    from taichi_quad.envs.vector import ensure_taichi
    from taichi_quad.rl.env import env_kwargs
    from taichi_quad.rl.evaluate import act, load_policy

    ensure_taichi()
    cfg, model, norm = load_policy(policy)
    kw = env_kwargs(cfg)
    kw["config"] = kw["config"].replace(curriculum=False, **({} if blind is None else dict(blind=bool(blind))))
    if course:
        kw["course"] = course
    env = tq.QuadVecEnv(num_envs=episodes, rough=rough, autoreset_mode="disabled", **kw)
    obs, _ = env.reset(seed=seed)
    terrains = [env.course(i) for i in range(episodes)]
    model_np = env.sim.model
    T = env.config.max_episode_steps
    n = episodes
    xs, feet, contact, joints = [], [], [], []
    alive = np.ones(n, bool)
    steps = np.full(n, T)
    success = np.zeros(n, bool)
    fell = np.zeros(n, bool)

    def snap():
        st = env.state()
        q = st["q"].copy()
        fk = model_np.forward_kinematics(q)
        xs.append(q[:, 0])
        feet.append(fk["foot"])
        contact.append(st["foot_contacts"].astype(bool) & alive[:, None])
        joints.append(q[:, 3:])

    snap()
    for t in range(T):
        a = act(model, norm, obs)
        a[~alive] = env.stance_action  # ended envs are frozen (DISABLED autoreset): any action
        if not alive.any():
            break
        obs, r, term, trunc, info = env.step(a) if alive.all() else step_alive(env, a, alive)
        ended = (term | trunc) & alive
        success |= ended & info["success"]
        fell |= ended & info["fell"]
        steps[ended] = t + 1
        alive &= ~ended
        snap()
    env.close()
    return Batch(x=np.array(xs), feet=np.array(feet), contact=np.array(contact), joints=np.array(joints), steps=steps,
                 success=success, fell=fell, terrains=terrains,
                 limits=(np.array(env.config.model.joint_lower), np.array(env.config.model.joint_upper)),
                 step_dt=env.sim.config.step_dt, label=label or str(policy))


def step_alive(env, a, alive):
    """Step with the ended envs reset in place first (DISABLED autoreset refuses to step them);
    their records are masked by ``alive`` afterwards."""
    env.reset(options={"reset_mask": ~alive & env.needs_reset})
    return env.step(a)


def obstacles(terrain):
    """[(kind, size, x0, x1)] sorted by x: gaps (size = width) and stumps (size = height above
    the ground at the stump's centre)."""
    out = [("gap", g[1] - g[0], g[0], g[1]) for g in terrain.gaps]
    for b in terrain.boxes:
        out.append(("stump", b[3] - float(terrain.ground_height(0.5 * (b[0] + b[1]))), b[0], b[1]))
    return sorted(out, key=lambda o: o[2])


def obstacle_outcomes(terrain, x_reach: float, x_end: float, success: bool) -> list:
    """[(kind, size, x0, x1, passed)] for the obstacles of ``terrain`` one episode met, in order:
    those whose near edge minus :data:`MEET_MARGIN` the body centre reached (``x_reach``, its
    largest x), up to and including the first one not passed.  Passed: the episode crossed the
    course, or its body centre ended (``x_end``) :data:`PASS_MARGIN` beyond the far edge."""
    out = []
    for kind, size, x0, x1 in obstacles(terrain):
        if x_reach < x0 - MEET_MARGIN and not success:
            break
        passed = bool(success or x_end > x1 + PASS_MARGIN)
        out.append((kind, float(size), float(x0), float(x1), passed))
        if not passed:
            break  # the episode ended here: later obstacles were never met
    return out


def pass_counts(terrains, x_end, success) -> dict:
    """Per-obstacle pass counts of a batch of episodes from their final body x alone (what an
    evaluation keeps): {"gap": {"edges", "met", "passed"}, "stump": {...}}, counts per size bin
    [edges[j], edges[j+1]) of :data:`GAP_EDGES` (gap width) and :data:`STUMP_EDGES` (stump
    height above the ground), sizes beyond the last edge in the last bin.  The final x stands
    for the largest (a robot that moved backwards by metres is rare, and then met no more)."""
    out = {}
    for kind, edges in (("gap", GAP_EDGES), ("stump", STUMP_EDGES)):
        out[kind] = dict(edges=list(edges), met=[0] * (len(edges) - 1), passed=[0] * (len(edges) - 1))
    for terr, x, ok in zip(terrains, x_end, success):
        for kind, size, _x0, _x1, passed in obstacle_outcomes(terr, float(x), float(x), bool(ok)):
            c = out[kind]
            j = int(np.clip(np.searchsorted(c["edges"], size, side="right") - 1, 0, len(c["met"]) - 1))
            c["met"][j] += 1
            c["passed"][j] += int(passed)
    return out


def merge_pass_counts(parts) -> dict:
    """The sum of several :func:`pass_counts` results (same bins)."""
    parts = list(parts)
    if not parts:
        raise ValueError("merge_pass_counts: nothing to merge")
    out = {k: dict(edges=list(v["edges"]), met=list(v["met"]), passed=list(v["passed"])) for k, v in parts[0].items()}
    for p in parts[1:]:
        for k, v in p.items():
            if list(v["edges"]) != out[k]["edges"]:
                raise ValueError(f"merge_pass_counts: {k} bins differ")
            out[k]["met"] = [a + b for a, b in zip(out[k]["met"], v["met"])]
            out[k]["passed"] = [a + b for a, b in zip(out[k]["passed"], v["passed"])]
    return out


def obstacle_records(b: Batch) -> list:
    """One dict per obstacle an episode reached (its body centre came within 10 m of the near
    edge): kind, size, passed (the body got ``PASS_MARGIN`` beyond it or the episode crossed),
    failed_here (the episode ended at it), and for gaps the take-off distance (near edge minus
    the front feet's last near-side contact before their first far-side one, m) and the
    landing distance (that far-side contact minus the far edge, m)."""
    recs = []
    for i, terr in enumerate(b.terrains):
        T = b.steps[i]
        x = b.x[: T + 1, i]
        for kind, size, x0, x1, passed in obstacle_outcomes(terr, float(x.max()), float(x[-1]), bool(b.success[i])):
            rec = dict(env=i, kind=kind, size=size, x0=x0, x1=x1, passed=passed,
                       failed_here=not passed, takeoff=np.nan, landing=np.nan)
            if kind == "gap":
                c = b.contact[: T + 1, i, :2]  # the front legs
                fx = b.feet[: T + 1, i, :2, 0]
                far = np.nonzero((c & (fx > x1)).any(1))[0]
                if len(far):
                    t_land = far[0]
                    near = np.nonzero((c[:t_land] & (fx[:t_land] < x0)).any(1))[0]
                    if len(near):
                        t_off = near[-1]
                        rec["takeoff"] = float(x0 - fx[t_off][c[t_off] & (fx[t_off] < x0)].max())
                    rec["landing"] = float(fx[t_land][c[t_land] & (fx[t_land] > x1)].min() - x1)
            recs.append(rec)
    return recs


def footfalls(b: Batch) -> list:
    """Touchdowns of each foot (contact rising edge): dicts with the foot's x, the stride (x
    distance from the same foot's previous touchdown, m), the distance to the next obstacle's
    near edge (m, > 0 before it) and that obstacle's kind and size."""
    out = []
    for i, terr in enumerate(b.terrains):
        T = b.steps[i]
        obs = obstacles(terr)
        for k in range(N_LEGS):
            c = b.contact[: T + 1, i, k]
            td = np.nonzero(c[1:] & ~c[:-1])[0] + 1
            fx = b.feet[td, i, k, 0]
            for j in range(1, len(td)):
                nxt = [o for o in obs if o[3] > fx[j]]
                if not nxt:
                    continue
                kind, size, x0, _x1 = nxt[0]
                out.append(dict(env=i, leg=k, x=float(fx[j]), stride=float(fx[j] - fx[j - 1]), to_obstacle=float(x0 - fx[j]),
                                kind=kind, size=float(size)))
    return out


def gait_summary(b: Batch, settle_s: float = 1.5) -> dict:
    """Median over episodes of the stride-period CV and the duty factors, the named gait of the
    median episode, and per joint the fraction of alive time within ``LIMIT_MARGIN`` of a limit."""
    lo, hi = b.limits
    cvs, duties, names, at_limit, alive_steps = [], [], [], np.zeros(8), 0
    s0 = int(round(settle_s / b.step_dt))
    for i in range(len(b.terrains)):
        T = b.steps[i]
        if T <= s0 + 10:
            continue
        c = b.contact[s0:T + 1, i]
        st = gait_stats(c, b.step_dt)
        cvs.append(st["stride_cv"])
        duties.append(st["duty"])
        names.append(classify_gait(st))
        j = b.joints[s0:T + 1, i]
        at_limit += ((j - lo < LIMIT_MARGIN) | (hi - j < LIMIT_MARGIN)).sum(0)
        alive_steps += len(j)
    if not cvs:
        return dict(episodes=0)
    names_arr = np.array(names)
    vals, counts = np.unique(names_arr, return_counts=True)
    return dict(episodes=len(cvs), stride_cv_median=float(np.nanmedian(cvs)),
                duty_median=np.nanmedian(np.array(duties), 0).tolist(), gait_names=dict(zip(vals.tolist(), counts.tolist())),
                at_limit_fraction=(at_limit / max(alive_steps, 1)).tolist(),
                at_limit_max=float((at_limit / max(alive_steps, 1)).max()))


def pass_rates(recs, kind: str, edges) -> dict:
    """Per size bin [edges[j], edges[j+1]): obstacles met, passed, pass rate and its 95 % Wilson interval."""
    sizes = np.array([r["size"] for r in recs if r["kind"] == kind])
    passed = np.array([r["passed"] for r in recs if r["kind"] == kind], bool)
    rows = []
    for a, c in zip(edges[:-1], edges[1:]):
        m = (sizes >= a) & (sizes < c)
        n = int(m.sum())
        k = int(passed[m].sum())
        lo, hi = wilson(k, n)
        rows.append(dict(lo=float(a), hi=float(c), met=n, passed=k, rate=k / n if n else np.nan, ci=(lo, hi)))
    return rows


def rebin(counts: dict, edges) -> dict:
    """:func:`pass_counts` of one kind (``{"edges", "met", "passed"}``) summed into the coarser
    bins ``edges`` (each an edge of the original bins)."""
    old = list(counts["edges"])
    for e in edges:
        if not any(abs(e - o) < 1e-9 for o in old):
            raise ValueError(f"rebin: {e} is not an edge of the bins {old}")
    out = dict(edges=list(edges), met=[0] * (len(edges) - 1), passed=[0] * (len(edges) - 1))
    for j in range(len(old) - 1):
        k = int(np.searchsorted(edges, old[j] + 1e-9, side="right") - 1)
        if 0 <= k < len(edges) - 1:
            out["met"][k] += counts["met"][j]
            out["passed"][k] += counts["passed"][j]
    return out


def seed_pass_rates(per_seed: dict, kind: str, edges=None, min_met: int = 10) -> list:
    """Pass rates per size bin over training seeds (``per_seed``: {seed: :func:`pass_counts`},
    e.g. a sweep summary's ``obstacles["seeds"]``), optionally re-binned to ``edges``: per bin
    the obstacles met and passed over all seeds, the pooled rate with its 95 % Wilson interval
    over obstacles, and the mean over the seeds that met at least ``min_met`` there with its
    95 % Student t half-width (None with fewer than 2 such seeds)."""
    from ..stats import t_interval

    seeds = [per_seed[k][kind] if edges is None else rebin(per_seed[k][kind], edges) for k in sorted(per_seed)]
    if not seeds:
        return []
    rows = []
    for j in range(len(seeds[0]["met"])):
        met = sum(c["met"][j] for c in seeds)
        passed = sum(c["passed"][j] for c in seeds)
        rates = [c["passed"][j] / c["met"][j] for c in seeds if c["met"][j] >= min_met]
        m, h, n = t_interval(rates) if len(rates) >= 2 else (None, None, len(rates))
        lo, hi = wilson(passed, met)
        rows.append(dict(lo=float(seeds[0]["edges"][j]), hi=float(seeds[0]["edges"][j + 1]), met=met, passed=passed,
                         rate=passed / met if met else None, wilson=(lo, hi) if met else None, mean=m, ci95=h, seeds=n))
    return rows
