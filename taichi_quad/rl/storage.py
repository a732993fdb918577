"""Rollout storage: the per-iteration buffer of (T, N) tensors, and GAE as a pure function."""
import torch


class RolloutStorage:
    """T steps x N envs of observations (normalised, as the networks saw them), actions, their
    log-probabilities and the Gaussian's parameters, values, rewards, V of the next state
    (V(final_obs) where an episode ended), terminations and truncations."""

    def __init__(self, T: int, N: int, obs_dim: int, act_dim: int):
        shapes = dict(obs=(obs_dim,), act=(act_dim,), logp=(), val=(), rew=(), next_val=(), term=(), trunc=(),
                      mu=(act_dim,), log_std=(act_dim,))
        self.data = {k: torch.zeros((T, N) + s) for k, s in shapes.items()}

    def __getitem__(self, key):
        return self.data[key]

    def insert(self, t: int, **values):
        for k, v in values.items():
            self.data[k][t] = v

    def flat(self, gamma: float, lam: float) -> dict:
        """Every field flattened to (T N, ...), plus the advantages ``adv`` and returns ``ret``."""
        d = self.data
        adv, ret = gae(d["rew"], d["val"], d["next_val"], d["term"], d["trunc"], gamma, lam)
        out = {k: v.reshape((-1,) + v.shape[2:]) for k, v in d.items()}
        out["adv"], out["ret"] = adv.reshape(-1), ret.reshape(-1)
        return out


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
