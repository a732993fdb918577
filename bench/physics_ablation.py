"""Where the physics kernel's time goes: the fused step (sim.step(), 4 PD ticks x 10 substeps)
timed with one physics feature switched off at a time, side by side in one run.

Every variant is its own Simulator on the same random courses. Each round draws one sequence
of random joint targets (uniform over the joint ranges, as bench/sim_throughput.py does), stands
every variant's robots in the default stance and steps all variants through the same targets;
the median over rounds is reported. Only sim.step() is timed (physics only: no LiDAR, resets or
copies). A variant that is faster by a fraction f means that feature costs about f of the step,
at these random targets.

  default         ModelConfig() (what training runs)
  no_segments     segment_contacts=False (leg capsules against terrain corners)
  no_outline      body_outline=False (terrain vertices inside the body's rectangle)
  no_speed_limit  speed_limits=False (joint speed clipping, paper Alg. 2)
  no_joint_limit  joint_limits=False (joint position limits)
  no_limits       both limits off
  substeps_6      substeps=6 (dt 1.67 ms instead of 1 ms: passes ModelConfig's stability check)
  clamp_only      the limits as a bare clamp of the joint speeds to their bounds, no impulses
                  (not momentum-conserving: a cost floor, not physics)
  clamp_sweeps    clamp_only's trajectory, plus the real limit sweeps computed at every substep
                  and thrown away (into a field): clamp_only / clamp_sweeps is the sweeps'
                  own cost with the trajectory held fixed

Switching a feature off changes the physics, and with it the states the robots visit (how many
contacts, how many joints at a limit), so the first seven variants mix a feature's compute with
the cost of a different trajectory; the last two separate them for the limits.  These are
costs, not options to take.

    python bench/physics_ablation.py [--envs 512 4096] [--rounds 5] [--steps 40]
"""
import time

import numpy as np
import taichi as ti

import taichi_quad as tq
from taichi_quad.sim import StepKernels
from taichi_quad import dynamics as dyn
from taichi_quad.config import N_JOINTS
from taichi_quad.provenance import bench_parser, bench_start, write_report

VARIANTS = {
    "default": dict(),
    "no_segments": dict(segment_contacts=False),
    "no_outline": dict(body_outline=False),
    "no_speed_limit": dict(speed_limits=False),
    "no_joint_limit": dict(joint_limits=False),
    "no_limits": dict(joint_limits=False, speed_limits=False),
    "substeps_6": dict(substeps=6),
    "clamp_only": dict(),
    "clamp_sweeps": dict(),
}


@ti.func
def _clamp(P: ti.template(), q, vel):
    vlo, vhi = dyn.velocity_bounds(P, q)
    for j in ti.static(range(N_JOINTS)):
        vel[3 + j] = ti.min(ti.max(vel[3 + j], vlo[j]), vhi[j])
    return vel


@ti.data_oriented
class ClampKernels(StepKernels):
    """The step kernels with the limits as a bare clamp."""

    @ti.func
    def _limits(self, e, q, vel, B, Sinv, Dinv):
        return _clamp(self.consts, q, vel)


@ti.data_oriented
class ClampProbeKernels(StepKernels):
    """The clamp plus the real sweeps computed and discarded into ``self.sink``: the same
    trajectory as the clamp, at the sweeps' cost."""

    SINK = 1 << 16

    def __init__(self, *a):
        super().__init__(*a)
        self.sink = ti.field(float, shape=self.SINK)

    @ti.func
    def _limits(self, e, q, vel, B, Sinv, Dinv):
        self.sink[e % self.SINK] += dyn.limit_velocity(self.consts, q, vel, B, Sinv, Dinv).sum()
        return _clamp(self.consts, q, vel)


class ClampSim(tq.Simulator):
    """The limits as a bare clamp (``probe=False``), or the clamp plus the real sweeps computed
    and discarded (``probe=True``): the same trajectory either way."""

    def __init__(self, *a, probe=False, **kw):
        self.kernels_class = ClampProbeKernels if probe else ClampKernels
        super().__init__(*a, **kw)
        self.probe = probe


def ablate(n, rounds, steps, rng):
    pool = tq.CoursePool(rng, size=256)
    sims = {}
    base = tq.ModelConfig()
    lo, hi = np.array(base.joint_lower), np.array(base.joint_upper)
    courses = None
    for name, kw in VARIANTS.items():
        if name.startswith("clamp"):
            sim = ClampSim(n, tq.ModelConfig(**kw), probe=name == "clamp_sweeps")
        else:
            sim = tq.Simulator(n, tq.ModelConfig(**kw))
        if courses is None:
            courses = sim.random_courses(pool)
        else:
            sim.set_terrain(courses)  # every variant on the same courses
        stance = sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.0, x=5.0)
        sim.set_state(np.tile(stance, (n, 1)))
        sim.step(rng.uniform(lo, hi, (n, N_JOINTS)))  # compile
        sim.sync()
        sims[name] = (sim, stance)
    rates = {k: [] for k in sims}
    for _ in range(rounds):
        targets = [rng.uniform(lo, hi, (n, N_JOINTS)) for _ in range(steps)]
        for name, (sim, stance) in sims.items():
            sim.set_state(np.tile(stance, (n, 1)))
            t = 0.0
            for tg in targets:
                sim.set_targets(tg)
                sim.sync()
                t0 = time.perf_counter()
                sim.step()
                sim.sync()
                t += time.perf_counter() - t0
            rates[name].append(n * steps / t)
    med = {k: float(np.median(v)) for k, v in rates.items()}
    return dict(n_envs=n, rounds=rounds, steps=steps,
                variants={k: dict(policy_steps_per_s=med[k], rounds=rates[k], vs_default=med[k] / med["default"])
                          for k in rates})


def markdown(res) -> str:
    lines = [f"Physics-only policy steps/s (median of rounds), `python bench/physics_ablation.py`; {res['machine']}, "
             f"commit {res['commit']}, {res['arch']}", "",
             "| variant | " + " | ".join(f"N = {r['n_envs']}" for r in res["rows"]) + " |",
             "|---|" + "---:|" * len(res["rows"])]
    for name in VARIANTS:
        cells = [f"{r['variants'][name]['policy_steps_per_s']:,.0f} ({r['variants'][name]['vs_default']:.2f}x)"
                 for r in res["rows"]]
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main():
    ap = bench_parser(__doc__, "bench/results/physics_ablation.json")
    ap.add_argument("--envs", type=int, nargs="+", default=[512, 4096])
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--steps", type=int, default=40, help="policy steps per round (a quarter of it at N > 1024)")
    args = ap.parse_args()
    if args.rounds < 1 or args.steps < 1 or any(n < 1 for n in args.envs):
        ap.error("--envs, --rounds and --steps must be >= 1")
    res = bench_start(args)
    rng = np.random.default_rng(0)
    res["rows"] = []
    for n in args.envs:
        r = ablate(n, args.rounds, max(2, args.steps if n <= 1024 else args.steps // 4), rng)
        res["rows"].append(r)
        for k, v in r["variants"].items():
            print(f"N={n:5d} {k:15s} {v['policy_steps_per_s']:10,.0f} policy steps/s ({v['vs_default']:.2f}x)")
    write_report(args.out, res, markdown(res))


if __name__ == "__main__":
    main()
