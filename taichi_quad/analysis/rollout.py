"""Recording one episode of a policy on a course, and saving / loading it as ``.npz`` (the
plots read these files, so collecting and plotting are separate and rollouts are reused).

Arrays of a rollout (T = policy steps, 25 Hz; index 0 is the reset state):
``t`` (T+1,) s; ``q``, ``qd`` (T+1, 11); ``action`` (T, 8) in [-1, 1]; ``target`` (T, 8) the joint
position commands, rad; ``foot_contact`` (T+1, 4) bool; ``torque`` (T, 8) mean |tau| over the
step, Nm; ``contact_frac`` (T, 4) the fraction of each step's 1 ms substeps that each lower leg
touched the ground; ``joint_acc`` (T, 8) change of joint speed over the step / 40 ms, rad/s^2; ``lidar``
(T+1, 20) distance / range; ``reward`` (T,) and ``reward_<term>`` (T,); terrain fields
``terrain_heights``, ``terrain_x0``, ``terrain_dx``, ``terrain_boxes``, ``terrain_gaps``,
``terrain_end_x``; scalars ``outcome`` ("success", "fell", "time limit"), ``policy``, ``seed``,
``rough``, ``step_dt``.
"""
from pathlib import Path

import numpy as np

from ..config import N_JOINTS
from ..provenance import ROOT

SHIPPED = ROOT / "policies" / "drs.pt"
BUILTIN = ("random", "stand")
LEG_NAMES = ("front near", "front far", "rear near", "rear far")


class Controller:
    """act(obs (n, 44)) -> actions (n, 8) in [-1, 1]; ``env_kwargs`` for the env it was trained
    on.  ``spec``: a checkpoint or exported policy path, or a built-in ``random`` / ``stand``."""

    def __init__(self, spec: str, seed: int = 0):
        self.spec = str(spec)
        self.rng = np.random.default_rng(seed)
        self.model = self.norm = None
        self.env_kwargs = {}
        if self.spec not in BUILTIN:
            from ..rl.env import env_kwargs
            from ..rl.evaluate import load_policy

            cfg, self.model, self.norm = load_policy(self.spec)
            self.env_kwargs = env_kwargs(cfg)
        self.stance_action = None

    def act(self, obs):
        n = obs.shape[0]
        if self.spec == "random":
            return self.rng.uniform(-1, 1, (n, N_JOINTS)).astype(np.float32)
        if self.spec == "stand":
            return np.tile(self.stance_action, (n, 1)).astype(np.float32)
        from ..rl.evaluate import act

        return np.clip(act(self.model, self.norm, obs), -1, 1)


def add_episode_args(ap, steps_help: str = "stop after this many steps (0: the episode's limit)"):
    """The command-line options that pick an episode: --policy, --seed, --flat, --any-course,
    --steps, --arch (shared by ``analysis/rollout.py`` and ``analysis/video.py``)."""
    ap.add_argument("--policy", default=str(SHIPPED), help="checkpoint, exported policy, or random|stand")
    ap.add_argument("--seed", type=int, default=0, help="first course seed to try")
    ap.add_argument("--flat", action="store_true", help="flat ground instead of rough")
    ap.add_argument("--course", default="", help="course preset (default, challenging); default: the policy's own")
    ap.add_argument("--any-course", action="store_true", help="take the first course, gap and stump or not")
    ap.add_argument("--steps", type=int, default=0, help=steps_help)
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    return ap


def has_gap_and_stump(terrain) -> bool:
    return len(terrain.gaps) > 0 and len(terrain.boxes) > 0


def open_course(ctl: Controller, seed: int, rough: bool, any_course: bool = False, course: str = "", **env_kw):
    """A one-env QuadVecEnv (no autoreset) for ``ctl``'s env config, reset onto the first course
    from ``seed`` upwards with a gap and a stump (or the first course if ``any_course``, or if
    the course holds fewer than two obstacles), of ``course`` (a preset's name or a
    CourseConfig; default: the policy's own).  Returns (env, first observation, the course seed
    used)."""
    import taichi_quad as tq
    from taichi_quad.envs.vector import ensure_taichi

    ensure_taichi()
    kw = dict(ctl.env_kwargs)
    if "config" in kw:
        kw["config"] = kw["config"].replace(curriculum=False)
    if course:
        kw["course"] = course
    env = tq.QuadVecEnv(num_envs=1, rough=rough, autoreset=False, **env_kw, **kw)
    s = seed
    obs, _ = env.reset(seed=s)
    any_course = any_course or env.config.course.n_obstacles < 2
    while not any_course and not has_gap_and_stump(env.course(0)):
        s += 1
        if s > seed + 1000:
            raise RuntimeError("no course with both a gap and a stump in 1000 seeds; use any_course=True")
        obs, _ = env.reset(seed=s)
    ctl.stance_action = env.stance_action
    return env, obs, s


def collect(policy=None, seed: int = 0, rough: bool = True, any_course: bool = False, max_steps: int = 0,
            course: str = "") -> dict:
    """Run one deterministic episode; returns the arrays described in the module docstring."""
    ctl = Controller(policy if policy is not None else SHIPPED, seed)
    env, obs, s = open_course(ctl, seed, rough, any_course, course=course)
    terrain = env.course(0)
    T = max_steps or env.config.max_episode_steps
    rec = {k: [] for k in ("q", "qd", "foot_contact", "lidar")}
    step_rec = {k: [] for k in ("action", "target", "torque", "joint_acc", "contact_frac", "reward")}
    terms = {}

    def snap():
        st = env.state()
        rec["q"].append(st["q"][0])
        rec["qd"].append(st["qd"][0])
        rec["foot_contact"].append(st["foot_contacts"][0])
        rec["lidar"].append(st["lidar"][0])

    snap()
    outcome = "time limit"
    for _ in range(T):
        a = ctl.act(obs)
        obs, r, term, trunc, info = env.step(a)
        out = env.last_outputs
        step_rec["action"].append(a[0])
        step_rec["target"].append(env.last_targets[0].astype(np.float64))
        step_rec["torque"].append(out["mean_abs_torques"][0].astype(np.float64))
        step_rec["joint_acc"].append(out["joint_accelerations"][0].astype(np.float64))
        step_rec["contact_frac"].append(out["foot_contact_fraction"][0].astype(np.float64))
        step_rec["reward"].append(r[0])
        for k, v in info.items():
            if k.startswith("reward_"):
                terms.setdefault(k, []).append(float(v[0]))
        snap()
        if term[0] or trunc[0]:
            outcome = "fell" if info["fell"][0] else "success" if info["success"][0] else \
                "blow-up" if info["blowup"][0] else "time limit"
            break
    dt = env.sim.config.step_dt
    res = {k: np.array(v) for k, v in {**rec, **step_rec}.items()}
    res.update({k: np.array(v) for k, v in terms.items()})
    res["t"] = np.arange(len(rec["q"])) * dt
    res.update(terrain_heights=terrain.heights, terrain_x0=terrain.x0, terrain_dx=terrain.dx,
               terrain_boxes=terrain.boxes, terrain_gaps=terrain.gaps, terrain_end_x=terrain.end_x,
               outcome=outcome, policy=str(ctl.spec), seed=s, rough=rough, step_dt=dt)
    env.close()
    return res


def save(res: dict, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **res)
    return path


def load(path) -> dict:
    with np.load(path, allow_pickle=False) as z:
        d = {k: z[k] for k in z.files}
    for k in ("outcome", "policy"):
        d[k] = str(d[k])
    for k in ("terrain_x0", "terrain_dx", "terrain_end_x", "step_dt"):
        d[k] = float(d[k])
    d["seed"], d["rough"] = int(d["seed"]), bool(d["rough"])
    return d


def terrain_of(d: dict):
    """The :class:`~taichi_quad.terrain.Terrain` a rollout ran on."""
    from ..terrain import Terrain

    return Terrain(heights=d["terrain_heights"], x0=d["terrain_x0"], dx=d["terrain_dx"], boxes=d["terrain_boxes"],
                   gaps=d["terrain_gaps"], end_x=d["terrain_end_x"])
