"""PPO for taichi_quad (and any Gymnasium env id), in one readable file.

    python rl/ppo.py --envs 512                       # the 'parallel' preset on TaichiQuad-v0
    python rl/ppo.py --preset paper --envs 512        # the paper's RLlib hyperparameters
    python rl/ppo.py --env-id Pendulum-v1 --envs 16   # any gymnasium.make_vec id
    python rl/ppo.py --resume runs/<name>/checkpoints/last.pt

Every field of :class:`PPOConfig` is a command-line flag (``--total-steps``, ``--lr``, ...);
``--help`` lists them.  A run folder ``runs/<name>/`` gets ``config.json`` (full config and git
commit), ``metrics.jsonl`` (one line per iteration), TensorBoard event files and
``checkpoints/`` (every ``--checkpoint-every`` iterations, at the end and on Ctrl-C).

Presets:

* ``paper``: appendix A with RLlib's semantics: separate policy and value MLPs [256, 256] tanh
  with a state-dependent log-std (the policy's second output half), lr 5e-5, gamma 0.99,
  lambda 0.95, value-loss coefficient 0.62, entropy 0.00045, clip 0.3, a KL penalty
  (kl_coeff 1.0, x1.5 when the iteration's KL > 2 x 0.01, x0.5 when < 0.005), the squared
  value error clamped at vf_clip 10, minibatches of 20, 20 epochs, 4000 samples per iteration.
  With N envs each env collects ceil(4000 / N) steps per iteration (RLlib's fragment of 200
  with 20 workers is the N = 20 case), so an iteration always holds >= 4000 samples.
* ``parallel``: legged_gym / rsl_rl style for many envs: 24 steps per env, 4 minibatches,
  5 epochs, clip 0.2, lr 1e-3 adapted after every minibatch toward KL 0.01, a free
  (state-independent) log-std starting at -1 (std 0.37), entropy coefficient 0.001,
  advantages normalised, grad-norm clip 1.

Both: observation normalisation with running statistics (saved in checkpoints), GAE as a pure
function of rewards, values, terminations and truncations, and truncated episodes bootstrapped
from V(final_obs).
"""
import argparse
import dataclasses
import json
import math
import os
import random
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Optional, Tuple

import numpy as np
import torch
import torch.nn as nn

_T_PROCESS = time.time()  # wall-clock origin of this process (metrics' wall_s counts from here)
ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))


# ======================================================================
# Config
# ======================================================================
@dataclass
class PPOConfig:
    preset: str = "parallel"
    env_id: str = "TaichiQuad-v0"
    envs: int = 512
    reward: str = "drs"  # taichi_quad envs only
    target: str = "vx"  # taichi_quad envs only
    blind: bool = False  # taichi_quad envs only: LiDAR zeroed
    reward_kw: str = ""  # taichi_quad only: RewardConfig overrides, "key=value,key=value" (e.g. "acc_scale=1")
    env_kw: str = ""  # taichi_quad only: EnvConfig overrides, e.g. "max_episode_steps=1000,init_force=50"
    gains: str = "default"  # taichi_quad only: "default" (Kp 400, Kd 8/4) or "paper" (Kp 100, Kd 2/1)
    total_steps: int = 10_000_000  # 11.5 min on the 2-core dev box; see README "Results"
    seed: int = 0
    arch: str = "cpu"
    # rollout
    rollout_steps: int = 24  # steps per env per iteration
    train_batch: int = 0  # if > 0: rollout_steps = ceil(train_batch / envs) (RLlib semantics)
    gamma: float = 0.99
    lam: float = 0.95
    # model
    hidden: Tuple[int, ...] = (256, 256)
    state_dependent_std: bool = False
    init_log_std: float = -1.0  # initial log std of the Gaussian (std 0.37 of the [-1, 1] action range)
    # optimisation
    lr: float = 1e-3
    lr_schedule: str = "adaptive"  # "fixed" or "adaptive" (rsl_rl: toward desired_kl per minibatch)
    desired_kl: float = 0.01
    epochs: int = 5
    minibatches: int = 4  # used when minibatch_size == 0
    minibatch_size: int = 0
    clip: float = 0.2
    vf_coef: float = 1.0
    ent_coef: float = 0.001
    kl_coeff: float = 0.0  # KL penalty coefficient (RLlib); 0 = off
    kl_target: float = 0.01
    vf_clip: float = 0.0  # > 0: clamp the squared value error at this (RLlib vf_clip_param)
    max_grad_norm: float = 1.0
    norm_adv: bool = True
    obs_norm: bool = True
    obs_clip: float = 10.0
    # io
    run_name: str = ""
    out_dir: str = "runs"
    checkpoint_every: int = 25
    resume: str = ""
    progress: bool = True
    device: str = "cpu"

    def validate(self):
        if self.preset not in PRESETS:
            raise ValueError(f"preset: expected one of {sorted(PRESETS)}, got {self.preset!r}")
        for name in ("envs", "total_steps", "epochs", "checkpoint_every"):
            if getattr(self, name) < 1:
                raise ValueError(f"{name}: must be >= 1")
        if self.lr_schedule not in ("fixed", "adaptive"):
            raise ValueError("lr_schedule: 'fixed' or 'adaptive'")
        if self.rollout_steps < 1 and self.train_batch < 1:
            raise ValueError("rollout_steps or train_batch must be >= 1")
        if not (0 < self.gamma <= 1 and 0 <= self.lam <= 1):
            raise ValueError("gamma in (0, 1], lam in [0, 1]")
        if self.gains not in ("default", "paper"):
            raise ValueError(f"gains: expected 'default' or 'paper', got {self.gains!r}")
        if self.env_id.startswith("TaichiQuad"):
            quad_env_kwargs(self)  # raises ValueError on a bad reward_kw / env_kw

    @property
    def steps_per_env(self) -> int:
        return math.ceil(self.train_batch / self.envs) if self.train_batch > 0 else self.rollout_steps


PRESETS = {
    "parallel": dict(),
    "paper": dict(
        train_batch=4000, gamma=0.99, lam=0.95, hidden=(256, 256), state_dependent_std=True, init_log_std=0.0, lr=5e-5,
        lr_schedule="fixed", epochs=20, minibatch_size=20, clip=0.3, vf_coef=0.62, ent_coef=0.00045, kl_coeff=1.0,
        kl_target=0.01, vf_clip=10.0, max_grad_norm=0.0, norm_adv=False,
    ),
}


def parse_config(argv=None) -> PPOConfig:
    """CLI -> PPOConfig: the preset's values first, then any flag given explicitly."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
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
    kw = dict(PRESETS[preset])
    kw.update({k: (tuple(v) if k == "hidden" else v) for k, v in args.items() if v is not None})
    kw["preset"] = preset
    cfg = PPOConfig(**kw)
    try:
        cfg.validate()
    except ValueError as e:
        p.error(str(e))
    return cfg


# ======================================================================
# Pure pieces (tested on their own)
# ======================================================================
def gae(rewards, values, next_values, terminations, truncations, gamma: float, lam: float):
    """Generalised advantage estimation over a rollout, arrays shaped (T, N).

    ``next_values[t]`` is V of the state reached after step t -- for a step that ended an
    episode, V(final_obs).  A termination cuts the bootstrap (no value after the end); a
    truncation keeps it (the episode was cut, not finished).  Either way the advantage
    recursion does not run across the episode boundary.  Returns (advantages, returns).
    """
    T = rewards.shape[0]
    adv = torch.zeros_like(rewards)
    last = torch.zeros_like(rewards[0])
    not_term = 1.0 - terminations.float()
    not_done = 1.0 - torch.maximum(terminations.float(), truncations.float())
    for t in reversed(range(T)):
        delta = rewards[t] + gamma * not_term[t] * next_values[t] - values[t]
        last = delta + gamma * lam * not_done[t] * last
        adv[t] = last
    return adv, adv + values


def adapt_kl_coeff(kl_coeff: float, kl: float, kl_target: float) -> float:
    """RLlib's once-per-iteration update of the KL penalty coefficient."""
    if kl > 2.0 * kl_target:
        return kl_coeff * 1.5
    if kl < 0.5 * kl_target:
        return kl_coeff * 0.5
    return kl_coeff


def adapt_lr(lr: float, kl: float, desired_kl: float, lo: float = 1e-5, hi: float = 1e-2) -> float:
    """rsl_rl's adaptive learning rate, applied after each minibatch."""
    if kl > 2.0 * desired_kl:
        return max(lo, lr / 1.5)
    if kl < desired_kl / 2.0 and kl > 0.0:
        return min(hi, lr * 1.5)
    return lr


def value_loss(v, v_target, vf_clip: float):
    """Squared value error, clamped at ``vf_clip`` when > 0 (RLlib: zero gradient beyond)."""
    se = (v - v_target) ** 2
    return torch.clamp(se, 0.0, vf_clip).mean() if vf_clip > 0 else se.mean()


def gaussian_kl(mu0, log_std0, mu1, log_std1):
    """KL(N0 || N1) of diagonal Gaussians, summed over action dims."""
    var0, var1 = torch.exp(2 * log_std0), torch.exp(2 * log_std1)
    return (log_std1 - log_std0 + (var0 + (mu0 - mu1) ** 2) / (2 * var1) - 0.5).sum(-1)


class RunningNorm:
    """Running mean / variance of observations (parallel Welford), clipped normalisation."""

    def __init__(self, dim: int, clip: float = 10.0):
        self.mean = np.zeros(dim)
        self.var = np.ones(dim)
        self.count = 1e-4
        self.clip = clip

    def update(self, x: np.ndarray):
        x = x.reshape(-1, self.mean.shape[0]).astype(np.float64)
        bm, bv, bc = x.mean(0), x.var(0), x.shape[0]
        delta = bm - self.mean
        tot = self.count + bc
        self.mean = self.mean + delta * bc / tot
        self.var = (self.var * self.count + bv * bc + delta**2 * self.count * bc / tot) / tot
        self.count = tot

    def __call__(self, x):
        return np.clip((x - self.mean) / np.sqrt(self.var + 1e-8), -self.clip, self.clip).astype(np.float32)

    def state_dict(self):
        return dict(mean=self.mean.copy(), var=self.var.copy(), count=self.count, clip=self.clip)

    def load_state_dict(self, d):
        self.mean, self.var, self.count, self.clip = d["mean"].copy(), d["var"].copy(), d["count"], d["clip"]


# ======================================================================
# Networks
# ======================================================================
def mlp(sizes, out_gain):
    layers = []
    for i in range(len(sizes) - 1):
        lin = nn.Linear(sizes[i], sizes[i + 1])
        last = i == len(sizes) - 2
        nn.init.orthogonal_(lin.weight, out_gain if last else math.sqrt(2))
        nn.init.zeros_(lin.bias)
        layers += [lin] if last else [lin, nn.Tanh()]
    return nn.Sequential(*layers)


class ActorCritic(nn.Module):
    """Separate policy and value MLPs (RLlib's default without vf_share_layers)."""

    def __init__(self, obs_dim, act_dim, hidden=(256, 256), state_dependent_std=False, init_log_std=0.0):
        super().__init__()
        self.state_dependent_std = state_dependent_std
        out = 2 * act_dim if state_dependent_std else act_dim
        self.pi = mlp([obs_dim, *hidden, out], 0.01)
        self.v = mlp([obs_dim, *hidden, 1], 1.0)
        self.act_dim = act_dim
        if state_dependent_std:
            with torch.no_grad():
                self.pi[-1].bias[act_dim:] = init_log_std
        else:
            self.log_std = nn.Parameter(torch.full((act_dim,), float(init_log_std)))

    def dist_params(self, obs):
        out = self.pi(obs)
        if self.state_dependent_std:
            mu, log_std = out[..., : self.act_dim], out[..., self.act_dim:]
        else:
            mu, log_std = out, self.log_std.expand_as(out)
        return mu, torch.clamp(log_std, -5.0, 2.0)

    def value(self, obs):
        return self.v(obs).squeeze(-1)

    @staticmethod
    def log_prob(mu, log_std, a):
        return (-0.5 * ((a - mu) / torch.exp(log_std)) ** 2 - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)

    @staticmethod
    def entropy(log_std):
        return (log_std + 0.5 * math.log(2 * math.pi * math.e)).sum(-1)

    def act(self, obs, deterministic=False):
        mu, log_std = self.dist_params(obs)
        a = mu if deterministic else mu + torch.exp(log_std) * torch.randn_like(mu)
        return a, self.log_prob(mu, log_std, a), mu, log_std


# ======================================================================
# Env construction
# ======================================================================
def parse_kv(text: str, allowed, what: str) -> dict:
    """ "a=1,b=none,c=huber" -> {"a": 1.0, "b": None, "c": "huber"}; keys must be in ``allowed``."""
    out = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        if "=" not in item:
            raise ValueError(f"{what}: expected key=value, got {item!r}")
        k, v = (t.strip() for t in item.split("=", 1))
        if k not in allowed:
            raise ValueError(f"{what}: unknown key {k!r}; known: {', '.join(sorted(allowed))}")
        if v.lower() == "none":
            out[k] = None
        elif v.lower() in ("true", "false"):
            out[k] = v.lower() == "true"
        else:
            try:
                out[k] = int(v) if v.lstrip("+-").isdigit() else float(v)
            except ValueError:
                out[k] = v
    return out


def quad_env_kwargs(cfg: PPOConfig) -> dict:
    """The taichi_quad env's constructor kwargs for this config (used by training and evaluation)."""
    from taichi_quad.config import ModelConfig
    from taichi_quad.envs.rewards import RewardConfig, make_reward
    from taichi_quad.envs.vector import EnvConfig

    rkw = parse_kv(cfg.reward_kw, {f.name for f in fields(RewardConfig)} - {"mode"}, "reward_kw")
    rkw.setdefault("target", cfg.target)
    reward = make_reward(cfg.reward, **rkw)
    ekw = parse_kv(cfg.env_kw, {"max_episode_steps", "start_x", "init_force", "pool_size", "obs_clip"}, "env_kw")
    model = ModelConfig.paper() if cfg.gains == "paper" else ModelConfig()
    config = EnvConfig(model=model, reward=reward, blind=cfg.blind, **ekw)
    return dict(config=config)


def make_env(cfg: PPOConfig, seed_offset: int = 0):
    import gymnasium as gym

    import taichi_quad as tq

    if cfg.env_id in tq.envs.ENV_IDS:
        from taichi_quad.envs.vector import ensure_taichi

        ensure_taichi(cfg.arch)  # main() initialises Taichi; library callers may have already
        return gym.make_vec(cfg.env_id, num_envs=cfg.envs, **quad_env_kwargs(cfg))
    # SAME_STEP autoreset so that a finished env's true last observation is in final_obs
    env = gym.make_vec(cfg.env_id, num_envs=cfg.envs, vectorization_mode="sync",
                       vector_kwargs=dict(autoreset_mode=gym.vector.AutoresetMode.SAME_STEP))
    return gym.wrappers.vector.RecordEpisodeStatistics(env)


def git_commit() -> str:
    try:
        return subprocess.check_output(["git", "rev-parse", "HEAD"], cwd=ROOT, text=True,
                                       stderr=subprocess.DEVNULL).strip()
    except Exception:
        return "unknown"


# ======================================================================
# Checkpoints
# ======================================================================
CKPT_VERSION = 1
# fields that may differ between a checkpoint and the run that resumes it
RESUMABLE_CHANGES = {"total_steps", "resume", "progress", "checkpoint_every", "run_name", "out_dir"}


def save_checkpoint(path: Path, trainer: "Trainer"):
    path.parent.mkdir(parents=True, exist_ok=True)
    env_state = trainer.env.get_state_dict() if hasattr(trainer.env, "get_state_dict") else None
    d = dict(
        version=CKPT_VERSION, config=dataclasses.asdict(trainer.cfg), model=trainer.model.state_dict(),
        optimizer=trainer.opt.state_dict(), obs_norm=trainer.norm.state_dict() if trainer.norm else None,
        kl_coeff=trainer.kl_coeff, lr=trainer.lr, iteration=trainer.iteration, global_step=trainer.global_step,
        rng=dict(torch=torch.get_rng_state(), numpy=np.random.get_state(), python=random.getstate()),
        env_state=env_state, obs=trainer.obs, episode_stats=trainer.ep_window, wall_s=trainer.wall_s(),
    )
    tmp = path.with_suffix(".tmp")
    torch.save(d, tmp)
    os.replace(tmp, path)  # never a half-written checkpoint


def export_policy(checkpoint, out, **meta) -> Path:
    """Write the inference part of a checkpoint (config, networks, observation normaliser: ~0.6 MB,
    no optimiser or env state) to ``out``; ``meta`` (e.g. evaluation results) is stored with it.
    :func:`load_checkpoint` with ``policy_ok=True`` (and so ``rl/evaluate.py``) reads it."""
    d = load_checkpoint(checkpoint)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    p = dict(version=CKPT_VERSION, kind="policy", config=d["config"], model=d["model"], obs_norm=d["obs_norm"],
             iteration=d["iteration"], global_step=d["global_step"], wall_s=d.get("wall_s"),
             source=str(checkpoint), git_commit=git_commit(), meta=meta)
    tmp = out.with_suffix(".tmp")
    torch.save(p, tmp)
    os.replace(tmp, out)
    return out


def load_checkpoint(path, cfg: Optional[PPOConfig] = None, policy_ok: bool = False) -> dict:
    """Load and check a checkpoint (or, with ``policy_ok``, an exported policy); clear errors
    for missing, corrupted or mismatched files."""
    path = Path(path)
    if not path.is_file():
        raise SystemExit(f"error: checkpoint {path} does not exist")
    try:
        d = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as exc:
        raise SystemExit(f"error: checkpoint {path} is not a readable checkpoint ({type(exc).__name__}: {exc})")
    if not isinstance(d, dict) or d.get("version") != CKPT_VERSION or "model" not in d:
        raise SystemExit(f"error: {path} is not a taichi_quad PPO checkpoint (version {CKPT_VERSION})")
    if d.get("kind") == "policy" and not policy_ok:
        raise SystemExit(f"error: {path} is an exported policy (networks only); training needs a full checkpoint "
                         "from runs/<name>/checkpoints/")
    if cfg is not None:
        diff = {k: (d["config"].get(k), v) for k, v in dataclasses.asdict(cfg).items()
                if k not in RESUMABLE_CHANGES and _norm(d["config"].get(k)) != _norm(v)}
        if diff:
            lines = ", ".join(f"{k}: checkpoint {a!r} vs now {b!r}" for k, (a, b) in sorted(diff.items()))
            raise SystemExit(f"error: checkpoint {path} was made with a different config ({lines})")
    return d


def _norm(v):
    return list(v) if isinstance(v, (list, tuple)) else v


# ======================================================================
# Trainer
# ======================================================================
class Trainer:
    def __init__(self, cfg: PPOConfig):
        self.cfg = cfg
        self.resumed = None
        if cfg.resume:
            self.resumed = load_checkpoint(cfg.resume, cfg)
        random.seed(cfg.seed)
        np.random.seed(cfg.seed)
        torch.manual_seed(cfg.seed)
        torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
        self.env = make_env(cfg)
        self.obs_dim = int(np.prod(self.env.single_observation_space.shape))
        self.act_dim = int(np.prod(self.env.single_action_space.shape))
        self.model = ActorCritic(self.obs_dim, self.act_dim, cfg.hidden, cfg.state_dependent_std, cfg.init_log_std)
        self.lr = cfg.lr
        self.opt = torch.optim.Adam(self.model.parameters(), lr=cfg.lr, eps=1e-5)
        self.norm = RunningNorm(self.obs_dim, cfg.obs_clip) if cfg.obs_norm else None
        self.kl_coeff = cfg.kl_coeff
        self.iteration = 0
        self.global_step = 0
        self.wall_offset = 0.0  # wall-clock seconds of the runs this one resumes
        self.ep_window = dict(returns=[], lengths=[], success=[], fell=[])
        self.obs, _ = self.env.reset(seed=cfg.seed)
        if self.resumed is not None:
            self._restore(self.resumed)

    def _restore(self, d):
        self.model.load_state_dict(d["model"])
        self.opt.load_state_dict(d["optimizer"])
        if self.norm is not None:
            self.norm.load_state_dict(d["obs_norm"])
        self.kl_coeff, self.lr = d["kl_coeff"], d["lr"]
        self.iteration, self.global_step = d["iteration"], d["global_step"]
        self.wall_offset = d.get("wall_s", 0.0)
        torch.set_rng_state(d["rng"]["torch"])
        np.random.set_state(d["rng"]["numpy"])
        random.setstate(d["rng"]["python"])
        if d["env_state"] is not None and hasattr(self.env, "set_state_dict"):
            self.env.set_state_dict(d["env_state"])
            self.obs = d["obs"]
        self.ep_window = d["episode_stats"]

    def wall_s(self) -> float:
        """Wall-clock seconds of training so far: from this process's start (imports, Taichi
        compilation included) plus those of the runs it resumes."""
        return self.wall_offset + time.time() - _T_PROCESS

    # ------------------------------------------------------------------
    def _norm_obs(self, obs):
        return self.norm(obs) if self.norm is not None else obs.astype(np.float32)

    def collect(self):
        cfg = self.cfg
        T, N = cfg.steps_per_env, cfg.envs
        buf = {k: torch.zeros((T, N) + s) for k, s in
               dict(obs=(self.obs_dim,), act=(self.act_dim,), logp=(), val=(), rew=(), next_val=(), term=(), trunc=(),
                    mu=(self.act_dim,), log_std=(self.act_dim,)).items()}
        raw_obs = []
        terms = {}
        for t in range(T):
            raw_obs.append(self.obs)
            o = torch.as_tensor(self._norm_obs(self.obs))
            with torch.no_grad():
                a, logp, mu, log_std = self.model.act(o)
                v = self.model.value(o)
            nobs, r, term, trunc, info = self.env.step(a.numpy())
            done = term | trunc
            nxt = nobs
            if done.any():
                if "final_obs" in info:
                    nxt = nobs.copy()
                    fo = info["final_obs"]
                    mask = info["_final_obs"]
                    nxt[mask] = np.stack(fo[mask]) if fo.dtype == object else fo[mask]
                self._record_episodes(info, done)
            with torch.no_grad():
                nv = self.model.value(torch.as_tensor(self._norm_obs(nxt)))
            for k, val in (("obs", o), ("act", a), ("logp", logp), ("val", v), ("rew", torch.as_tensor(r, dtype=torch.float32)),
                           ("next_val", nv), ("term", torch.as_tensor(term, dtype=torch.float32)),
                           ("trunc", torch.as_tensor(trunc, dtype=torch.float32)), ("mu", mu), ("log_std", log_std)):
                buf[k][t] = val
            for k, val in info.items():
                if k.startswith("reward_") and not k.startswith("_"):
                    terms.setdefault(k, []).append(float(np.mean(val)))
            self.obs = nobs
        if self.norm is not None:
            self.norm.update(np.concatenate(raw_obs))
        self.global_step += T * N
        return buf, {k: float(np.mean(v)) for k, v in terms.items()}

    def _record_episodes(self, info, mask):
        fi = info.get("final_info", {})
        w = self.ep_window
        if "episode_return" in fi:
            w["returns"] += list(np.asarray(fi["episode_return"])[mask])
            w["lengths"] += list(np.asarray(fi["episode_length"])[mask])
            w["success"] += list(np.asarray(fi["success"])[mask].astype(float))
            w["fell"] += list(np.asarray(fi["fell"])[mask].astype(float))
        elif "episode" in info:
            ep, m = info["episode"], info["_episode"]
            w["returns"] += list(np.asarray(ep["r"])[m])
            w["lengths"] += list(np.asarray(ep["l"])[m])
        for k in w:
            w[k] = w[k][-200:]

    def update(self, buf):
        cfg = self.cfg
        adv, ret = gae(buf["rew"], buf["val"], buf["next_val"], buf["term"], buf["trunc"], cfg.gamma, cfg.lam)
        flat = {k: v.reshape((-1,) + v.shape[2:]) for k, v in buf.items()}
        flat["adv"], flat["ret"] = adv.reshape(-1), ret.reshape(-1)
        n = flat["adv"].shape[0]
        mb = cfg.minibatch_size if cfg.minibatch_size > 0 else max(1, n // cfg.minibatches)
        stats = dict(policy_loss=[], value_loss=[], entropy=[], kl=[], clip_frac=[])
        for _ in range(cfg.epochs):
            perm = torch.randperm(n)
            for s in range(0, n, mb):
                idx = perm[s:s + mb]
                o, a = flat["obs"][idx], flat["act"][idx]
                mu, log_std = self.model.dist_params(o)
                logp = ActorCritic.log_prob(mu, log_std, a)
                ratio = torch.exp(logp - flat["logp"][idx])
                A = flat["adv"][idx]
                if cfg.norm_adv and len(idx) > 1:
                    A = (A - A.mean()) / (A.std() + 1e-8)
                pg = -torch.min(ratio * A, torch.clamp(ratio, 1 - cfg.clip, 1 + cfg.clip) * A).mean()
                vl = value_loss(self.model.value(o), flat["ret"][idx], cfg.vf_clip)
                ent = ActorCritic.entropy(log_std).mean()
                kl = gaussian_kl(flat["mu"][idx], flat["log_std"][idx], mu, log_std).mean()
                loss = pg + cfg.vf_coef * vl - cfg.ent_coef * ent + (self.kl_coeff * kl if self.kl_coeff > 0 else 0.0)
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"non-finite loss at iteration {self.iteration} (pg {pg.item()}, "
                                             f"value {vl.item()}, kl {kl.item()})")
                self.opt.zero_grad()
                loss.backward()
                if cfg.max_grad_norm > 0:
                    nn.utils.clip_grad_norm_(self.model.parameters(), cfg.max_grad_norm)
                self.opt.step()
                if cfg.lr_schedule == "adaptive":
                    self.lr = adapt_lr(self.lr, kl.item(), cfg.desired_kl)
                    for g in self.opt.param_groups:
                        g["lr"] = self.lr
                stats["policy_loss"].append(pg.item())
                stats["value_loss"].append(vl.item())
                stats["entropy"].append(ent.item())
                stats["kl"].append(kl.item())
                stats["clip_frac"].append(((ratio - 1).abs() > cfg.clip).float().mean().item())
        out = {k: float(np.mean(v)) for k, v in stats.items()}
        if self.kl_coeff > 0:
            out["kl_coeff_used"] = self.kl_coeff
            self.kl_coeff = adapt_kl_coeff(self.kl_coeff, out["kl"], cfg.kl_target)
        return out

    # ------------------------------------------------------------------
    def train(self, run_dir: Path):
        cfg = self.cfg
        from torch.utils.tensorboard import SummaryWriter

        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text(json.dumps(dict(config=dataclasses.asdict(cfg), git_commit=git_commit(),
                                                             started=time.strftime("%Y-%m-%d %H:%M:%S")), indent=1))
        writer = SummaryWriter(str(run_dir))
        metrics_f = open(run_dir / "metrics.jsonl", "a")
        ckpt_dir = run_dir / "checkpoints"
        per_iter = cfg.steps_per_env * cfg.envs
        n_iter = math.ceil(cfg.total_steps / per_iter)
        bar = None
        if cfg.progress:
            from tqdm import tqdm

            bar = tqdm(total=n_iter, initial=self.iteration, unit="it", dynamic_ncols=True)
        interrupted = {"flag": False}

        def on_sigint(signum, frame):
            interrupted["flag"] = True

        old = signal.signal(signal.SIGINT, on_sigint)
        t_start = time.time()
        try:
            while self.iteration < n_iter and not interrupted["flag"]:
                t0 = time.perf_counter()
                buf, terms = self.collect()
                t1 = time.perf_counter()
                st = self.update(buf)
                t2 = time.perf_counter()
                self.iteration += 1
                w = self.ep_window
                m = dict(iteration=self.iteration, global_step=self.global_step, wall_s=self.wall_s(),
                         collect_s=t1 - t0, update_s=t2 - t1, steps_per_s=per_iter / (t2 - t0),
                         reward_per_step=float(buf["rew"].mean()), lr=self.lr, kl_coeff=self.kl_coeff,
                         episode_return=float(np.mean(w["returns"])) if w["returns"] else None,
                         episode_length=float(np.mean(w["lengths"])) if w["lengths"] else None,
                         success_rate=float(np.mean(w["success"])) if w["success"] else None,
                         fall_rate=float(np.mean(w["fell"])) if w["fell"] else None, **st, **terms)
                metrics_f.write(json.dumps(m) + "\n")
                metrics_f.flush()
                for k, v in m.items():
                    if isinstance(v, (int, float)) and v is not None and k != "iteration":
                        writer.add_scalar(k, v, self.global_step)
                if bar is not None:
                    bar.update(1)
                    bar.set_postfix(sps=f"{m['steps_per_s']:.0f}", ret=f"{m['episode_return'] or float('nan'):.1f}",
                                    succ=f"{m['success_rate'] if m['success_rate'] is not None else float('nan'):.2f}")
                if self.iteration % cfg.checkpoint_every == 0:
                    save_checkpoint(ckpt_dir / f"iter_{self.iteration:05d}.pt", self)
                    save_checkpoint(ckpt_dir / "last.pt", self)
        finally:
            signal.signal(signal.SIGINT, old)
            save_checkpoint(ckpt_dir / "last.pt", self)
            metrics_f.close()
            writer.close()
            if bar is not None:
                bar.close()
        msg = "interrupted: " if interrupted["flag"] else ""
        print(f"{msg}{self.iteration} iterations, {self.global_step} env steps in {time.time() - t_start:.0f} s; "
              f"checkpoint {ckpt_dir / 'last.pt'}")
        return ckpt_dir / "last.pt"


def main(argv=None):
    cfg = parse_config(argv)
    if cfg.resume:
        run_dir = Path(cfg.resume).resolve().parent.parent
    else:
        name = cfg.run_name or f"{cfg.env_id.replace('/', '_')}_{cfg.preset}_{time.strftime('%Y%m%d-%H%M%S')}"
        run_dir = Path(cfg.out_dir) / name
    import taichi_quad as tq

    if cfg.env_id in tq.envs.ENV_IDS:
        tq.init(cfg.arch)  # the entry point owns ti.init (--arch cpu|gpu)
    trainer = Trainer(cfg)
    trainer.train(run_dir)


if __name__ == "__main__":
    main()
