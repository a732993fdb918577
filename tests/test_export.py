"""Deployment export: the shipped DRS policy as ONNX (run in onnxruntime) and TorchScript (run
in torch) against the PyTorch policy on 1,000 random and 1,000 real observations, and through
full evaluation episodes with the same outcomes."""
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

import taichi_quad as tq
from taichi_quad.rl import export as tq_export
from taichi_quad.rl.env import env_kwargs
from taichi_quad.rl.evaluate import act, load_policy

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "policies" / "drs.pt"
ort = pytest.importorskip("onnxruntime")
pytestmark = pytest.mark.usefixtures("f32")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    d = tmp_path_factory.mktemp("export")
    files = {}
    for fmt, name in (("onnx", "drs.onnx"), ("torchscript", "drs_ts.pt")):
        r = subprocess.run([sys.executable, str(ROOT / "rl" / "export_policy.py"), str(POLICY), str(d / name),
                            "--format", fmt], capture_output=True, text=True, timeout=300, cwd=ROOT)
        assert r.returncode == 0, r.stdout + r.stderr
        files[fmt] = d / name
    sess = ort.InferenceSession(str(files["onnx"]), providers=["CPUExecutionProvider"])
    ts = torch.jit.load(str(files["torchscript"]))
    cfg, model, norm = load_policy(POLICY)
    backends = {
        "torch": lambda o: np.clip(act(model, norm, o), -1.0, 1.0),
        "onnx": lambda o: sess.run(["action"], {"obs": np.asarray(o, np.float32)})[0],
        "torchscript": lambda o: ts(torch.as_tensor(o, dtype=torch.float32)).detach().numpy(),
    }
    return dict(files=files, sess=sess, cfg=cfg, norm=norm, backends=backends)


def test_onnx_interface_is_documented_one(exported):
    import onnx

    m = onnx.load(str(exported["files"]["onnx"]))
    assert [i.name for i in m.graph.input] == ["obs"] and [o.name for o in m.graph.output] == ["action"]
    assert {o.domain: o.version for o in m.opset_import}[""] == tq_export.ONNX_OPSET
    dims = m.graph.input[0].type.tensor_type.shape.dim
    assert not dims[0].dim_value and dims[1].dim_value == 44  # dynamic batch
    assert not list(exported["files"]["onnx"].parent.glob("*.data"))  # one self-contained file


def test_same_actions_on_random_and_real_observations(exported):
    rng = np.random.default_rng(0)
    norm = exported["norm"]
    std = np.sqrt(norm.var)
    random_obs = (norm.mean + rng.normal(size=(1000, 44)) * 2.0 * std).astype(np.float32)
    env = tq.QuadVecEnv(num_envs=16, autoreset_mode="same_step", **env_kwargs(exported["cfg"]))
    obs, _ = env.reset(seed=3)
    real = [obs]
    pol = exported["backends"]["torch"]
    for _ in range(62):
        obs, *_ = env.step(pol(obs))
        real.append(obs)
    real_obs = np.concatenate(real)
    assert real_obs.shape[0] >= 1000
    for name, o in (("random", random_obs), ("real", real_obs[:1000])):
        ref = exported["backends"]["torch"](o)
        assert np.abs(ref).max() <= 1.0 and ref.shape == (1000, 8)
        for b in ("onnx", "torchscript"):
            got = exported["backends"][b](o)
            assert got.shape == ref.shape and got.dtype == np.float32
            err = float(np.abs(got - ref).max())
            assert err <= 1e-5, f"{b} on {name} observations: max abs difference {err}"
    # full evaluation episodes on 16 courses, each driven by one backend; along each backend's own
    # trajectory the other two must give the same actions.  Per-course outcomes are compared only
    # as counts: 1e-6 action differences grow in a chaotic contact-rich rollout, and a course on
    # which the robot barely makes it can flip.  Measured on 64 courses (2-core Xeon): onnx and
    # torch differ on 7 courses, torch and torch with N(0, 1e-6) noise on its actions on 5; the
    # success counts were 60, 61 and 62 of 64.  A broken export fails most courses.
    outcomes = {}
    for b, fn in exported["backends"].items():
        obs, _ = env.reset(seed=11)
        done = np.zeros(16, bool)
        res = np.zeros((16, 2))
        worst = 0.0
        while not done.all():
            a = fn(obs)
            for other, g in exported["backends"].items():
                if other != b:
                    worst = max(worst, float(np.abs(g(obs)[~done] - a[~done]).max()))
            obs, r, term, trunc, info = env.step(a)
            ended = (term | trunc) & ~done
            if ended.any():
                fi = info["final_info"]
                res[ended] = np.stack([fi["success"], fi["fell"]], 1)[ended]
                done |= ended
        assert worst <= 1e-5, f"episodes driven by {b}: max abs action difference {worst}"
        outcomes[b] = res
    assert outcomes["torch"][:, 0].sum() >= 12  # the shipped policy crosses most courses
    for b in ("onnx", "torchscript"):
        assert abs(outcomes[b][:, 0].sum() - outcomes["torch"][:, 0].sum()) <= 3, (b, outcomes)


def test_bad_format_is_refused(tmp_path):
    with pytest.raises(ValueError, match="format"):
        tq_export.export(POLICY, tmp_path / "x", "tflite")
