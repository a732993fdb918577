"""Checkpoints (everything an exact resume needs) and exported policies (networks only).

A checkpoint holds the config, the networks, the optimiser, the observation normaliser, the
KL coefficient and learning rate, the RNG states and, for taichi_quad envs, the complete env
state (robots, terrains, episode counters, course pool).  Files are written to a temporary
name, flushed to disk (fsync) and renamed, so a reader never sees a half-written one, even after
a SIGKILL or a power cut; :func:`find_resumable` picks the newest complete checkpoint of a run.
"""
import dataclasses
import os
import random
from pathlib import Path
from typing import Optional

import numpy as np
import torch

from ..provenance import git_commit
from .config import PPOConfig

CKPT_VERSION = 1
# fields that may differ between a checkpoint and the run that resumes it
# (checkpoint selection does not change the training: a run from before it, or without it, may
# resume with it, and the other way round; the adaptive lr's KL target keeps no state, so a
# paired continuation, experiments/continue_runs.py, may change it)
RESUMABLE_CHANGES = {"total_steps", "resume", "progress", "checkpoint_every", "run_name", "out_dir", "select_every",
                     "select_episodes", "torch_threads", "collect_threads", "desired_kl"}


def _atomic_save(obj, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    with open(tmp, "wb") as f:
        torch.save(obj, f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)  # never a half-written checkpoint
    _fsync_dir(path.parent)
    return path


def _fsync_dir(d: Path):
    try:
        fd = os.open(d, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _readable(path: Path):
    try:
        d = torch.load(path, map_location="cpu", weights_only=False)
    except Exception:
        return None
    ok = isinstance(d, dict) and d.get("version") == CKPT_VERSION and "model" in d and d.get("kind") != "policy"
    return d if ok else None


def find_resumable(path) -> Path:
    """The checkpoint to resume from: ``path`` itself if it is a file; for a run folder
    (``runs/<name>``) or its ``checkpoints/`` folder, the complete checkpoint with the highest
    iteration (``last.pt`` or ``iter_*.pt``; temporary files and unreadable ones are skipped,
    with a note on stderr)."""
    import sys

    path = Path(path)
    if path.is_file() or not path.exists():
        return path
    d = path / "checkpoints" if (path / "checkpoints").is_dir() else path
    best, best_it = None, -1
    for f in sorted(d.glob("*.pt")):
        ck = _readable(f)
        if ck is None:
            print(f"note: skipping {f}: not a complete checkpoint", file=sys.stderr)
            continue
        if ck["iteration"] > best_it:
            best, best_it = f, ck["iteration"]
    if best is None:
        raise SystemExit(f"error: no complete checkpoint in {d}")
    return best


def save_checkpoint(path, trainer) -> Path:
    """Write ``trainer``'s complete state (a :class:`~taichi_quad.rl.runner.Trainer`) to ``path``."""
    env = trainer.env
    env_state = env.get_state_dict() if hasattr(env, "get_state_dict") else None
    d = dict(
        version=CKPT_VERSION, config=dataclasses.asdict(trainer.cfg), model=trainer.model.state_dict(),
        obs_norm=trainer.norm.state_dict() if trainer.norm else None, **trainer.alg.state_dict(),
        iteration=trainer.iteration, global_step=trainer.global_step,
        rng=dict(torch=torch.get_rng_state(), numpy=np.random.get_state(), python=random.getstate()),
        env_state=env_state, obs=trainer.obs, episode_stats=trainer.ep_window, wall_s=trainer.wall_s(),
        selection=trainer.selector.state_dict() if getattr(trainer, "selector", None) is not None else None,
    )
    return _atomic_save(d, Path(path))


def export_policy(checkpoint, out, **meta) -> Path:
    """Write the inference part of a checkpoint (config, networks, observation normaliser: ~0.6 MB,
    no optimiser or env state) to ``out``; ``meta`` (e.g. evaluation results) is stored with it.
    :func:`load_checkpoint` with ``policy_ok=True`` (and so ``rl/evaluate.py``) reads it."""
    d = load_checkpoint(checkpoint)
    p = dict(version=CKPT_VERSION, kind="policy", config=d["config"], model=policy_weights(d), obs_norm=d["obs_norm"],
             iteration=d["iteration"], global_step=d["global_step"], wall_s=d.get("wall_s"),
             source=str(checkpoint), git_commit=git_commit(short=False), meta=meta)
    return _atomic_save(p, Path(out))


def policy_weights(d: dict) -> dict:
    """The networks' weights that act for a checkpoint ``d`` (or an exported policy)."""
    return d["model"]


def load_checkpoint(path, cfg: Optional[PPOConfig] = None, policy_ok: bool = False) -> dict:
    """Load and check a checkpoint (or, with ``policy_ok``, an exported policy); clear errors
    (``SystemExit`` with a one-line message) for missing, corrupted or mismatched files."""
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
        # a field newer than the checkpoint counts as its default there
        defaults = {f.name: f.default for f in dataclasses.fields(PPOConfig)}
        diff = {k: (d["config"].get(k, defaults.get(k)), v) for k, v in dataclasses.asdict(cfg).items()
                if k not in RESUMABLE_CHANGES and _norm(d["config"].get(k, defaults.get(k))) != _norm(v)}
        if diff:
            lines = ", ".join(f"{k}: checkpoint {a!r} vs now {b!r}" for k, (a, b) in sorted(diff.items()))
            raise SystemExit(f"error: checkpoint {path} was made with a different config ({lines})")
    return d


def _norm(v):
    return list(v) if isinstance(v, (list, tuple)) else v
