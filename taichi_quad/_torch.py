"""PyTorch autograd bridge for :class:`taichi_quad.diff.DiffSimulator` (imported lazily)."""
import numpy as np
import torch

from .config import N_Q

_PARAM_NAMES = ("mass", "friction", "kp", "kd")


class _Rollout(torch.autograd.Function):
    @staticmethod
    def forward(ctx, dsim, q0, qd0, targets, mass, friction, kp, kd):
        params = dict(mass=mass, friction=friction, kp=kp, kd=kd)
        current = dsim.get_params()
        dsim.set_params(**{k: (v.detach().cpu().numpy() if v is not None else current[k]) for k, v in params.items()})
        out = dsim.forward(q0.detach().cpu().numpy(), qd0.detach().cpu().numpy(), targets.detach().cpu().numpy())
        ctx.dsim = dsim
        ctx.token = dsim._token = object()  # forward() clears it: a later rollout makes this one stale
        ctx.device = q0.device
        return torch.from_numpy(out["q"]).to(q0.device), torch.from_numpy(out["qd"]).to(q0.device)

    @staticmethod
    def backward(ctx, gq, gqd):
        dsim = ctx.dsim
        if getattr(dsim, "_token", None) is not ctx.token or not dsim._forward_done:
            raise RuntimeError("DiffSimulator.rollout: the simulator ran another rollout (or changed its inputs) before "
                               "this one's backward; a DiffSimulator holds one trajectory at a time")
        z = np.zeros((dsim.T + 1, dsim.n_envs, N_Q))
        g = dsim.backward(z if gq is None else gq.detach().cpu().numpy(), z if gqd is None else gqd.detach().cpu().numpy())

        def t(a):
            return torch.from_numpy(np.ascontiguousarray(a, dtype=np.float64)).to(ctx.device)

        grads = [t(g["q0"]), t(g["qd0"]), t(g["targets"])]
        need = ctx.needs_input_grad
        grads += [t(g[name]) if need[4 + i] else None for i, name in enumerate(_PARAM_NAMES)]
        return (None,) + tuple(grads)


def _as_tensor(x, shape):
    if x is None:
        return None
    if not isinstance(x, torch.Tensor):
        x = torch.as_tensor(np.asarray(x, dtype=np.float64))
    return x.to(torch.float64).expand(shape) if x.dim() < len(shape) else x.to(torch.float64)


def rollout(dsim, q0, qd0=None, targets=None, mass=None, friction=None, kp=None, kd=None):
    q0 = _as_tensor(q0, (dsim.n_envs, N_Q))
    qd0 = torch.zeros_like(q0) if qd0 is None else _as_tensor(qd0, (dsim.n_envs, N_Q))
    if targets is None:
        targets = q0.detach()[None, :, 3:].expand(dsim.n_ticks, dsim.n_envs, N_Q - 3).clone()
    targets = _as_tensor(targets, (dsim.n_ticks, dsim.n_envs, N_Q - 3))
    n, j = dsim.n_envs, N_Q - 3
    mass = _as_tensor(mass, (n,))
    friction = _as_tensor(friction, (n,))
    kp = _as_tensor(kp, (n, j))
    kd = _as_tensor(kd, (n, j))
    return _Rollout.apply(dsim, q0, qd0, targets, mass, friction, kp, kd)
