"""The trainer's configuration: :class:`PPOConfig` (its fields in three groups, :data:`GROUPS`)
and its presets.  The command line is :mod:`taichi_quad.rl.cli`: every field is a flag of
``python rl/ppo.py`` (``--total-steps``, ``--lr``, ...), with its docstring as the help.

Presets:

* ``paper``: appendix A with RLlib's semantics: separate policy and value MLPs [256, 256] tanh
  with a state-dependent log-std (the policy's second output half), lr 5e-5, gamma 0.99,
  lambda 0.95, value-loss coefficient 0.62, entropy 0.00045, clip 0.3, a KL penalty
  (kl_coeff 1.0, x1.5 when the iteration's KL > 2 x 0.01, x0.5 when < 0.005), the squared
  value error clamped at vf_clip 10, minibatches of 20, 20 epochs, 4000 samples per iteration.
  With N envs each env collects ceil(4000 / N) steps per iteration (RLlib's fragment of 200
  with 20 workers is the N = 20 case), so an iteration always holds >= 4000 samples.
* ``parallel``: legged_gym / rsl_rl style for many envs: separate policy and value MLPs
  [128, 128] tanh, 24 steps per env, 4 minibatches, 3 epochs, clip 0.2, lr 1e-3 adapted after
  every minibatch toward KL 0.01, a free (state-independent) log-std starting at -1 (std 0.37),
  entropy coefficient 0.001, advantages normalised, grad-norm clip 1, 6.14 M steps; on
  taichi_quad envs the checkpoint is chosen on selection courses every 50 iterations
  (``select_every``, ``checkpoints/best.pt``; :mod:`~taichi_quad.rl.selection`).
* ``tables``: ``parallel`` as every committed table of the named experiments trained:
  [256, 256] networks, 5 epochs, no checkpoint selection, training in the default 10 substeps,
  the paper's DRS at 4 m/s.  Every experiment of :mod:`taichi_quad.experiments` that names no
  preset trains from it.
"""
import ast
import inspect
import math
from dataclasses import dataclass, fields
from typing import Tuple

TAICHI_QUAD_ENV_PREFIX = "TaichiQuad"
# the sections of --help, in order: each field of PPOConfig is in exactly one
GROUPS = {
    "run": ("preset", "env_id", "envs", "total_steps", "seed", "arch", "torch_threads", "collect_threads", "run_name",
            "out_dir", "checkpoint_every", "resume", "progress", "select_every", "select_episodes"),
    "env": ("reward", "target", "blind", "reward_kw", "env_kw", "gains", "course", "curriculum", "train_env_kw"),
    "algorithm": ("rollout_steps", "train_batch", "gamma", "lam", "hidden", "state_dependent_std", "init_log_std", "lr",
                  "lr_schedule", "desired_kl", "epochs", "minibatches", "minibatch_size", "clip", "vf_coef", "ent_coef",
                  "kl_coeff", "kl_target", "vf_clip", "max_grad_norm", "norm_adv", "obs_norm", "obs_clip"),
}
# options that were measured and not kept (docs/decisions.md), with the value that meant "off"
# (None: a parameter of one, any value): a checkpoint that names one at that value loads
# without it, one that used it is refused (PPOConfig.from_dict)
REMOVED = {"reward_norm": False, "policy_avg": 0.0, "bound_coef": 0.0, "bound_soft": None, "desired_kl_final": 0.0,
           "std_final": 0.0, "anneal_from": None, "activation": "tanh", "grad_clip": "global", "train_course_kw": ""}
GROUP_TITLES = {"run": "run: what to train, where, and the files it writes",
                "env": "env: the taichi_quad env it trains and is evaluated in (taichi_quad ids only)",
                "algorithm": "algorithm: PPO, its networks and its optimiser"}


@dataclass
class PPOConfig:
    """Every option of the trainer; each field is a flag of ``python rl/ppo.py`` (``--total-steps``),
    its docstring the flag's help, its group (:data:`GROUPS`) the section of ``--help`` it is in."""

    # ---- run: what to train, where, and the files it writes
    preset: str = "parallel"
    """the preset whose values the other options start from: 'parallel' (the default command), 'paper' (RLlib's) or 'tables' (what the named experiments' committed tables trained with)"""
    env_id: str = "TaichiQuad-v0"
    """a taichi_quad Gymnasium id (one per course preset, e.g. TaichiQuadChallenging-v0) or any gymnasium.make_vec id"""
    envs: int = 512
    """parallel envs"""
    total_steps: int = 6_144_000
    """env steps to train (the default: 500 iterations of 512 x 24, about 5 min on a 2-core CPU)"""
    seed: int = 0
    """the training seed (policy, courses, exploration)"""
    arch: str = "cpu"
    """Taichi's backend: 'cpu' or 'gpu'"""
    torch_threads: int = 0
    """torch threads for the update (0: min(2, CPUs))"""
    collect_threads: int = 1
    """torch threads while collecting and evaluating: the policy's passes between Taichi kernels run faster on one (docs/throughput.md, 'Torch threads')"""
    run_name: str = ""
    """the run folder's name under --out-dir ("": the env id, the preset and a timestamp)"""
    out_dir: str = "runs"
    """where run folders go"""
    checkpoint_every: int = 25
    """iterations between checkpoints (one is also written at the end and on Ctrl-C)"""
    resume: str = ""
    """a checkpoint file, or a run folder (its newest complete checkpoint), to continue exactly; options not given are the checkpoint's"""
    progress: bool = True
    """show a progress bar"""
    select_every: int = 0
    """> 0: every this many iterations, evaluate the deterministic policy on selection courses and keep the best as checkpoints/best.pt (taichi_quad envs)"""
    select_episodes: int = 128
    """rough and flat selection courses per selection"""
    # ---- env: the taichi_quad env the policy trains and is evaluated in (taichi_quad ids only)
    reward: str = "drs"
    """a reward preset of taichi_quad.envs.rewards.PRESETS (drs, drs-v6, static, baseline, ...)"""
    target: str = "vx"
    """the velocity target the reward tracks: 'vx' or 'vxvy'"""
    blind: bool = False
    """zero the LiDAR in the observation (training and evaluation)"""
    reward_kw: str = ""
    """RewardConfig overrides, 'key=value,...' (e.g. 'acc_scale=1,v_target=6')"""
    env_kw: str = ""
    """EnvConfig overrides, 'key=value,...' (e.g. 'max_episode_steps=1000,course.gap_depth=6,model.substeps=6')"""
    gains: str = "default"
    """PD gains: 'default' (Kp 400, Kd 8/4) or 'paper' (Kp 100, Kd 2/1)"""
    course: str = ""
    """a course preset of taichi_quad.courses.COURSES ('default', 'challenging'); '' = the env id's"""
    curriculum: bool = False
    """the terrain curriculum: per-env difficulty levels, promoted on success and demoted on failure"""
    train_env_kw: str = ""
    """env_kw overrides for the training env alone, on top of env_kw (e.g. 'model.substeps=6'); selection and evaluation keep env_kw's env"""
    # ---- algorithm: PPO, its networks and its optimiser
    rollout_steps: int = 24
    """steps per env per iteration"""
    train_batch: int = 0
    """> 0: rollout_steps = ceil(train_batch / envs) (RLlib's semantics)"""
    gamma: float = 0.99
    """discount"""
    lam: float = 0.95
    """GAE lambda"""
    hidden: Tuple[int, ...] = (128, 128)
    """hidden layer sizes of both networks ([256, 256]: 1.9x the update time, no better; docs/decisions.md)"""
    state_dependent_std: bool = False
    """the policy outputs its log std (RLlib) instead of a free parameter"""
    init_log_std: float = -1.0
    """initial log std of the Gaussian (std 0.37 of the [-1, 1] action range)"""
    lr: float = 1e-3
    """learning rate (Adam)"""
    lr_schedule: str = "adaptive"
    """'fixed', or 'adaptive' (rsl_rl: adapted after every minibatch toward desired_kl)"""
    desired_kl: float = 0.01
    """the adaptive learning rate's KL target"""
    epochs: int = 3
    """epochs per update (5: the same learning per iteration in an update 1.4x as long; docs/decisions.md)"""
    minibatches: int = 4
    """minibatches per epoch (used when minibatch_size is 0)"""
    minibatch_size: int = 0
    """> 0: samples per minibatch instead of a minibatch count"""
    clip: float = 0.2
    """PPO's ratio clip"""
    vf_coef: float = 1.0
    """the value loss's coefficient"""
    ent_coef: float = 0.001
    """the entropy bonus's coefficient"""
    kl_coeff: float = 0.0
    """> 0: RLlib's KL penalty coefficient (adapted toward kl_target); 0: off"""
    kl_target: float = 0.01
    """the KL penalty's target"""
    vf_clip: float = 0.0
    """> 0: clamp the squared value error at this (RLlib's vf_clip_param)"""
    max_grad_norm: float = 1.0
    """clip the gradient norm at this (0: off)"""
    norm_adv: bool = True
    """normalise advantages per minibatch"""
    obs_norm: bool = True
    """normalise observations by a running mean and std"""
    obs_clip: float = 10.0
    """clip normalised observations at +-this"""

    @property
    def is_taichi_quad(self) -> bool:
        return self.env_id.startswith(TAICHI_QUAD_ENV_PREFIX)

    def validate(self):
        if self.preset not in PRESETS:
            raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {self.preset!r}")
        if self.torch_threads < 0 or self.collect_threads < 0:
            raise ValueError(f"torch_threads and collect_threads must be >= 0 (0: min(2, CPUs)), got "
                             f"{self.torch_threads} and {self.collect_threads}")
        for name in ("envs", "total_steps", "epochs", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1")
        if self.lr_schedule not in ("fixed", "adaptive"):
            raise ValueError("lr_schedule: 'fixed' or 'adaptive'")
        if self.select_every < 0 or self.select_episodes < 1:
            raise ValueError(f"select_every must be >= 0 (0: off) and select_episodes >= 1, got "
                             f"{self.select_every} and {self.select_episodes}")
        if self.select_every > 0 and not self.is_taichi_quad:
            raise ValueError("select_every: checkpoint selection needs a taichi_quad env (its courses)")
        if self.rollout_steps < 1 and self.train_batch < 1:
            raise ValueError("rollout_steps or train_batch must be >= 1")
        if not (0 < self.gamma <= 1 and 0 <= self.lam <= 1):
            raise ValueError("gamma in (0, 1], lam in [0, 1]")
        if self.is_taichi_quad:
            self.env_config(training=True)  # raises ValueError on a bad reward, gains, reward_kw, env_kw, train_env_kw

    @property
    def course_name(self) -> str:
        """The course preset: ``course`` if set, else the registered env id's."""
        if self.course:
            return self.course
        from ..envs import env_kwargs

        return env_kwargs(self.env_id).get("course", "default")

    def env_config(self, training: bool = False):
        """The taichi_quad :class:`~taichi_quad.envs.EnvConfig` these options describe; with
        ``training``, the training env's (``train_env_kw`` applied on top of ``env_kw``)."""
        from ..envs.config import EnvConfig

        def build(env_kw):
            return EnvConfig.from_overrides(reward=self.reward, target=self.target, blind=self.blind, gains=self.gains,
                                            reward_kw=self.reward_kw, env_kw=env_kw, course=self.course_name)

        cfg = build(self.env_kw)
        if training and self.train_env_kw.strip():
            try:  # on top of env_kw (a later key wins); an error here names the option
                cfg = build(",".join(t for t in (self.env_kw, self.train_env_kw) if t.strip()))
            except ValueError as exc:
                raise ValueError(f"train_env_kw: {exc}") from None
        return cfg.replace(curriculum=True) if self.curriculum else cfg

    @property
    def steps_per_env(self) -> int:
        return math.ceil(self.train_batch / self.envs) if self.train_batch > 0 else self.rollout_steps

    @classmethod
    def from_dict(cls, d: dict) -> "PPOConfig":
        """A config from a checkpoint's dict; keys of fields that no longer exist are dropped, but
        a checkpoint that used a removed option (:data:`REMOVED`) is a ``ValueError``: without it,
        it would not continue or evaluate as it trained."""
        for k, off in REMOVED.items():
            if off is not None and k in d and d[k] != off:
                raise ValueError(f"this checkpoint trained with {k}={d[k]!r}, an option that was measured and removed "
                                 f"(docs/decisions.md); a checkout before its removal can still use it")
        known = {f.name for f in fields(cls)}
        return cls(**{k: (tuple(v) if k == "hidden" else v) for k, v in d.items() if k in known})


PRESETS = {
    # select_every: only for taichi_quad envs (preset_config), whose courses it evaluates on
    # train_env_kw: train in 6 substeps of 1.67 ms (about 1.6x faster physics), select and
    # evaluate in the default 10 of 1 ms (docs/throughput.md, "Time to a good policy")
    # reward: the paper's DRS with a 6 m/s target instead of 4 ("drs"), which learns to cross the
    # courses sooner (docs/decisions.md)
    "parallel": dict(select_every=50, train_env_kw="model.substeps=6", reward="drs-v6"),
    # what every committed table of the named experiments (taichi_quad/experiments.py) trained
    # with: [256, 256] networks and 5 epochs, no checkpoint selection (each trial evaluates its
    # final policy), the default physics for training too, and the paper's DRS at 4 m/s
    "tables": dict(hidden=(256, 256), epochs=5, select_every=0, train_env_kw="", reward="drs"),
    "paper": dict(
        train_batch=4000, gamma=0.99, lam=0.95, hidden=(256, 256), state_dependent_std=True, init_log_std=0.0, lr=5e-5,
        lr_schedule="fixed", epochs=20, minibatch_size=20, clip=0.3, vf_coef=0.62, ent_coef=0.00045, kl_coeff=1.0,
        kl_target=0.01, vf_clip=10.0, max_grad_norm=0.0, norm_adv=False,
    ),
}


def preset_config(preset: str = "parallel", **overrides) -> PPOConfig:
    """The preset's values, then ``overrides``."""
    if preset not in PRESETS:
        raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {preset!r}")
    kw = {**PRESETS[preset], **overrides, "preset": preset}
    if not str(kw.get("env_id", PPOConfig.env_id)).startswith(TAICHI_QUAD_ENV_PREFIX):
        if "select_every" not in overrides:
            kw["select_every"] = 0  # checkpoint selection evaluates on taichi_quad courses; other envs have none
        if "train_env_kw" not in overrides:
            kw["train_env_kw"] = ""  # a taichi_quad env option
    return PPOConfig(**kw)


def field_docs(cls=PPOConfig) -> dict:
    """{field name: its docstring} of a dataclass whose fields each have a string literal after
    them (the ``--help`` text of its flags)."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body
    out = {}
    for node, nxt in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(nxt, ast.Expr) and isinstance(nxt.value, ast.Constant) \
                and isinstance(nxt.value.value, str):
            out[node.target.id] = " ".join(nxt.value.value.split())
    return out
