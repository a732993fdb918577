"""PPO for taichi_quad (and any Gymnasium vector env), split along rsl_rl's seams.

* :mod:`~taichi_quad.rl.config`: :class:`PPOConfig`, the presets and the command line;
* :mod:`~taichi_quad.rl.networks`: the actor-critic MLPs and the observation normaliser;
* :mod:`~taichi_quad.rl.storage`: the rollout buffer and GAE (a pure function);
* :mod:`~taichi_quad.rl.algorithm`: the PPO update (clipped surrogate, value loss, KL
  penalty and adaptive learning rate);
* :mod:`~taichi_quad.rl.runner`: the training loop, logging and the ``rl/ppo.py`` entry point;
* :mod:`~taichi_quad.rl.checkpoint`: checkpoints (exact resume) and exported policies;
* :mod:`~taichi_quad.rl.export`: deployment export (ONNX, TorchScript), normaliser folded in;
* :mod:`~taichi_quad.rl.evaluate`: deterministic evaluation on fresh courses;
* :mod:`~taichi_quad.rl.selection`: choosing the checkpoint on selection courses while training;
* :mod:`~taichi_quad.rl.env`: building the env a config names.

The trainer depends on the env only through the Gymnasium vector API, plus
``get_state_dict`` / ``set_state_dict`` where the env has them (exact resume) and
:meth:`taichi_quad.envs.EnvConfig.from_overrides` for the taichi_quad env options.
"""
from .algorithm import PPO, adapt_kl_coeff, adapt_lr, gaussian_kl, value_loss
from .checkpoint import export_policy, find_resumable, load_checkpoint, save_checkpoint
from .cli import parse_config
from .config import PPOConfig, PRESETS
from .networks import ActorCritic, RunningNorm
from .runner import Trainer, main, reconcile_metrics
from .storage import gae

__all__ = ["PPOConfig", "PRESETS", "parse_config", "ActorCritic", "RunningNorm", "gae", "PPO", "adapt_kl_coeff",
           "adapt_lr", "gaussian_kl", "value_loss", "Trainer", "main", "save_checkpoint", "load_checkpoint",
           "export_policy", "find_resumable", "reconcile_metrics"]
