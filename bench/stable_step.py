"""The largest time step each engine steps this robot at with its fidelity kept: ours (substeps
per 10 ms PD tick) and MuJoCo (``bench/mujoco_rollout.py``'s model of the same robot, its own
time step), each against its own finest step.

    python bench/stable_step.py [--substeps 10 8 6 5 4 3 2] [--mj-dt 0.001 0.002 0.004 0.005 0.008 0.01 0.02]
    python bench/stable_step.py --contacts explicit implicit --substeps 40 10 5 2 1 --mj-dt --flight

Three checks per engine and step, the same for both (``--envs`` robots each):

* **stand**: start in the stance pose on flat ground, hold it 3 s: the body's final height;
* **drop**: start 1 m above the stance, targets held at the stance, 3 s: the body's height at
  the end, and its height over the landing (the first ``LANDING_S`` = 1 s: the fall, the first
  compression and the rebound), sampled every 10 ms; ``landing lowest`` is the bottom of the
  first compression;
* **random targets**: uniformly random joint targets within the limits, new every 40 ms policy
  step, 5 s: every state finite and every body above the ground at the end.

A step *keeps the fidelity* when every state stays finite, no body ends below the ground, the
stand height is within ``--tol`` (default 1 cm) of that engine's finest step, and so is the
body's height at every sample of the landing (``landing error``, the largest difference over
the first second).  The drop's height at 3 s is reported but not judged: the robot is not at rest
then (ours, after the landing and a hop, tips forward over its planted front feet and keeps
sinking, 5 cm in the last 0.3 s), so it measures the phase of a slow collapse, not the contact
law.
Our config refuses steps its stability check rejects (``ModelConfig``: omega dt <= 1 for the
contact spring on the 0.24 kg foot); those rows say so.  ``--contacts`` runs our rows with each
contact integrator named (``ModelConfig.contact_integrator``; the implicit one has no such
bound), all judged against the explicit integrator at the finest step.  ``--flight`` adds a
check of what contacts do not touch (the same for both integrators): limp robots with random
joint speeds tumbling 0.5 s in the air, the largest |q| error against the same robots at 100
substeps (0.1 ms).  Writes JSON (default
bench/results/stable_step.json) and prints a Markdown table.
"""
import numpy as np

from taichi_quad.config import DEFAULT_STANCE, N_JOINTS, ModelConfig
from taichi_quad.provenance import bench_parser, bench_start, write_json

STAND_S, DROP_S, RANDOM_S = 3.0, 3.0, 5.0
LANDING_S, SAMPLE_S = 1.0, 0.01  # the landing window judged, and its sampling


FLIGHT_S, FLIGHT_REF_SUBSTEPS = 0.5, 100


def flight(substeps: int, n: int, seed: int) -> np.ndarray:
    """The final q of ``n`` limp robots (no PD, no limits) tumbling FLIGHT_S in the air from
    random joint speeds, at ``substeps`` per PD tick."""
    import taichi_quad as tq
    from taichi_quad.model import Model

    kw = dict(substeps=substeps, kp=0.0, kd=0.0, joint_limits=False, speed_limits=False)
    try:
        cfg = ModelConfig(**kw)
    except ValueError:  # the explicit contact bound; nothing touches in flight, where the two are one
        cfg = ModelConfig(contact_integrator="implicit", **kw)
    rng = np.random.default_rng(seed)
    q = np.tile(Model.from_config(cfg).stance_q(*DEFAULT_STANCE, height_above=100.0), (n, 1))
    qd = rng.uniform(-2.0, 2.0, (n, q.shape[1]))
    sim = tq.Simulator(n, cfg)
    sim.set_state(q, qd)
    sim.step(n_ticks=int(round(FLIGHT_S / cfg.pd_dt)))
    return sim.get_state()[0]


def ours(substeps: int, n: int, seed: int, contacts: str = "explicit") -> dict:
    import taichi_quad as tq
    from taichi_quad.model import Model

    try:
        cfg = ModelConfig(substeps=substeps, contact_integrator=contacts)
    except ValueError as exc:
        return dict(refused=str(exc).split(":")[0] + ": " + str(exc).split(";")[0].split(": ", 1)[-1])
    m = Model.from_config(cfg)
    ticks = lambda s: int(round(s / cfg.pd_dt))  # noqa: E731
    out = dict(dt=cfg.dt)
    sim = tq.Simulator(n, cfg)
    sim.set_terrain(tq.Terrain.from_primitives([tq.Flat(0.0)]))
    for name, lift, seconds in (("stand", 0.0, STAND_S), ("drop", 1.0, DROP_S)):
        q0 = np.tile(m.stance_q(*DEFAULT_STANCE, height_above=lift, x=5.0), (n, 1))
        sim.reset_envs(None, q0)
        low, ys = np.inf, []
        for _ in range(ticks(seconds)):
            sim.step(n_ticks=1)
            y = sim.get_state()[0][:, 1]
            low = min(low, float(y.min()))
            ys.append(float(y.mean()))
        q, qd = sim.get_state()
        out[name] = dict(height=float(q[:, 1].mean()), lowest=low, finite=bool(np.isfinite(q).all()),
                         **landing(cfg.pd_dt * np.arange(1, len(ys) + 1), np.array(ys)))
    rng = np.random.default_rng(seed)
    lo, hi = np.array(cfg.joint_lower), np.array(cfg.joint_upper)
    sim.reset_envs(None, np.tile(m.stance_q(*DEFAULT_STANCE, height_above=0.0, x=5.0), (n, 1)))
    for _ in range(int(round(RANDOM_S / cfg.step_dt))):
        sim.step(rng.uniform(lo, hi, (n, N_JOINTS)))
    q, _qd = sim.get_state()
    out["random"] = dict(finite=bool(np.isfinite(q).all()) and int(sim.blowup_count) == 0,
                         below_ground=int((q[:, 1] < 0).sum()))
    return out


def mujoco_engine(dt: float, n: int, seed: int, integrator: str) -> dict:
    import mujoco
    from mujoco import rollout

    from taichi_quad.lab.mujoco_bench import mjcf, stance_state

    cfg = ModelConfig()
    model = mujoco.MjModel.from_xml_string(mjcf(cfg, dt, integrator))
    data = mujoco.MjData(model)
    base = stance_state(model, cfg)
    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    out = dict(dt=dt)
    steps = lambda s: int(round(s / dt))  # noqa: E731
    z_at = 2  # full-physics state: time, then qpos (x, z, pitch, joints)
    from taichi_quad.model import Model

    stance_ctrl = Model.from_config(cfg).stance_q(*DEFAULT_STANCE, height_above=0.0, x=5.0)[None, 3:]
    for name, lift, seconds in (("stand", 0.0, STAND_S), ("drop", 1.0, DROP_S)):
        s0 = base.copy()
        s0[z_at] += lift
        ctrl = np.repeat(stance_ctrl[:, None, :], steps(seconds), axis=1)
        states, _ = rollout.rollout(model, data, s0[None], ctrl, nstep=steps(seconds))
        z = states[0, :, z_at]
        out[name] = dict(height=float(z[-1]), lowest=float(np.nanmin(z)), finite=bool(np.isfinite(states).all()),
                         **landing(dt * np.arange(1, len(z) + 1), z))
    rng = np.random.default_rng(seed)
    lo, hi = np.array(cfg.joint_lower), np.array(cfg.joint_upper)
    nstep = int(round(cfg.step_dt / dt))
    k = int(round(RANDOM_S / cfg.step_dt))
    ctrl = np.repeat(rng.uniform(lo, hi, (n, k, N_JOINTS)), nstep, axis=1)
    states, _ = rollout.rollout(model, data, np.tile(base, (n, 1)), ctrl, nstep=k * nstep)
    z = states[:, -1, z_at]
    out["random"] = dict(finite=bool(np.isfinite(states).all()), below_ground=int((z < 0).sum()))
    return out


def landing(t: np.ndarray, y: np.ndarray) -> dict:
    """The body height ``y`` at times ``t`` (s after release) over the landing window, resampled
    every SAMPLE_S, and the bottom of the first compression (the lowest height in the window)."""
    grid = SAMPLE_S * np.arange(1, int(round(LANDING_S / SAMPLE_S)) + 1)
    path = np.interp(grid, t, y)
    return dict(landing=path.tolist(), landing_lowest=float(path.min()))


def judge(rows: list, tol: float) -> None:
    """Mark each row ``keeps`` (the fidelity above) against the engine's finest step run (ours:
    with explicit contacts, where there is such a row)."""
    ref = next((r for r in sorted(rows, key=lambda r: (r.get("dt", np.inf), r.get("contacts", "explicit") != "explicit"))
                if "refused" not in r), None)
    for r in rows:
        if "refused" in r or ref is None:
            r["keeps"] = False
            continue
        errs = dict(stand=abs(r["stand"]["height"] - ref["stand"]["height"]),
                    landing=float(np.abs(np.array(r["drop"]["landing"]) - np.array(ref["drop"]["landing"])).max()))
        r["height_error"] = dict(errs, drop_at_end=abs(r["drop"]["height"] - ref["drop"]["height"]))
        r["keeps"] = bool(all(r[c]["finite"] for c in ("stand", "drop")) and r["random"]["finite"]
                          and r["random"]["below_ground"] == 0 and all(e <= tol for e in errs.values()))


def main():
    ap = bench_parser(__doc__, "bench/results/stable_step.json")
    ap.add_argument("--substeps", type=int, nargs="+", default=[10, 8, 6, 5, 4, 3, 2])
    ap.add_argument("--mj-dt", type=float, nargs="*", default=[0.001, 0.002, 0.004, 0.005, 0.008, 0.01, 0.02])
    ap.add_argument("--integrator", default="implicitfast", choices=["Euler", "implicit", "implicitfast", "RK4"],
                    help="MuJoCo's integrator")
    ap.add_argument("--contacts", nargs="+", default=["explicit"], choices=["explicit", "implicit"],
                    help="our contact integrators (ModelConfig.contact_integrator) to run at each substep count")
    ap.add_argument("--flight", action="store_true", help="also the passive-flight error at each substep count")
    ap.add_argument("--envs", type=int, default=32, help="robots in the random-target check")
    ap.add_argument("--tol", type=float, default=0.01,
                    help="m: allowed stand and landing height error against the finest step")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    res = bench_start(args, fp64=True)
    res.update(tol=args.tol, envs=args.envs, integrator=args.integrator, ours=[], mujoco=[])
    ref = flight(FLIGHT_REF_SUBSTEPS, args.envs, args.seed) if args.flight else None
    for s in args.substeps:
        fl = {}
        if args.flight:
            fl = dict(flight_error=float(np.abs(flight(s, args.envs, args.seed) - ref).max()))
            print(f"ours, {s} substeps: flight error {fl['flight_error']:.3g}", flush=True)
        for c in args.contacts:
            r = dict(substeps=s, contacts=c, **fl, **ours(s, args.envs, args.seed, c))
            res["ours"].append(r)
            print(f"ours, {s} substeps, {c} contacts: {r}", flush=True)
    res["mujoco_version"] = None
    try:
        import mujoco
    except ImportError:
        mujoco = None
        print("MuJoCo not installed (pip install mujoco): its rows are left out")
    if mujoco is not None and args.mj_dt:
        res["mujoco_version"] = mujoco.__version__
        for dt in args.mj_dt:
            r = mujoco_engine(dt, args.envs, args.seed, args.integrator)
            res["mujoco"].append(r)
            print(f"MuJoCo, dt {dt * 1e3:g} ms: {r}", flush=True)
    for rows in (res["ours"], res["mujoco"]):
        judge(rows, args.tol)
    for name, rows in (("ours", res["ours"]), ("mujoco", res["mujoco"])):
        kept = [r["dt"] for r in rows if r["keeps"]]
        res[f"{name}_largest_dt"] = max(kept) if kept else None
    out = write_json(args.out, res)
    print(f"\nwrote {out}; machine {res['machine']}, commit {res['commit']}\n")
    print("| engine | step (ms) | stand height (m) | landing lowest (m) | landing error (m) | drop height at 3 s (m) | "
          "random: finite, below ground | flight error | keeps the fidelity |")
    print("|---|---:|---:|---:|---:|---:|---|---:|---|")
    for name, rows in (("ours", res["ours"]), ("MuJoCo", res["mujoco"])):
        for r in rows:
            label = f"{name} ({r['substeps']} substeps, {r['contacts']} contacts)" if "substeps" in r else name
            if "refused" in r:
                print(f"| {label} | - | refused: {r['refused']} | | | | | | no |")
                continue
            fl = f"{r['flight_error']:.2g}" if "flight_error" in r else "-"
            err = r.get("height_error", {}).get("landing")
            print(f"| {label} | {r['dt'] * 1e3:g} | {r['stand']['height']:.4f} | {r['drop']['landing_lowest']:.4f} | "
                  f"{'-' if err is None else f'{err:.4f}'} | {r['drop']['height']:.4f} | "
                  f"{r['random']['finite']}, {r['random']['below_ground']} | {fl} | {'yes' if r['keeps'] else 'no'} |")
    print(f"\nlargest step that keeps the fidelity: ours {res['ours_largest_dt']}, MuJoCo {res['mujoco_largest_dt']} s")


if __name__ == "__main__":
    main()
