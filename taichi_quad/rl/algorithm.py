"""The PPO update: clipped surrogate, (optionally clamped) value loss, entropy bonus, an
optional KL penalty (RLlib), an optional bounds loss on the mean (rl_games) and an optional
adaptive learning rate (rsl_rl)."""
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


def anneal(start: float, end: float, progress: float, anneal_from: float) -> float:
    """``start`` until ``progress`` (0 .. 1 of the run) reaches ``anneal_from``, then linearly to
    ``end`` at progress 1 (and ``end`` beyond)."""
    if progress <= anneal_from:
        return start
    f = min(1.0, (progress - anneal_from) / (1.0 - anneal_from))
    return start + f * (end - start)


def value_loss(v, v_target, vf_clip: float):
    """Squared value error, clamped at ``vf_clip`` when > 0 (RLlib: zero gradient beyond)."""
    se = (v - v_target) ** 2
    return torch.clamp(se, 0.0, vf_clip).mean() if vf_clip > 0 else se.mean()


def bound_loss(mu, soft: float):
    """rl_games' bounds loss: the squared excess of the mean beyond +-``soft``, summed over action
    dims, averaged over samples (0 inside the box)."""
    return (torch.relu(mu - soft) ** 2 + torch.relu(-soft - mu) ** 2).sum(-1).mean()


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
        # the parameter groups whose gradient norms are clipped (grad_clip)
        if cfg.grad_clip == "per_network":
            value = {id(p) for p in model.v.parameters()}
            self.clip_groups = [[p for p in model.parameters() if id(p) not in value], list(model.v.parameters())]
        else:
            self.clip_groups = [list(model.parameters())]

    def state_dict(self) -> dict:
        return dict(optimizer=self.opt.state_dict(), kl_coeff=self.kl_coeff, lr=self.lr)

    def load_state_dict(self, d: dict) -> None:
        self.opt.load_state_dict(d["optimizer"])
        self.kl_coeff, self.lr = d["kl_coeff"], d["lr"]

    def desired_kl(self, progress: float) -> float:
        """The adaptive lr's KL target at ``progress`` (0 .. 1 of the run; ``desired_kl_final``)."""
        cfg = self.cfg
        if cfg.desired_kl_final > 0:
            return anneal(cfg.desired_kl, cfg.desired_kl_final, progress, cfg.anneal_from)
        return cfg.desired_kl

    def update(self, flat: dict, iteration: int, progress: float = 0.0) -> dict:
        """Epochs of minibatch SGD on one rollout, ``flat`` as :meth:`RolloutStorage.flat` gives
        it; ``progress`` (0 .. 1 of the run) sets the scheduled KL target. Returns the mean
        losses, entropy, KL and clip fraction."""
        cfg = self.cfg
        desired_kl = self.desired_kl(progress)
        n = flat["adv"].shape[0]
        mb = cfg.minibatch_size if cfg.minibatch_size > 0 else max(1, n // cfg.minibatches)
        stats = dict(policy_loss=[], value_loss=[], entropy=[], kl=[], clip_frac=[])
        if cfg.bound_coef > 0:
            stats["bound_loss"] = []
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
                if cfg.bound_coef > 0:
                    bl = bound_loss(mu, cfg.bound_soft)
                    loss = loss + cfg.bound_coef * bl
                    stats["bound_loss"].append(bl.item())
                if not torch.isfinite(loss):
                    raise FloatingPointError(f"non-finite loss at iteration {iteration} (pg {pg.item()}, "
                                             f"value {vl.item()}, kl {kl.item()})")
                self.opt.zero_grad()
                loss.backward()
                if cfg.max_grad_norm > 0:
                    for group in self.clip_groups:
                        nn.utils.clip_grad_norm_(group, cfg.max_grad_norm)
                self.opt.step()
                if cfg.lr_schedule == "adaptive":
                    self.lr = adapt_lr(self.lr, kl.item(), desired_kl)
                    for g in self.opt.param_groups:
                        g["lr"] = self.lr
                stats["policy_loss"].append(pg.item())
                stats["value_loss"].append(vl.item())
                stats["entropy"].append(ent.item())
                stats["kl"].append(kl.item())
                stats["clip_frac"].append(((ratio - 1).abs() > cfg.clip).float().mean().item())
        out = {k: float(np.mean(v)) for k, v in stats.items()}
        if cfg.desired_kl_final > 0:
            out["desired_kl"] = desired_kl
        if self.kl_coeff > 0:
            out["kl_coeff_used"] = self.kl_coeff
            self.kl_coeff = adapt_kl_coeff(self.kl_coeff, out["kl"], cfg.kl_target)
        return out
