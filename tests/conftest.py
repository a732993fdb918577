import pytest

import taichi_quad as tq


def init_taichi(fp64: bool):
    tq.init(arch="cpu", fp64=fp64)


@pytest.fixture(scope="module")
def f64():
    """Taichi on the CPU in float64 for this module (physics checks against analytic values)."""
    init_taichi(True)
    yield


@pytest.fixture(scope="module")
def f32():
    """Taichi on the CPU in float32 (the production precision) for this module."""
    init_taichi(False)
    yield


def passive(**kw):
    """A passive robot: no PD, no joint limits, no speed clipping."""
    base = dict(kp=0.0, kd=0.0, joint_limits=False, speed_limits=False)
    base.update(kw)
    return tq.ModelConfig(**base)
