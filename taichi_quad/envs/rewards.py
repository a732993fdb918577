"""Rewards: named terms with a scale table, and the Dynamic Reward Strategy (DRS).

The paper (section 3, App. B) defines, when the robot has not fallen::

    r = c1 (c2 - c3 (vx - v*)^2)  -  sum_i k1_i |tau_i|  -  sum_i k2_i qdd_i^2          (1)

    k1_i = c4 if leg(i) is in contact else c5        k2_i = c6 if in contact else c7    (2)

with c1 = 1, c2 = 1, c3 = 0.5, v* = 4 m/s, c4 = 0.00096, c5 = 0.00024, c6 = 0.0024,
c7 = 0.0012, and r = P_fall = -300 when the body touches the ground.  (The paper writes the
penalties with a plus sign; they are penalties and are subtracted.)  i runs over the 8 joints;
leg(i) is the leg of joint i and "in contact" is its lower-leg contact flag.

The text and Algorithm 1 say the penalties DECREASE in contact and INCREASE in swing, but the
table gives the contact coefficients larger.  Modes:

* ``drs`` (default): the text's reading -- in contact k1 = min(c4, c5), k2 = min(c6, c7); in
  swing the larger ones.
* ``drs-table``: the table's literal reading (2).
* ``static``: contact-independent coefficients, the mean of the two: k1 = (c4 + c5) / 2,
  k2 = (c6 + c7) / 2.
* ``drs-v6`` (a preset, not a mode): ``drs`` with the target speed v* = 6 m/s instead of the
  paper's 4.  The default command's (the ``parallel`` preset of ``taichi_quad.rl``), because it
  learns to cross the courses sooner (measured in docs/decisions.md); ``--reward drs`` is the
  paper's.
* ``energy``: after Fu et al. 2021 (arXiv 2111.01674), three terms: speed tracking
  ``-c1 |vx - v*|``, an energy penalty ``-energy_weight x P`` with P the step's mechanical
  power (W: per joint the step's mean |tau| times |delta q| / 40 ms, summed over the 8
  joints; the env's ``info["power"]``), and an alive bonus ``alive_scale x v*``, so that a
  robot standing still earns 0 and one at the target speed earns v* less its energy.  The
  weight is ours, measured for this robot (docs/gait.md).
* ``baseline``: BipedalWalker-v3's reward: 130/30 per metre of forward progress, minus
  5 x the change of |pitch|, minus 0.00035 x 80 x sum |tau_i| / tau_max, and -100 on a fall.

``target="vx"`` uses (vx - v*)^2 as in (1); ``target="vxvy"`` asks vy = 0 too:
(vx - v*)^2 + vy^2 (the paper's "[vx, vy]" experiments).

Quantities (computed by the env, per policy step of 40 ms): vx, vy are the body's mean velocity
over the step (displacement / 40 ms); |tau_i| is the mean over the step's 4 PD ticks; qdd_i is
chosen by ``qdd``:

* ``"step"``: the change of joint speed over the policy step / 40 ms (the Box2D rebuild's
  choice);
* ``"substep"``: root mean square over the step's 40 substeps of (delta qd / 1 ms), which
  includes impacts and limit stops.

Departures from the literal paper (each one flag away; evidence in docs/environments.md, table from
``python bench/reward_scales.py``):

* ``velocity_floor=0.0``: the velocity term is clipped below at 0.  Literally it is negative
  below 2.59 m/s (-7 per step standing still), so until a policy runs fast, every step alive
  costs more than falling; agents learn to fall on purpose.  ``velocity_floor=None`` is the
  paper.
* ``acc_scale=0.002``: multiplies the acceleration penalty (1.0 = paper).  With the literal
  coefficients and qdd = "step" it averages -392 per step under random actions and -76 for a
  scripted 2 Hz gait, against a velocity term bounded by 1; at 0.002 it is -0.8 and -0.15.
* ``torque_scale=1.0`` multiplies the torque penalty (already O(1): -1.2 per step random).

With gamma = 0.99 a policy prefers falling (-300) to living when its per-step reward is below
-300 (1 - gamma) = -3; the defaults keep untrained (random) behaviour above that
(``tests/test_env.py`` checks it), the literal paper reward does not.
"""
from dataclasses import dataclass, replace
from typing import Dict, Optional

import numpy as np

MODES = ("drs", "drs-table", "static", "baseline", "energy")
TARGETS = ("vx", "vxvy")


@dataclass
class RewardConfig:
    mode: str = "drs"
    target: str = "vx"  # "vx" or "vxvy"
    v_target: float = 4.0  # m/s
    c1: float = 1.0
    c2: float = 1.0
    c3: float = 0.5
    c4: float = 0.00096  # torque coefficient, contact (table reading)
    c5: float = 0.00024  # torque coefficient, swing (table reading)
    c6: float = 0.0024  # acceleration coefficient, contact (table reading)
    c7: float = 0.0012  # acceleration coefficient, swing (table reading)
    p_fall: float = -300.0
    qdd: str = "step"  # "step" or "substep"
    velocity_shape: str = "huber"  # "quadratic" (paper) or "huber" (quadratic within huber_delta, then linear)
    huber_delta: float = 0.5  # m/s, where the huber shape turns linear
    velocity_floor: Optional[float] = None  # clip the velocity term below at this (None: no clip)
    torque_scale: float = 1.0  # x the torque penalty (paper: 1)
    acc_scale: float = 0.002  # x the acceleration penalty (paper: 1)
    success_bonus: float = 0.0  # added on the step that crosses the end line (paper: none)
    energy_weight: float = 0.0008  # energy mode: reward per W of mechanical power (docs/gait.md)
    alive_scale: float = 1.0  # energy mode: the alive bonus per step is alive_scale x v_target
    # any mode, with a gait prior (EnvConfig.gait_prior): per step, phase_weight x (the fraction of
    # legs whose contact agrees with the prior's stance phase, less the fraction that disagrees),
    # in [-phase_weight, phase_weight], after the periodic reward composition of Siekmann et al.
    # 2021; 0: no such term
    phase_weight: float = 0.0
    # any mode, with a gait prior: touchdown_weight x the number of legs whose stance window in
    # the prior's cycle ended at this step without the foot touching the ground in it (a skipped
    # stance, which the phase term charges only for the two or so steps it lasts); 0: no such term
    touchdown_weight: float = 0.0

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {self.mode!r}")
        if self.target not in TARGETS:
            raise ValueError(f"target: expected one of {TARGETS}, got {self.target!r}")
        if self.velocity_shape not in ("quadratic", "huber"):
            raise ValueError(f"velocity_shape: expected 'quadratic' or 'huber', got {self.velocity_shape!r}")
        if not (np.isfinite(self.huber_delta) and self.huber_delta > 0):
            raise ValueError(f"huber_delta: must be a finite number > 0, got {self.huber_delta!r}")
        if self.qdd not in ("step", "substep"):
            raise ValueError(f"qdd: expected 'step' or 'substep', got {self.qdd!r}")
        for name in ("c1", "c2", "c3", "c4", "c5", "c6", "c7", "torque_scale", "acc_scale", "energy_weight",
                     "alive_scale", "phase_weight", "touchdown_weight"):
            v = getattr(self, name)
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
        if not np.isfinite(self.p_fall):
            raise ValueError("p_fall: must be finite")

    @classmethod
    def paper(cls, **kw) -> "RewardConfig":
        """The paper's equations with no departure (quadratic unclipped velocity term, scales 1)."""
        kw.setdefault("velocity_shape", "quadratic")
        kw.setdefault("velocity_floor", None)
        kw.setdefault("torque_scale", 1.0)
        kw.setdefault("acc_scale", 1.0)
        return cls(**kw)

    def coefficients(self):
        """(k1_contact, k1_swing, k2_contact, k2_swing) for the mode (DRS modes and static)."""
        if self.mode == "drs":
            return min(self.c4, self.c5), max(self.c4, self.c5), min(self.c6, self.c7), max(self.c6, self.c7)
        if self.mode == "drs-table":
            return self.c4, self.c5, self.c6, self.c7
        k1 = 0.5 * (self.c4 + self.c5)
        k2 = 0.5 * (self.c6 + self.c7)
        return k1, k1, k2, k2


def reward_terms(cfg: RewardConfig, *, vx, vy, dx, pitch, pitch_prev, tau_abs, tau_max, qdd_sq, contacts,
                 fell, success, power=None, stance=None, missed=None) -> Dict[str, np.ndarray]:
    """Per-env reward terms, each already scaled and signed, shape (n,).

    tau_abs, qdd_sq: (n, 8); contacts: (n, 4) bool; fell, success: (n,) bool; power: (n,) W
    (needed by the energy mode); stance: (n, 4) bool, the legs a gait prior has in stance
    (needed by ``phase_weight`` > 0); missed: (n, 4) bool, the legs whose prior stance window
    ended at this step without a touchdown (needed by ``touchdown_weight`` > 0).  The total reward
    is the sum of the terms; on a fall every other term is zero and ``fall`` is the penalty
    (the paper's case split).
    """
    alive = ~fell
    terms = {}
    if cfg.mode == "baseline":
        terms["progress"] = 130.0 / 30.0 * dx
        terms["angle"] = -5.0 * (np.abs(pitch) - np.abs(pitch_prev))
        terms["torque"] = -0.00035 * 80.0 * np.sum(np.minimum(tau_abs / tau_max, 1.0), axis=1)
        p_fall = -100.0
    elif cfg.mode == "energy":
        if power is None:
            raise ValueError("reward mode 'energy' needs the step's mechanical power (power=...)")
        terms["velocity"] = -cfg.c1 * np.abs(vx - cfg.v_target)
        terms["energy"] = -cfg.energy_weight * np.asarray(power, dtype=np.float64)
        terms["alive"] = np.full(np.shape(vx), cfg.alive_scale * cfg.v_target)
        p_fall = cfg.p_fall
    else:
        ex = np.abs(vx - cfg.v_target)
        if cfg.velocity_shape == "huber":
            d = cfg.huber_delta
            err = np.where(ex <= d, ex**2, d * (2 * ex - d))
            if cfg.target == "vxvy":
                ey = np.abs(vy)
                err = err + np.where(ey <= d, ey**2, d * (2 * ey - d))
        else:
            err = ex**2
            if cfg.target == "vxvy":
                err = err + vy**2
        vel = cfg.c1 * (cfg.c2 - cfg.c3 * err)
        if cfg.velocity_floor is not None:
            vel = np.maximum(vel, cfg.velocity_floor)
        terms["velocity"] = vel
        k1c, k1s, k2c, k2s = cfg.coefficients()
        leg_contact = np.repeat(np.asarray(contacts, bool), 2, axis=1)  # (n, 8): hip and knee of a leg
        k1 = np.where(leg_contact, k1c, k1s)
        k2 = np.where(leg_contact, k2c, k2s)
        terms["torque"] = -cfg.torque_scale * np.sum(k1 * tau_abs, axis=1)
        terms["joint_acc"] = -cfg.acc_scale * np.sum(k2 * qdd_sq, axis=1)
        p_fall = cfg.p_fall
    if cfg.phase_weight > 0:
        if stance is None:
            raise ValueError("phase_weight > 0 needs the gait prior's stance phase (stance=...): set EnvConfig.gait_prior")
        agree = np.mean(np.asarray(contacts, bool) == np.asarray(stance, bool), axis=1)
        terms["phase"] = cfg.phase_weight * (2.0 * agree - 1.0)
    if cfg.touchdown_weight > 0:
        if missed is None:
            raise ValueError("touchdown_weight > 0 needs the legs that skipped a prior stance (missed=...): "
                             "set EnvConfig.gait_prior")
        terms["touchdown"] = -cfg.touchdown_weight * np.sum(np.asarray(missed, bool), axis=1)
    for k in terms:
        terms[k] = np.where(alive, terms[k], 0.0)
    terms["fall"] = np.where(fell, p_fall, 0.0)
    terms["success"] = np.where(success & alive, cfg.success_bonus, 0.0)
    return terms


def total(terms: Dict[str, np.ndarray]) -> np.ndarray:
    return np.sum(np.stack(list(terms.values())), axis=0)


PRESETS = {
    "drs": RewardConfig(mode="drs"),
    "drs-v6": RewardConfig(mode="drs", v_target=6.0),
    "drs-table": RewardConfig(mode="drs-table"),
    "static": RewardConfig(mode="static"),
    "baseline": RewardConfig(mode="baseline", v_target=2.0),
    "energy": RewardConfig(mode="energy", v_target=4.0),
}


def make_reward(name_or_cfg="drs", **overrides) -> RewardConfig:
    """A RewardConfig from a mode name (with overrides) or a RewardConfig."""
    if isinstance(name_or_cfg, RewardConfig):
        return replace(name_or_cfg, **overrides) if overrides else name_or_cfg
    if name_or_cfg not in PRESETS:
        raise ValueError(f"reward: expected one of {sorted(PRESETS)}, got {name_or_cfg!r}")
    return replace(PRESETS[name_or_cfg], **overrides)
