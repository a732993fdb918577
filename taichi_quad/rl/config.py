"""The trainer's configuration: :class:`PPOConfig`, its presets and the command line.

Every field of :class:`PPOConfig` is a flag of ``python rl/ppo.py`` (``--total-steps``,
``--lr``, ...; ``--help`` lists them).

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
"""
import argparse
import math
from dataclasses import dataclass, fields
from typing import Tuple

TAICHI_QUAD_ENV_PREFIX = "TaichiQuad"


@dataclass
class PPOConfig:
    preset: str = "parallel"
    env_id: str = "TaichiQuad-v0"
    envs: int = 512
    reward: str = "drs"  # taichi_quad envs only: a reward preset (taichi_quad.envs.rewards.PRESETS)
    target: str = "vx"  # taichi_quad envs only
    blind: bool = False  # taichi_quad envs only: LiDAR zeroed
    reward_kw: str = ""  # taichi_quad only: RewardConfig overrides, "key=value,key=value" (e.g. "acc_scale=1")
    env_kw: str = ""  # taichi_quad only: EnvConfig overrides, e.g. "max_episode_steps=1000,course.gap_depth=6"
    gains: str = "default"  # taichi_quad only: "default" (Kp 400, Kd 8/4) or "paper" (Kp 100, Kd 2/1)
    course: str = ""  # taichi_quad only: course preset ("default", "challenging"); "" = the env id's
    curriculum: bool = False  # taichi_quad only: terrain curriculum (per-env difficulty levels)
    # taichi_quad only: CourseConfig overrides for the *training* env alone, "key=value,..."
    # (e.g. "n_obstacles=7": denser obstacles to learn from); the selection courses and every
    # evaluation keep the course that course / env_kw describe, as the curriculum does
    train_course_kw: str = ""
    # taichi_quad only: env_kw overrides for the *training* env alone, applied on top of env_kw
    # (e.g. "model.substeps=6": a coarser, faster simulator to learn in); the selection and every
    # evaluation keep the env that env_kw describes
    train_env_kw: str = ""
    total_steps: int = 6_144_000  # 500 iterations of 512 x 24, ~5 min on the 2-core dev box (docs/throughput.md)
    seed: int = 0
    arch: str = "cpu"
    # torch threads for the update (0: min(2, CPUs)) and while collecting and evaluating: the
    # policy's forward passes between Taichi kernels run faster on one thread, as libgomp's
    # spinning workers and Taichi's compete for the cores (docs/throughput.md, "Torch threads")
    torch_threads: int = 0
    collect_threads: int = 1
    # rollout
    rollout_steps: int = 24  # steps per env per iteration
    train_batch: int = 0  # if > 0: rollout_steps = ceil(train_batch / envs) (RLlib semantics)
    gamma: float = 0.99
    lam: float = 0.95
    # model
    hidden: Tuple[int, ...] = (128, 128)  # [256, 256] until the speed issue: 1.9x the update time, no better
    activation: str = "tanh"  # hidden layers of both networks: "tanh" (RLlib, the paper) or "elu" (rsl_rl)
    state_dependent_std: bool = False
    init_log_std: float = -1.0  # initial log std of the Gaussian (std 0.37 of the [-1, 1] action range)
    # optimisation
    lr: float = 1e-3
    lr_schedule: str = "adaptive"  # "fixed" or "adaptive" (rsl_rl: toward desired_kl per minibatch)
    desired_kl: float = 0.01
    # late-training schedules (0: off). From ``anneal_from`` (a fraction of total_steps) to the
    # end, the adaptive lr's KL target moves linearly to ``desired_kl_final``, and the free
    # log-std is capped at a bound that moves (linearly in log std) from the initial std to ``std_final``
    desired_kl_final: float = 0.0
    std_final: float = 0.0
    anneal_from: float = 0.5
    epochs: int = 3  # 5 until the speed issue: the same learning per iteration, an update 0.70x as long (docs/throughput.md)
    minibatches: int = 4  # used when minibatch_size == 0
    minibatch_size: int = 0
    clip: float = 0.2
    vf_coef: float = 1.0
    ent_coef: float = 0.001
    kl_coeff: float = 0.0  # KL penalty coefficient (RLlib); 0 = off
    kl_target: float = 0.01
    # > 0: rl_games' bounds loss, bound_coef * sum over action dims of the squared excess of the
    # Gaussian's mean beyond +-bound_soft (the env clips actions to [-1, 1]; a mean far beyond
    # has no exploration and no gradient from the surrogate). 0: off
    bound_coef: float = 0.0
    bound_soft: float = 1.1
    vf_clip: float = 0.0  # > 0: clamp the squared value error at this (RLlib vf_clip_param)
    max_grad_norm: float = 1.0
    # "global": one norm over all parameters (rsl_rl); "per_network": the policy's (with its
    # log-std) and the value network's gradients are clipped each to max_grad_norm on its own
    grad_clip: str = "global"
    norm_adv: bool = True
    obs_norm: bool = True
    obs_clip: float = 10.0
    # scale the rewards PPO learns from by a running std of the discounted return (Gymnasium's
    # NormalizeReward; logged rewards stay raw)
    reward_norm: bool = False
    # > 0: also keep an exponential moving average of the networks' weights, decay per
    # iteration (Polyak averaging); checkpoints store it as ``model_avg`` and evaluation and
    # export use it (docs/training.md). 0: off, the last weights are the policy
    policy_avg: float = 0.0
    # > 0: every this many iterations, evaluate the deterministic policy on select_episodes rough +
    # flat selection courses and keep the best as checkpoints/best.pt (taichi_quad envs; rl/selection.py)
    select_every: int = 0
    select_episodes: int = 128
    # io
    run_name: str = ""
    out_dir: str = "runs"
    checkpoint_every: int = 25
    resume: str = ""  # a checkpoint file, or a run folder: its newest complete checkpoint
    progress: bool = True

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
        from .networks import ACTIVATIONS

        if self.activation not in ACTIVATIONS:
            raise ValueError(f"activation: expected one of {sorted(ACTIVATIONS)}, got {self.activation!r}")
        if self.grad_clip not in ("global", "per_network"):
            raise ValueError(f"grad_clip: 'global' or 'per_network', got {self.grad_clip!r}")
        if self.lr_schedule not in ("fixed", "adaptive"):
            raise ValueError("lr_schedule: 'fixed' or 'adaptive'")
        if self.desired_kl_final < 0 or self.std_final < 0 or not 0.0 <= self.anneal_from < 1.0:
            raise ValueError(f"desired_kl_final and std_final must be >= 0 (0: off) and anneal_from in [0, 1), got "
                             f"{self.desired_kl_final}, {self.std_final}, {self.anneal_from}")
        if self.std_final > 0 and self.state_dependent_std:
            raise ValueError("std_final: anneals the free log-std; the state-dependent std has none")
        if self.bound_coef < 0 or self.bound_soft <= 0:
            raise ValueError(f"bound_coef must be >= 0 (0: off) and bound_soft > 0, got {self.bound_coef} and "
                             f"{self.bound_soft}")
        if not 0.0 <= self.policy_avg < 1.0:
            raise ValueError(f"policy_avg: the average's decay per iteration must be in [0, 1), got {self.policy_avg}")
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
            # or train_course_kw

    @property
    def course_name(self) -> str:
        """The course preset: ``course`` if set, else the registered env id's."""
        if self.course:
            return self.course
        from ..envs import env_kwargs

        return env_kwargs(self.env_id).get("course", "default")

    def env_config(self, training: bool = False):
        """The taichi_quad :class:`~taichi_quad.envs.EnvConfig` these options describe; with
        ``training``, the training env's (``train_env_kw`` applied on top of ``env_kw``, then
        ``train_course_kw`` to its course)."""
        from ..envs.config import EnvConfig

        env_kw = self.env_kw
        if training and self.train_env_kw.strip():
            try:  # its own keys checked on their own, so that an error names the option
                EnvConfig.from_overrides(reward=self.reward, target=self.target, blind=self.blind, gains=self.gains,
                                         reward_kw=self.reward_kw, env_kw=self.train_env_kw, course=self.course_name)
            except ValueError as exc:
                raise ValueError(f"train_env_kw: {exc}") from None
            env_kw = ",".join(t for t in (env_kw, self.train_env_kw) if t.strip())  # a later key wins
        cfg = EnvConfig.from_overrides(reward=self.reward, target=self.target, blind=self.blind, gains=self.gains,
                                       reward_kw=self.reward_kw, env_kw=env_kw, course=self.course_name)
        if training and self.train_course_kw.strip():
            from ..courses import CourseConfig
            from ..envs.config import _scalar_fields, parse_kv

            # the keys env_kw's course.* accepts, applied on top of them (CourseConfig checks the values)
            kw = parse_kv(self.train_course_kw, _scalar_fields(CourseConfig), "train_course_kw")
            cfg = cfg.replace(course=cfg.course.replace(**kw))
        return cfg.replace(curriculum=True) if self.curriculum else cfg

    @property
    def steps_per_env(self) -> int:
        return math.ceil(self.train_batch / self.envs) if self.train_batch > 0 else self.rollout_steps

    @classmethod
    def from_dict(cls, d: dict) -> "PPOConfig":
        """A config from a checkpoint's dict; keys of fields that no longer exist are dropped."""
        known = {f.name for f in fields(cls)}
        return cls(**{k: (tuple(v) if k == "hidden" else v) for k, v in d.items() if k in known})


PRESETS = {
    # select_every: only for taichi_quad envs (preset_config), whose courses it evaluates on
    # train_env_kw: train in 6 substeps of 1.67 ms (about 1.6x faster physics), select and
    # evaluate in the default 10 of 1 ms (docs/throughput.md, "Time to a good policy")
    # reward: the paper's DRS with a 6 m/s target instead of 4 ("drs"), which learns to cross the
    # courses sooner (docs/throughput.md, "The reward")
    "parallel": dict(select_every=50, train_env_kw="model.substeps=6", reward="drs-v6"),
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


def parse_config(argv=None, description: str = "") -> PPOConfig:
    """CLI -> PPOConfig: the preset's values first, then any flag given explicitly.  With
    ``--resume``: the checkpoint's config first (but for ``progress`` and ``arch``), then the flags."""
    p = argparse.ArgumentParser(description=description or __doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    for f in fields(PPOConfig):
        flag = "--" + f.name.replace("_", "-")
        if f.type in (bool, "bool"):
            p.add_argument(flag, type=lambda s: s.lower() in ("1", "true", "yes", "on"), default=None,
                           metavar="BOOL")
        elif f.name == "hidden":
            p.add_argument(flag, type=int, nargs="+", default=None)
        else:
            typ = {"int": int, "float": float, "str": str}.get(f.type if isinstance(f.type, str) else f.type.__name__, str)
            p.add_argument(flag, type=typ, default=None)
    args = vars(p.parse_args(argv))
    preset = args.get("preset") or PPOConfig.preset
    if preset not in PRESETS:
        p.error(f"--preset: expected one of {sorted(PRESETS)}")
    kw = {k: (tuple(v) if k == "hidden" else v) for k, v in args.items() if v is not None and k != "preset"}
    if kw.get("resume"):
        # a resume trains on with the checkpoint's config: every option not given on the command
        # line is the checkpoint's (not today's default), so an older run resumes as it was made
        from .checkpoint import find_resumable, load_checkpoint

        stored = load_checkpoint(find_resumable(kw["resume"]))["config"]
        base = {k: v for k, v in stored.items() if k not in ("resume", "progress", "arch")}
        if args.get("preset"):
            base["preset"] = args["preset"]
        cfg = PPOConfig.from_dict({**base, **kw})
    else:
        cfg = preset_config(preset, **kw)
    try:
        cfg.validate()
    except ValueError as e:
        p.error(str(e))
    return cfg
