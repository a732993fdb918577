"""Scale of each reward term on our simulator, per policy step, for four behaviours.

Behaviours (64 envs each, rough courses, 300 policy steps = 12 s, finished envs reset):
  random   uniformly random actions in [-1, 1] every step (an untrained policy's exploration)
  smooth   random actions low-passed (AR(1), 0.9) -- a calmer untrained policy
  gait     a scripted 2 Hz bounding pattern around the stance (a crude moving gait)
  stand    the default stance held still

For each, the mean per alive step of every DRS term with the paper's literal coefficients
(penalty_scale 1, unclipped velocity term), for both ways of computing qdd, and the
discounted (gamma 0.99) return of living at that rate compared with P_fall = -300.

    python bench/reward_scales.py [--out bench/results/reward_scales.json]
"""
import numpy as np

import taichi_quad as tq
from taichi_quad.config import N_JOINTS
from taichi_quad.envs.rewards import RewardConfig, reward_terms
from taichi_quad.provenance import bench_parser, bench_start, write_json


def behaviour_actions(kind, env, rng, t, prev):
    n = env.num_envs
    stance = env.stance_action
    if kind == "random":
        return rng.uniform(-1, 1, (n, N_JOINTS))
    if kind == "smooth":
        return np.clip(0.9 * prev + 0.1 * rng.uniform(-1, 1, (n, N_JOINTS)) * 4.0, -1, 1)
    if kind == "gait":
        phase = 2 * np.pi * 2.0 * t * env.sim.config.step_dt
        front = np.array([1, 0, 1, 0, 0, 0, 0, 0], bool)
        a = np.tile(stance, (n, 1))
        s = np.where(front, np.sin(phase), np.sin(phase + np.pi))
        a[:, 0::2] += 0.35 * s[0::2]
        a[:, 1::2] += 0.25 * np.cos(phase + np.where(front, 0, np.pi)[1::2])
        return np.clip(a, -1, 1)
    return np.tile(stance, (n, 1))


def main():
    ap = bench_parser(__doc__, "bench/results/reward_scales.json")
    ap.add_argument("--steps", type=int, default=300)
    ap.add_argument("--envs", type=int, default=64)
    args = ap.parse_args()
    head = bench_start(args)
    env = tq.QuadVecEnv(num_envs=args.envs, reward=RewardConfig.paper(), autoreset_mode="same_step")
    literal = RewardConfig.paper(mode="drs")
    default = RewardConfig(mode="drs")
    rows = []
    for kind in ("random", "smooth", "gait", "stand"):
        rng = np.random.default_rng(0)
        env.reset(seed=0)
        prev = np.zeros((args.envs, N_JOINTS))
        acc = {"velocity": [], "torque": [], "joint_acc[step]": [], "joint_acc[substep]": [], "vx": [],
               "default_total": [], "literal_total": []}
        falls = 0
        alive_steps = 0
        for t in range(args.steps):
            a = behaviour_actions(kind, env, rng, t, prev)
            prev = a
            x0 = env.state()["q"][:, 0]
            _, _, term, trunc, info = env.step(a)
            sim = env.sim
            alive = ~(info["fell"] | info["blowup"])
            # recompute the terms from the simulator's outputs of this step (before resets touch
            # them: outputs are per env and reset only clears the envs that finished)
            x1 = info["x"]
            base = dict(vx=(x1 - x0) / 0.04, vy=np.zeros_like(x1), dx=x1 - x0, pitch=np.zeros_like(x1),
                        pitch_prev=np.zeros_like(x1), tau_abs=info["torque"], tau_max=np.array(sim.config.torque_limit),
                        contacts=sim.foot_contacts, fell=np.zeros_like(alive), success=np.zeros_like(alive))
            t_step = reward_terms(literal, qdd_sq=sim.joint_accelerations.astype(float) ** 2, **base)
            t_sub = reward_terms(literal, qdd_sq=sim.joint_acceleration_sq.astype(float), **base)
            t_def = reward_terms(default, qdd_sq=sim.joint_accelerations.astype(float) ** 2, **base)
            keep = alive & ~(term | trunc)
            acc["velocity"].append(t_step["velocity"][keep])
            acc["torque"].append(t_step["torque"][keep])
            acc["joint_acc[step]"].append(t_step["joint_acc"][keep])
            acc["joint_acc[substep]"].append(t_sub["joint_acc"][keep])
            acc["vx"].append(base["vx"][keep])
            acc["default_total"].append(sum(t_def.values())[keep])
            acc["literal_total"].append(sum(t_step.values())[keep])
            falls += int(info["fell"].sum())
            alive_steps += int(keep.sum())
        row = dict(behaviour=kind, falls_per_1000_steps=1000 * falls / max(alive_steps, 1))
        for k, v in acc.items():
            v = np.concatenate(v)
            row[k] = dict(mean=float(v.mean()), p1=float(np.percentile(v, 1)), p99=float(np.percentile(v, 99)))
        rows.append(row)
        print(kind, {k: round(v["mean"], 3) if isinstance(v, dict) else v for k, v in row.items()}, flush=True)
    write_json(args.out, dict(head, rows=rows, steps=args.steps, envs=args.envs))
    print("\nLiteral paper coefficients (scales 1, unclipped velocity term), mean per alive step (p1 = 1st percentile):")
    print("| behaviour | mean vx m/s | velocity term | torque term | joint_acc term, qdd = step | joint_acc term, qdd = substep | falls per 1000 steps |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    for r in rows:
        print(f"| {r['behaviour']} | {r['vx']['mean']:.2f} | {r['velocity']['mean']:.2f} | {r['torque']['mean']:.3f} | "
              f"{r['joint_acc[step]']['mean']:.2f} (p1 {r['joint_acc[step]']['p1']:.1f}) | "
              f"{r['joint_acc[substep]']['mean']:.1f} (p1 {r['joint_acc[substep]']['p1']:.0f}) | {r['falls_per_1000_steps']:.1f} |")
    print("\nTotal reward per alive step; living beats falling at gamma 0.99 only above -300 (1 - 0.99) = -3:")
    print("| behaviour | literal paper (drs) | our default (drs: huber velocity term, delta 0.5 m/s; acc_scale 0.002; qdd = step) |")
    print("|---|---:|---:|")
    for r in rows:
        print(f"| {r['behaviour']} | {r['literal_total']['mean']:.2f} | {r['default_total']['mean']:.2f} |")


if __name__ == "__main__":
    main()
