"""The PPO update: clipped surrogate, (optionally clamped) value loss, entropy bonus, an
optional KL penalty (RLlib) and an optional adaptive learning rate (rsl_rl)."""
import numpy as np
import torch
import torch.nn as nn

from .networks import ActorCritic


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


class PPO:
    """The optimiser state of PPO (Adam, learning rate, KL coefficient) and its update."""

    def __init__(self, model: ActorCritic, cfg):
        self.model = model
        self.cfg = cfg
        self.lr = cfg.lr
        self.opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, eps=1e-5)
        self.kl_coeff = cfg.kl_coeff

    def state_dict(self) -> dict:
        return dict(optimizer=self.opt.state_dict(), kl_coeff=self.kl_coeff, lr=self.lr)

    def load_state_dict(self, d: dict) -> None:
        self.opt.load_state_dict(d["optimizer"])
        self.kl_coeff, self.lr = d["kl_coeff"], d["lr"]

    def update(self, flat: dict, iteration: int) -> dict:
        """Epochs of minibatch SGD on one rollout, ``flat`` as :meth:`RolloutStorage.flat` gives
        it. Returns the mean losses, entropy, KL and clip fraction."""
        cfg = self.cfg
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
                    raise FloatingPointError(f"non-finite loss at iteration {iteration} (pg {pg.item()}, "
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
