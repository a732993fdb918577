"""The actor-critic networks and the running observation normaliser."""
import math

import numpy as np
import torch
import torch.nn as nn


def mlp(sizes, out_gain):
    """MLP with tanh after every hidden layer (RLlib's default, the paper's) and orthogonal init
    (gain sqrt 2 hidden, ``out_gain`` on the output layer)."""
    layers = []
    for i in range(len(sizes) - 1):
        lin = nn.Linear(sizes[i], sizes[i + 1])
        last = i == len(sizes) - 2
        nn.init.orthogonal_(lin.weight, out_gain if last else math.sqrt(2))
        nn.init.zeros_(lin.bias)
        layers += [lin] if last else [lin, nn.Tanh()]
    return nn.Sequential(*layers)


LOG_STD_MAX = 2.0  # the log std's upper clamp


class ActorCritic(nn.Module):
    """Separate policy and value MLPs (RLlib's default without vf_share_layers) and a diagonal
    Gaussian policy: a free log-std, or (``state_dependent_std``) the policy's second output half."""

    def __init__(self, obs_dim, act_dim, hidden=(256, 256), state_dependent_std=False, init_log_std=0.0):
        super().__init__()
        self.state_dependent_std = state_dependent_std
        out = 2 * act_dim if state_dependent_std else act_dim
        self.pi = mlp([obs_dim, *hidden, out], 0.01)
        self.v = mlp([obs_dim, *hidden, 1], 1.0)
        self.act_dim = act_dim
        self.log_std_max = LOG_STD_MAX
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
        return mu, torch.clamp(log_std, -5.0, self.log_std_max)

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
