import pytest

import taichi_quad as tq
from taichi_quad.config import JOINT_NAMES


def test_defaults_are_valid_and_paper_preset_has_paper_gains():
    cfg = tq.ModelConfig()
    assert abs(cfg.total_mass - 13.63) < 1e-9
    assert abs(cfg.dt - 0.001) < 1e-12 and cfg.step_dt == pytest.approx(0.04)
    p = tq.ModelConfig.paper()
    assert p.kp == (100.0,) * 8
    assert p.kd == (2.0, 1.0) * 4


@pytest.mark.parametrize(
    "kw, field",
    [
        (dict(body_mass=-1.0), "body_mass"),
        (dict(upper_mass=0.0), "upper_mass"),
        (dict(lower_length=float("nan")), "lower_length"),
        (dict(joint_lower=(0.5, -1.6), joint_upper=(-0.5, -0.1)), "joint_lower"),
        (dict(kp=[1.0] * 7), "kp"),
        (dict(kd=[1.0] * 9), "kd"),
        (dict(torque_limit=(-1.0, 5.0)), "torque_limit"),
        (dict(substeps=2), "dt"),
        (dict(contact_stiffness=1e7), "dt"),
        (dict(contact_damping=1e4), "contact_damping"),
        (dict(friction=-0.1), "friction"),
        (dict(substeps=0), "substeps"),
        (dict(hip_x=10.0), "hip_x"),
        (dict(kp=1e5), "kp"),
        (dict(joint_speed_limit=0.0), "joint_speed_limit"),
        (dict(contact_integrator="rk4"), "contact_integrator"),
        (dict(contact_integrator="implicit", contact_theta=0.3), "contact_theta"),
    ],
)
def test_invalid_values_raise_naming_the_field(kw, field):
    with pytest.raises(ValueError, match=field):
        tq.ModelConfig(**kw)


def test_implicit_contacts_lift_the_contact_bounds_on_dt_only():
    # the explicit contact law's bounds (omega dt <= 1, c dt / m <= 1) refuse these ...
    for kw in (dict(substeps=2), dict(substeps=1), dict(contact_damping=1e4)):
        with pytest.raises(ValueError):
            tq.ModelConfig(**kw)
        assert tq.ModelConfig(contact_integrator="implicit", **kw).contact_integrator == "implicit"
    # ... but not the PD tick's, which no contact integrator changes
    with pytest.raises(ValueError, match="kp"):
        tq.ModelConfig(contact_integrator="implicit", kp=1e5)


def test_passive_and_unlimited_configs_are_allowed():
    cfg = tq.ModelConfig(kp=0.0, kd=0.0, joint_limits=False, speed_limits=False, joint_speed_limit=0.0)
    assert cfg.kp == (0.0,) * 8


def test_per_joint_arrays_expand():
    cfg = tq.ModelConfig(kd=(3.0, 1.5))
    assert cfg.kd == (3.0, 1.5) * 4
    cfg = tq.ModelConfig(kp=list(range(100, 108)))
    assert cfg.kp[7] == 107.0
    assert len(JOINT_NAMES) == 8 and JOINT_NAMES[:2] == ("hip0", "knee0")


def test_lidar_config_validation():
    with pytest.raises(ValueError, match="n_rays"):
        tq.LidarConfig(n_rays=0)
    with pytest.raises(ValueError, match="max_range"):
        tq.LidarConfig(max_range=-1)
    with pytest.raises(ValueError, match="angle_min"):
        tq.LidarConfig(angle_min=10, angle_max=-10)
