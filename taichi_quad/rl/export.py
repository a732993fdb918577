"""Deployment export of a policy: the deterministic actor with the observation normaliser folded
in, as ONNX (onnxruntime, C++, mobile) or TorchScript (libtorch), no taichi_quad needed to run it.

Interface of both files:

* input ``obs``: (batch, 44) float32, the raw observation of :mod:`taichi_quad.envs.layout`
  (the env's observation as it comes, not normalised); batch is dynamic;
* output ``action``: (batch, 8) float32 in [-1, 1], the env's action (joint targets mapped
  onto the joint limits), i.e. ``clip(mean of the Gaussian policy, -1, 1)``;
* inside: ``clip((obs - mean) / sqrt(var + 1e-8), -clip, clip)`` with the checkpoint's running
  statistics, then the policy MLP (tanh), the first 8 outputs.

ONNX: opset 18, one self-contained file (no external data), written by PyTorch's
``torch.export``-based exporter (needs ``onnx`` and ``onnxscript``: ``pip install -e .[export]``).
TorchScript: ``torch.jit.script`` (deprecated by PyTorch since 2.9 in favour of torch.export,
still the format libtorch loads).
"""
import copy
import warnings
from pathlib import Path

import numpy as np
import torch
import torch.nn as nn

from ..envs.layout import ACTION_DIM, OBS_DIM

ONNX_OPSET = 18
INPUT_NAME, OUTPUT_NAME = "obs", "action"
FORMATS = ("pt", "onnx", "torchscript")


class DeployPolicy(nn.Module):
    """obs (batch, 44) raw float32 -> action (batch, 8) in [-1, 1]: normaliser + actor mean."""

    def __init__(self, model, norm=None):
        super().__init__()
        self.pi = copy.deepcopy(model.pi).eval()
        self.act_dim = int(model.act_dim)
        if norm is not None:
            mean = torch.as_tensor(norm.mean, dtype=torch.float32)
            inv_std = torch.as_tensor(1.0 / np.sqrt(norm.var + 1e-8), dtype=torch.float32)
            clip = float(norm.clip)
        else:
            mean, inv_std, clip = torch.zeros(OBS_DIM), torch.ones(OBS_DIM), float("inf")
        self.register_buffer("mean", mean)
        self.register_buffer("inv_std", inv_std)
        self.clip = clip

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        x = torch.clamp((obs - self.mean) * self.inv_std, -self.clip, self.clip)
        return torch.clamp(self.pi(x)[..., : self.act_dim], -1.0, 1.0)


def deploy_policy(path) -> DeployPolicy:
    """The :class:`DeployPolicy` of a checkpoint or an exported policy file."""
    from .evaluate import load_policy

    _cfg, model, norm = load_policy(path)
    return DeployPolicy(model, norm).eval()


def export_onnx(policy: DeployPolicy, out) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        import onnx  # noqa: F401
        import onnxscript  # noqa: F401
    except ImportError as exc:
        raise SystemExit(f"error: ONNX export needs onnx and onnxscript ({exc}); pip install -e '.[export]'")
    example = torch.zeros(2, OBS_DIM)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the exporter's FutureWarnings about PyTorch internals
        torch.onnx.export(policy, (example,), str(out), input_names=[INPUT_NAME], output_names=[OUTPUT_NAME],
                          dynamic_shapes={"obs": {0: torch.export.Dim("batch")}}, dynamo=True,
                          opset_version=ONNX_OPSET, external_data=False, verbose=False)
    return out


def export_torchscript(policy: DeployPolicy, out) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)  # torch.jit is deprecated since PyTorch 2.9
        torch.jit.script(policy).save(str(out))
    return out


def export(checkpoint, out, fmt: str = "pt", **meta) -> Path:
    """Write ``checkpoint``'s policy to ``out`` as ``fmt``: "pt" (networks + normaliser for
    taichi_quad's own tools, :func:`~taichi_quad.rl.checkpoint.export_policy`), "onnx" or
    "torchscript" (the deployment interface in this module's docstring)."""
    if fmt not in FORMATS:
        raise ValueError(f"format: expected one of {FORMATS}, got {fmt!r}")
    if fmt == "pt":
        from .checkpoint import export_policy

        return export_policy(checkpoint, out, **meta)
    pol = deploy_policy(checkpoint)
    return export_onnx(pol, out) if fmt == "onnx" else export_torchscript(pol, out)


__all__ = ["DeployPolicy", "deploy_policy", "export", "export_onnx", "export_torchscript", "FORMATS", "ONNX_OPSET",
           "ACTION_DIM", "OBS_DIM"]
