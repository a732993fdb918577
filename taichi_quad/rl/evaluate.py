"""Evaluate a PPO checkpoint or exported policy on fresh courses: rough + flat episodes (both
with obstacles), deterministic policy (the Gaussian's mean), batched, on seeds training never
uses; and the ``python rl/evaluate.py`` entry point.

Reported per terrain: success rate, fall rate, mean speed (m/s, over each episode), mean
progress (m), and where the failures happened ("fell at gap", "stuck at stump", ...: the first
obstacle whose far edge + 4 m lies beyond where the episode ended; "stuck" = out of time
without falling; "course" = not near an obstacle), and per obstacle met the pass counts in bins
of gap width and stump height (``obstacles``: :func:`~taichi_quad.analysis.anticipation.pass_counts`), and
the gait (``gait``: duty factors, stride-period CV, Froude number, cost of transport, time at the
joint limits, the gaits' names; per episode with ``--per-episode``).  Training seeds its envs with --seed
(default 0); evaluation uses the seeds 2**20 + k, disjoint from any training seed below 2**20.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
import torch

from ..courses import COURSES, CourseConfig

from ..envs.layout import ACTION_DIM, OBS_DIM
from .checkpoint import load_checkpoint, policy_weights
from .config import PPOConfig
from .env import env_kwargs
from .networks import ActorCritic, RunningNorm
from .threads import torch_threads

EVAL_SEED_BASE = 2**20
VALIDATION_SEED_BASE = EVAL_SEED_BASE + 1000  # validation courses: choosing and comparing, never testing


def load_policy(path):
    """(PPOConfig, ActorCritic in eval mode, RunningNorm or None) from a checkpoint or an exported
    policy."""
    d = load_checkpoint(path, policy_ok=True)
    cfg = PPOConfig.from_dict(d["config"])
    model = ActorCritic(OBS_DIM, ACTION_DIM, cfg.hidden, cfg.state_dependent_std, cfg.init_log_std)
    model.load_state_dict(policy_weights(d))
    model.eval()
    norm = None
    if d["obs_norm"] is not None:
        norm = RunningNorm(OBS_DIM)
        norm.load_state_dict(d["obs_norm"])
    return cfg, model, norm


ACTIONS = ("mean", "sample")


def act(model, norm, obs, generator=None) -> np.ndarray:
    """The policy's actions (n, 8) for raw observations (n, 44): the deterministic policy (the
    Gaussian's mean, as the paper tests) or, given a ``torch.Generator``, samples of the
    Gaussian as in training.  ``generator`` may also be a list of k generators: each draws the
    noise of its own n / k consecutive rows (k evaluations side by side in one batch, each with
    the noise it would get alone)."""
    o = norm(obs) if norm is not None else obs
    with torch.no_grad():
        mu, log_std = model.dist_params(torch.as_tensor(o, dtype=torch.float32))
        if generator is None:
            return mu.numpy()
        gens = generator if isinstance(generator, (list, tuple)) else [generator]
        m = mu.shape[0] // len(gens)
        noise = torch.cat([torch.randn((m,) + tuple(mu.shape[1:]), generator=g) for g in gens])
        return (mu + torch.exp(log_std) * noise).numpy()


def failure_sites(terrain, x_end: float, margin: float = 4.0) -> str:
    """Which obstacle a failed episode ended at: the first gap or stump whose far edge + margin
    is beyond the body's final x ("course" if none, e.g. out of time on plain ground)."""
    obstacles = sorted([("gap", g[1]) for g in terrain.gaps] + [("stump", b[1]) for b in terrain.boxes],
                       key=lambda o: o[1])
    for kind, x1 in obstacles:
        if x1 + margin > x_end:
            return kind
    return "course"


def eval_env_config(cfg, rough: bool, course: str = ""):
    """The EnvConfig :func:`run_episodes` evaluates ``cfg``'s policy in: its course preset (or
    ``course``), rough or flat, at full difficulty (never the curriculum's levels)."""
    import dataclasses

    from ..envs.config import with_overrides

    if isinstance(course, CourseConfig):  # a custom course (course_config with --course-kw keys)
        return with_overrides(env_kwargs(cfg)["config"].replace(curriculum=False), rough=rough, course=course)
    if course:
        cfg = dataclasses.replace(cfg, course=course)
    return with_overrides(env_kwargs(cfg)["config"].replace(curriculum=False), rough=rough)


def make_eval_env(cfg, rough: bool, episodes: int, course: str = ""):
    """An env for :func:`run_episodes` (``episodes`` envs, SAME_STEP autoreset).  Building one
    compiles its simulator's kernels (~15 s on the 2-core box), so a caller that evaluates many
    checkpoints of one config builds it once and passes it to every call."""
    import taichi_quad as tq

    return tq.QuadVecEnv(num_envs=episodes, config=eval_env_config(cfg, rough, course), autoreset_mode="same_step")


def run_episodes(cfg, model, norm, rough: bool, episodes: int, seed: int, course: str = "", env=None,
                 actions: str = "mean", threads: int = 1):
    """``episodes`` episodes, one per env, on fresh courses from ``seed``: the config's course
    preset (or ``course``), at full difficulty (never the curriculum's levels).
    ``env``: an env from :func:`make_eval_env` with the same arguments, reused (reset with
    ``seed``, so the courses and results are those of a new env); None builds one.
    ``actions``: "mean" (the deterministic policy, the paper's test) or "sample" (actions drawn
    from the policy's Gaussian as in training, the noise seeded by ``seed``).  ``threads``: torch
    threads for the policy's forward passes (1: they alternate with Taichi kernels, and one thread
    is faster there, :mod:`~taichi_quad.rl.threads`; 0: min(2, CPUs)); restored afterwards."""
    if actions not in ACTIONS:
        raise ValueError(f"actions: expected one of {ACTIONS}, got {actions!r}")
    gen = torch.Generator().manual_seed(seed) if actions == "sample" else None
    if env is None:
        env = make_eval_env(cfg, rough, episodes, course)
    elif env.num_envs != episodes or env.config != eval_env_config(cfg, rough, course):
        raise ValueError(f"env: built for another evaluation ({env.num_envs} envs); make it with "
                         f"make_eval_env(cfg, rough={rough}, episodes={episodes}, course={course!r})")
    obs, _ = env.reset(seed=seed)
    res, terrains = _first_episodes(env, model, norm, obs, gen, threads)
    return _summary(res, slice(None), terrains, env.sim.config.step_dt, actions)


def _first_episodes(env, model, norm, obs, gen, threads):
    """Step the just-reset ``env`` from ``obs`` with the policy (``threads`` torch threads) until
    every env's first episode ended; returns its results per env and the courses they ran on."""
    n = env.num_envs
    terrains = [env.course(i) for i in range(n)]  # before any autoreset replaces them
    done = np.zeros(n, bool)
    res = {k: np.zeros(n) for k in ("success", "fell", "progress", "steps", "x")}
    res["trace"] = {k: [] for k in ("contact", "x", "joints", "power")}
    with torch_threads(threads):
        _run(env, model, norm, obs, gen, done, res)
    res["trace"] = {k: np.array(v) for k, v in res["trace"].items()}
    from ..analysis.gait import batch_gait_args

    res["gait_args"] = batch_gait_args(env.config.model, env.sim.config.step_dt)
    return res, terrains


def _summary(res, rows, terrains, step_dt, actions, per_episode: bool = False) -> dict:
    """:func:`run_episodes`' result for the episodes ``rows`` of ``res`` (their ``terrains``);
    with ``per_episode``, each episode's gait too (``gait_episodes``)."""
    from ..analysis.anticipation import pass_counts
    from ..analysis.gait import batch_gait

    r = {k: v[rows] for k, v in res.items() if k not in ("trace", "gait_args")}
    tr = {k: v[:, rows] for k, v in res["trace"].items()}
    gait_eps, gait = batch_gait(tr["contact"], tr["x"], tr["joints"], tr["power"], r["steps"].astype(int),
                                **res["gait_args"])
    speed = r["progress"] / (r["steps"] * step_dt)
    failures = {f"{how} at {kind}": 0 for how in ("fell", "stuck") for kind in ("gap", "stump", "course")}
    for i in np.nonzero(r["success"] == 0)[0]:
        failures[f"{'fell' if r['fell'][i] else 'stuck'} at {failure_sites(terrains[i], r['x'][i])}"] += 1
    return dict(episodes=len(r["success"]), actions=actions, success_rate=float(r["success"].mean()),
                fall_rate=float(r["fell"].mean()), mean_speed=float(speed.mean()), mean_progress=float(r["progress"].mean()),
                failures=failures, obstacles=pass_counts(terrains, r["x"], r["success"]), gait=gait,
                **(dict(gait_episodes=gait_eps) if per_episode else {}))


def _run(env, model, norm, obs, gen, done, res):
    """Step ``env`` with the policy until every env's first episode ended, filling ``res`` (and
    ``res["trace"]``: per step the foot contacts, body x, joint angles and mechanical power of
    the step's own physics, before any autoreset)."""
    tr = res["trace"]
    while not done.all():
        obs, r, term, trunc, info = env.step(act(model, norm, obs, gen))
        out = env.last_outputs
        tr["contact"].append(np.asarray(out["foot_contacts"], bool))
        tr["x"].append(np.asarray(out["q"][:, 0], np.float32))
        tr["joints"].append(np.asarray(out["q"][:, 3:], np.float32))
        tr["power"].append(np.asarray(info["power"], np.float32))
        ended = (term | trunc) & ~done
        if ended.any():
            fi = info["final_info"]
            res["success"][ended] = fi["success"][ended]
            res["fell"][ended] = fi["fell"][ended]
            res["progress"][ended] = fi["progress"][ended]
            res["steps"][ended] = fi["episode_length"][ended]
            res["x"][ended] = fi["x"][ended]
            done |= ended


def run_terrains(cfg, model, norm, episodes: int, seed_base: int, course: str = "", envs=None,
                 actions: str = "mean", threads: int = 1, per_episode: bool = False) -> dict:
    """:func:`run_episodes` on ``episodes`` rough courses from seed ``seed_base`` and as many flat
    ones from ``seed_base + 1``: {"rough": result, "flat": result}, the same numbers as those two
    calls give.  Both run side by side in one env of 2 x ``episodes`` envs: each half starts on
    the courses and with the pushes its own env would get from its seed
    (:func:`~taichi_quad.envs.start_conditions`), the policy acts on every row alone, and with
    ``actions="sample"`` each half draws its noise from its own seed.  One batch instead of two
    in a row took 0.77x as long for 128 + 128 courses and 0.89x for 500 + 500
    (``bench/eval_batch.py``), and one simulator compiles instead of two.  ``envs``: a dict
    that keeps the env for later calls (building one compiles its kernels), one per episode
    count and env config (:func:`_env_key`: the difficulties of a course family share one);
    None builds it for this call only.  Each result carries the gait of its episodes
    (``gait``: :func:`~taichi_quad.analysis.gait.batch_gait`'s summary) and, with
    ``per_episode``, every episode's (``gait_episodes``)."""
    from ..envs import start_conditions
    from ..terrain import TerrainBatch

    if actions not in ACTIONS:
        raise ValueError(f"actions: expected one of {ACTIONS}, got {actions!r}")
    configs = [eval_env_config(cfg, rough, course) for rough in (True, False)]
    key = ("rough+flat", episodes, _env_key(configs[0]))
    env = None if envs is None else envs.get(key)
    if env is None:
        env = make_eval_env(cfg, True, 2 * episodes, course)
        if envs is not None:
            envs[key] = env
    starts = [start_conditions(c, seed_base + k, episodes) for k, c in enumerate(configs)]
    courses = TerrainBatch.concat([c for c, _ in starts])  # the env pads them to its capacities
    obs, _ = env.reset(seed=seed_base, options=dict(courses=courses, pushes=np.concatenate([p for _, p in starts])))
    gens = [torch.Generator().manual_seed(seed_base + k) for k in range(2)] if actions == "sample" else None
    res, terrains = _first_episodes(env, model, norm, obs, gens, threads)
    dt = env.sim.config.step_dt
    return {name: _summary(res, slice(k * episodes, (k + 1) * episodes), terrains[k * episodes:(k + 1) * episodes], dt,
                           actions, per_episode) for k, name in enumerate(("rough", "flat"))}


def _env_key(config) -> str:
    """What an evaluation env must match to be reused: its config, where the course's difficulty
    is left out when the LiDAR is exact.  The episodes run on the courses and pushes
    :func:`run_terrains` installs (drawn from each call's own config), so one env (one
    compilation) serves every difficulty of a course family with the same results as an env per
    difficulty (``tests/test_sweep.py``); a noisy LiDAR draws from the env's RNG after its course
    pool, so there each difficulty keeps its own env."""
    import dataclasses

    if config.lidar_noise or config.lidar_dropout:
        return repr(config)
    return repr(config.replace(course=dataclasses.replace(config.course, difficulty=None)))


def flat_rates(res: dict, keys=("success_rate", "fall_rate")) -> dict:
    """:func:`run_terrains`' result as one flat row: ``rough_success_rate``, ``flat_fall_rate``, ..."""
    return {f"{t}_{k}": res[t][k] for t in ("rough", "flat") for k in keys}


def run_levels(cfg, model, norm, episodes: int, seed_base: int, levels, family, overrides=None, envs=None,
               actions: str = "mean", per_episode: bool = False, progress: bool = False) -> dict:
    """{level key: :func:`run_terrains` result} of a policy at each difficulty d of ``levels``
    on course ``family`` (a preset's name or a CourseConfig) with ``overrides`` and
    ``difficulty = d``, on the same course seeds; one evaluation env serves every level
    (``envs`` keeps it, as run_terrains takes it).  ``progress``: a line per level on stderr."""
    from ..courses import course_config
    from ..sweep import level_key

    out = {}
    envs = {} if envs is None else envs  # one env for every level: one compilation (_env_key)
    for d in levels:
        course = course_config(family, **{**(overrides or {}), "difficulty": float(d)})
        lv = out[level_key(d)] = run_terrains(cfg, model, norm, episodes, seed_base, course=course, envs=envs,
                                              actions=actions, per_episode=per_episode)
        if progress:
            print(f"[evaluate] d = {d:g}: rough {100 * lv['rough']['success_rate']:.1f} % success, "
                  f"{100 * lv['rough']['fall_rate']:.1f} % falls; flat {100 * lv['flat']['success_rate']:.1f} %",
                  file=sys.stderr, flush=True)
    return out


def evaluation_course(course: str = "", course_kw: str = ""):
    """What ``--course`` and ``--course-kw`` name: "" (each policy's own course), a preset's
    name, or, with keys, that preset's :class:`~taichi_quad.courses.CourseConfig` with them
    ("" then stands for the default preset here; the caller rebuilds it on the policy's own)."""
    from ..courses import course_config, parse_course_kw

    if course:
        course_config(course)  # a clear error for an unknown name
    if not course_kw.strip():
        return course
    return course_config(course or "default", **parse_course_kw(course_kw))


def policy_course(cfg, course: str = "", course_kw: str = ""):
    """:func:`evaluation_course` for the policy trained with ``cfg``: the keys go on top of
    ``course``, or of the policy's own course where ``course`` is ""."""
    return evaluation_course(course or cfg.course_name, course_kw) if course_kw.strip() else course


def main(argv=None, description: str = ""):
    ap = argparse.ArgumentParser(description=description or __doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("checkpoint")
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    ap.add_argument("--seed-base", type=int, default=EVAL_SEED_BASE,
                    help="course seeds: rough seed-base, flat seed-base + 1 (default 2**20, the test set; pick another "
                         "base, e.g. 2**20 + 1000, to select checkpoints without touching the test courses)")
    ap.add_argument("--course", default="", help="course preset to evaluate on (default: the one the policy "
                                                 "was trained on): " + ", ".join(COURSES))
    ap.add_argument("--course-kw", default="", help="CourseConfig keys on top of the course, e.g. "
                                                    "'gap_width=7,9,n_obstacles=3' (a range takes lo,hi)")
    ap.add_argument("--actions", default="mean", choices=ACTIONS,
                    help="mean: the deterministic policy (the paper's test); sample: draw actions as in training")
    ap.add_argument("--out", default="")
    ap.add_argument("--levels", type=float, nargs="+", default=None, metavar="D",
                    help="evaluate at each of these course difficulties (CourseConfig.difficulty, on top of --course "
                         "and --course-kw), one env for all: the points of a success-against-difficulty curve, as a "
                         "sweep's --eval-levels computes them, under 'levels' in the output")
    ap.add_argument("--per-episode", action="store_true",
                    help="also write each episode's gait (name, stride CV, duty factors, phases, speed, Froude number, "
                         "cost of transport, time at the joint limits) into --out")
    args = ap.parse_args(argv)
    if args.per_episode and not args.out:
        ap.error("--per-episode needs --out (the per-episode records are not printed)")
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    if args.levels is not None and any(not (np.isfinite(d) and d >= 0) for d in args.levels):
        ap.error(f"--levels: difficulties must be finite and >= 0, got {args.levels}")
    from ..runtime import init

    try:
        course = evaluation_course(args.course, args.course_kw)  # a clear error before anything compiles
    except ValueError as exc:
        ap.error(str(exc))
    init(args.arch)
    cfg, model, norm = load_policy(args.checkpoint)
    course = policy_course(cfg, args.course, args.course_kw)
    out = dict(checkpoint=str(args.checkpoint), seed_base=args.seed_base, course=args.course or cfg.course_name,
               course_kw=args.course_kw, actions=args.actions)
    if args.levels is None:
        out.update(run_terrains(cfg, model, norm, args.episodes, args.seed_base, course=course, actions=args.actions,
                                per_episode=args.per_episode))
    else:
        from ..courses import parse_course_kw

        kw = parse_course_kw(args.course_kw) if args.course_kw.strip() else {}
        out["levels"] = run_levels(cfg, model, norm, args.episodes, args.seed_base, args.levels,
                                   args.course or cfg.course_name, overrides=kw, actions=args.actions,
                                   per_episode=args.per_episode, progress=True)
    shown = {k: ({kk: vv for kk, vv in v.items() if kk not in ("gait_episodes", "obstacles")} if isinstance(v, dict) else v)
             for k, v in out.items() if k != "levels"}
    if "levels" in out:  # the scalars of each level's results (the rest is in --out)
        shown["levels"] = {d: {t: {kk: vv for kk, vv in r.items() if not isinstance(vv, (dict, list))}
                               for t, r in lv.items() if isinstance(r, dict)} for d, lv in out["levels"].items()}
    print(json.dumps(shown, indent=1))
    if args.out:
        from ..provenance import write_json

        cmd = " ".join(["python rl/evaluate.py", *(sys.argv[1:] if argv is None else argv)])
        write_json(args.out, dict(out, command=cmd))  # with the machine, commit and date
