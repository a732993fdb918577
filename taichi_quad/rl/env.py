"""The env a :class:`~taichi_quad.rl.config.PPOConfig` names: a taichi_quad id with its options,
or any ``gymnasium.make_vec`` id."""
import gymnasium as gym

from .config import PPOConfig


def env_kwargs(cfg: PPOConfig, training: bool = False) -> dict:
    """The taichi_quad env's constructor kwargs for this config: evaluation's, or with
    ``training`` the training env's (``train_env_kw`` applied).  ``course=None`` keeps the
    config's course (which already holds the env id's preset and the ``course.*`` overrides)
    where the registered id would impose its own."""
    return dict(config=cfg.env_config(training=training), course=None)


def make_env(cfg: PPOConfig):
    import taichi_quad as tq

    if cfg.env_id in tq.envs.ENV_IDS or cfg.env_id in tq.envs.DEPRECATED_IDS:
        from ..envs.vector import ensure_taichi

        ensure_taichi(cfg.arch)  # the entry point initialises Taichi; library callers may have already
        # SAME_STEP: the trainer bootstraps truncated episodes from infos["final_obs"] and wastes no step
        return gym.make_vec(cfg.env_id, num_envs=cfg.envs, autoreset_mode=gym.vector.AutoresetMode.SAME_STEP,
                            **env_kwargs(cfg, training=True))
    # SAME_STEP autoreset so that a finished env's true last observation is in final_obs
    env = gym.make_vec(cfg.env_id, num_envs=cfg.envs, vectorization_mode="sync",
                       vector_kwargs=dict(autoreset_mode=gym.vector.AutoresetMode.SAME_STEP))
    return gym.wrappers.vector.RecordEpisodeStatistics(env)
