"""A thin adapter from taichi_quad's QuadVecEnv to rsl_rl's VecEnv (rsl-rl-lib 5.x), and the
rsl_rl runner config that matches our ``parallel`` PPO preset (same network size and
hyperparameters), for ``bench/ppo_throughput.py``.

    pip install rsl-rl-lib==5.5.1     # not a dependency of taichi_quad; only this bench uses it

rsl_rl's contract: ``get_observations()`` and ``step()`` return a TensorDict of observation
groups (here one group, "policy", the 44-D observation); ``step`` returns dones = terminated |
truncated and ``extras["time_outs"]`` = truncated (rsl_rl bootstraps time-outs with the value of
the current observation; ours bootstraps from the true final observation).
"""
import numpy as np
import torch
from tensordict import TensorDict

from rsl_rl.env import VecEnv


class RslQuadEnv(VecEnv):
    def __init__(self, env):
        self.env = env  # a taichi_quad QuadVecEnv (SAME_STEP autoreset)
        self.num_envs = env.num_envs
        self.num_actions = int(np.prod(env.single_action_space.shape))
        self.max_episode_length = env.config.max_episode_steps
        self.episode_length_buf = torch.zeros(self.num_envs, dtype=torch.long)
        self.device = "cpu"
        self.cfg = {}
        obs, _ = env.reset(seed=0)
        self._obs = torch.as_tensor(obs)

    def _td(self):
        return TensorDict({"policy": self._obs}, batch_size=[self.num_envs])

    def get_observations(self) -> TensorDict:
        return self._td()

    def step(self, actions: torch.Tensor):
        obs, rew, term, trunc, info = self.env.step(actions.detach().cpu().numpy())
        self._obs = torch.as_tensor(obs)
        done = term | trunc
        self.episode_length_buf += 1
        self.episode_length_buf[torch.as_tensor(done)] = 0
        extras = {"time_outs": torch.as_tensor(trunc), "log": {}}
        return self._td(), torch.as_tensor(rew, dtype=torch.float32), torch.as_tensor(done), extras


def train_cfg(ours) -> dict:
    """rsl_rl OnPolicyRunner config equal to our PPOConfig ``ours`` (the ``parallel`` preset)."""
    mlp = dict(class_name="MLPModel", hidden_dims=list(ours.hidden), activation="tanh", obs_normalization=ours.obs_norm)
    return dict(
        num_steps_per_env=ours.steps_per_env,
        save_interval=10**9,
        obs_groups={"actor": ["policy"], "critic": ["policy"]},
        actor=dict(mlp, distribution_cfg=dict(class_name="GaussianDistribution", init_std=float(np.exp(ours.init_log_std)),
                                              std_type="log")),
        critic=dict(mlp),
        algorithm=dict(class_name="PPO", num_learning_epochs=ours.epochs, num_mini_batches=ours.minibatches,
                       clip_param=ours.clip, gamma=ours.gamma, lam=ours.lam, value_loss_coef=ours.vf_coef,
                       entropy_coef=ours.ent_coef, learning_rate=ours.lr, max_grad_norm=ours.max_grad_norm,
                       schedule=ours.lr_schedule, desired_kl=ours.desired_kl, use_clipped_value_loss=True),
        multi_gpu=None,
        check_for_nan=True,
    )


def run_iterations(env, ours, iterations: int):
    """Train rsl_rl's PPO for ``iterations`` with OnPolicyRunner.learn; returns per-iteration
    (collect_s, learn_s) as the runner measured them.  Torch threads as in our trainer
    (``ours.collect_threads`` for the rollout, ``ours.torch_threads`` for ``alg.update``), so
    that the two trainers differ only in their code."""
    from rsl_rl.runners import OnPolicyRunner

    from taichi_quad.rl.threads import torch_threads

    runner = OnPolicyRunner(RslQuadEnv(env), train_cfg(ours), log_dir=None, device="cpu")
    update = runner.alg.update

    def update_on_its_threads(*a, **kw):
        with torch_threads(ours.torch_threads):
            return update(*a, **kw)

    runner.alg.update = update_on_its_threads
    times = []
    orig = runner.logger.log

    def log(*a, **kw):
        times.append((kw["collect_time"], kw["learn_time"]))
        return orig(*a, **kw)

    runner.logger.log = log
    with torch_threads(ours.collect_threads):
        runner.learn(iterations)
    return times
