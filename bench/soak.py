"""Soak test: many env-steps of adversarial actions on random courses, counting what must never
happen.

Envs are split into three action kinds (env i gets kind i % 3):
  bangbang  every joint switches between -1 and +1 every step (a random sign pattern per env)
  extreme   far out-of-range finite values, |a| up to 1e6 (the env must clip them)
  random    uniform in [-1, 1]
Counted: NaN/inf in observations and rewards, joint-limit violations (a joint angle beyond its
limit by more than --limit-tol rad; the limits are impulses, exact in f64, f32 round-off
aside), blow-ups (which env, when, its action kind, what happened next: the env resets it),
episode ends, and the process's memory (RSS) over the run.

    python bench/soak.py [--envs 1024] [--steps 1000] [--out bench/results/soak.json]
    (the default: 1024 envs x 1000 steps = 1.02e6 env-steps; 2-core Xeon, CPU: about a minute)
"""
import time

import numpy as np

import taichi_quad as tq
from taichi_quad.config import N_JOINTS
from taichi_quad.provenance import bench_parser, bench_start, write_json

KINDS = ("bangbang", "extreme", "random")


def rss_mb() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def actions(kind_of, signs, t, rng):
    n = len(kind_of)
    a = rng.uniform(-1.0, 1.0, (n, N_JOINTS))
    bb = kind_of == 0
    a[bb] = signs[bb] * (1.0 if t % 2 else -1.0)
    ex = kind_of == 1
    a[ex] = rng.choice([-1.0, 1.0], (ex.sum(), N_JOINTS)) * 10.0 ** rng.uniform(0.1, 6.0, (ex.sum(), N_JOINTS))
    return a.astype(np.float32)


def soak(envs: int, steps: int, seed: int = 0, limit_tol: float = 1e-4, progress: bool = True) -> dict:
    env = tq.QuadVecEnv(num_envs=envs, autoreset_mode="same_step")
    rng = np.random.default_rng(seed)
    kind_of = np.arange(envs) % len(KINDS)
    signs = rng.choice([-1.0, 1.0], (envs, N_JOINTS))
    lo, hi = np.array(env.config.model.joint_lower), np.array(env.config.model.joint_upper)
    obs, _ = env.reset(seed=seed)
    c = dict(nonfinite_obs=0, nonfinite_reward=0, limit_violations=0, blowups=0, fell=0, success=0, truncated=0)
    c["max_limit_excess_rad"] = 0.0
    c["max_abs_obs"] = 0.0
    blowups, mem = [], []
    per_kind = {k: dict(episodes=0, fell=0, success=0, blowups=0, limit_violations=0) for k in KINDS}
    t0 = time.perf_counter()
    for t in range(steps):
        obs, r, term, trunc, info = env.step(actions(kind_of, signs, t, rng))
        bad_o = ~np.isfinite(obs).all(1)
        c["nonfinite_obs"] += int(bad_o.sum())
        c["nonfinite_reward"] += int((~np.isfinite(r)).sum())
        c["max_abs_obs"] = max(c["max_abs_obs"], float(np.abs(obs[~bad_o]).max()))
        out = env.last_outputs  # the physics state of this step, before the autoreset
        blow = info["blowup"]
        q = out["q"][~blow, 3:].astype(np.float64)
        excess = np.maximum(q - hi, lo - q).max(1)
        viol = excess > limit_tol
        c["limit_violations"] += int(viol.sum())
        c["max_limit_excess_rad"] = max(c["max_limit_excess_rad"], float(excess.max(initial=0.0)))
        done = term | trunc
        c["fell"] += int(info["fell"].sum())
        c["success"] += int(info["success"].sum())
        c["truncated"] += int((trunc & ~blow).sum())
        for i, k in enumerate(KINDS):
            m = kind_of == i
            per_kind[k]["episodes"] += int(done[m].sum())
            per_kind[k]["fell"] += int(info["fell"][m].sum())
            per_kind[k]["success"] += int(info["success"][m].sum())
            per_kind[k]["blowups"] += int(blow[m].sum())
            per_kind[k]["limit_violations"] += int(viol[m[~blow]].sum())
        if blow.any():
            c["blowups"] += int(blow.sum())
            for e in np.nonzero(blow)[0]:
                # what happened next: the env resets it in this step; its new state must be finite
                blowups.append(dict(env=int(e), step=t, kind=KINDS[kind_of[e]],
                                    episode_step=int(info["episode_step"][e]),
                                    reset_finite=bool(np.isfinite(obs[e]).all())))
        if t == 0:
            t0 = time.perf_counter()  # the first step compiled the kernels: time from here
        if t % 20 == 0 or t == steps - 1:
            mem.append((t, rss_mb()))
        if progress and (t + 1) % max(1, steps // 10) == 0:
            rate = t * envs / max(time.perf_counter() - t0, 1e-9)
            print(f"  step {t + 1}/{steps}: {(t + 1) * envs:.2e} env-steps, {rate:,.0f}/s, nan {c['nonfinite_obs']}, "
                  f"limit {c['limit_violations']}, blowups {c['blowups']}, rss {mem[-1][1]:.0f} MB", flush=True)
    wall = time.perf_counter() - t0  # steps 2..steps
    # memory: after the first tenth (allocator and caches warm), growth and a linear trend
    warm = [m for m in mem if m[0] >= steps // 10] or mem
    ts, ms = np.array([m[0] for m in warm], float), np.array([m[1] for m in warm])
    slope = float(np.polyfit(ts, ms, 1)[0]) if len(ts) > 2 else 0.0
    return dict(envs=envs, steps=steps, env_steps=envs * steps, seed=seed, limit_tol_rad=limit_tol, wall_s=wall,
                env_steps_per_s=envs * max(steps - 1, 1) / wall, counts=c, per_kind=per_kind, blowup_events=blowups[:100],
                env_blowup_count=env.blowup_count,
                memory=dict(rss_mb_start=float(ms[0]), rss_mb_end=float(ms[-1]), rss_mb_max=float(max(m[1] for m in mem)),
                            growth_mb=float(ms[-1] - ms[0]), trend_mb_per_1e6_env_steps=slope / envs * 1e6,
                            samples=[[int(a), round(b, 1)] for a, b in mem]))


def main():
    ap = bench_parser(__doc__, "bench/results/soak.json")
    ap.add_argument("--envs", type=int, default=1024)
    ap.add_argument("--steps", type=int, default=1000, help="steps per env")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--limit-tol", type=float, default=1e-4)
    args = ap.parse_args()
    if args.envs < 3 or args.steps < 1:
        ap.error("--envs must be >= 3 and --steps >= 1")
    res = bench_start(args)
    res.update(soak(args.envs, args.steps, args.seed, args.limit_tol))
    c, m = res["counts"], res["memory"]
    ok = c["nonfinite_obs"] == 0 and c["nonfinite_reward"] == 0 and c["limit_violations"] == 0
    res["passed"] = ok
    write_json(args.out, res)
    print(f"{res['env_steps']:.2e} env-steps in {res['wall_s']:.0f} s: non-finite obs {c['nonfinite_obs']}, "
          f"rewards {c['nonfinite_reward']}, limit violations {c['limit_violations']} (worst excess "
          f"{c['max_limit_excess_rad']:.2e} rad), blow-ups {c['blowups']}, episodes fell {c['fell']} / success "
          f"{c['success']} / time limit {c['truncated']}; RSS {m['rss_mb_start']:.0f} -> {m['rss_mb_end']:.0f} MB "
          f"(trend {m['trend_mb_per_1e6_env_steps']:+.1f} MB per 1e6 env-steps) -> {args.out}")
    if not ok:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
