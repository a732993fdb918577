"""Configuration of the robot model, the physics and the LiDAR.

Every physical quantity of the paper's robot (``docs/paper.md``: the paper in numbers) lives in
:class:`ModelConfig`, with its unit in the comment beside it.  Invalid values raise
``ValueError`` naming the offending field, at construction time.

Coordinates (used everywhere in the package)
--------------------------------------------
Generalised coordinates, 11 of them::

    q = [x, y, pitch, hip0, knee0, hip1, knee1, hip2, knee2, hip3, knee3]

* ``x``, ``y``: the body's centre of mass in metres, x forward, y up.
* ``pitch``: body angle in radians, counter-clockwise positive (nose up).
* each joint angle is relative to its parent link: hip = 0 means the upper leg is
  perpendicular to the body, pointing down; knee = 0 means the lower leg is in line
  with the upper leg.  A positive hip angle swings the foot forward; the knee range
  [-1.6, -0.1] bends the lower leg backwards (the knee points forward).
* ``qd`` is the time derivative of ``q``.
* legs 0 and 1 hang from the front hip, legs 2 and 3 from the rear hip (the near and
  far leg of a pair share a hip point and do not collide with each other).

Links are uniform rectangles: centre of mass at the centre, inertia m (l^2 + w^2) / 12.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Sequence, Tuple

N_LEGS = 4
N_JOINTS = 8
N_Q = 3 + N_JOINTS
JOINT_NAMES = tuple(f"{kind}{leg}" for leg in range(N_LEGS) for kind in ("hip", "knee"))
Q_NAMES = ("x", "y", "pitch") + JOINT_NAMES

# Default neutral stance (hip, knee) in rad: feet under the hips (knee = -2 hip); see
# bench/stance.py and docs/physics.md, "Stance", for how it was chosen.
DEFAULT_STANCE = (0.3, -0.6)

# Paper values (docs/paper.md), kept here so a preset can always go back to them.
PAPER_KP = 100.0  # Nm/rad, all joints
PAPER_KD = (2.0, 1.0)  # Nms/rad, (hip, knee)
CONTACT_INTEGRATORS = ("explicit", "implicit")


def _per_joint(value, name: str) -> Tuple[float, ...]:
    """Expand a scalar, a (hip, knee) pair or an 8-vector into 8 per-joint floats."""
    if isinstance(value, (int, float)):
        return tuple(float(value) for _ in range(N_JOINTS))
    try:
        vals = tuple(float(v) for v in value)
    except TypeError as exc:
        raise ValueError(f"{name}: expected a number or a sequence of numbers, got {value!r}") from exc
    if len(vals) == 2:
        return vals * N_LEGS
    if len(vals) != N_JOINTS:
        raise ValueError(
            f"{name}: expected a scalar, a (hip, knee) pair or {N_JOINTS} per-joint values "
            f"(hip0, knee0, ..., knee3); got {len(vals)} values"
        )
    return vals


def _pair(value, name: str) -> Tuple[float, float]:
    try:
        vals = tuple(float(v) for v in value)
    except TypeError as exc:
        raise ValueError(f"{name}: expected a pair of numbers, got {value!r}") from exc
    if len(vals) != 2:
        raise ValueError(f"{name}: expected 2 values, got {len(vals)}")
    return vals


@dataclass
class ModelConfig:
    """Robot, joints, contacts and time stepping.  Defaults follow the paper except where noted.

    Departures from the paper are listed in docs/paper.md; ``ModelConfig.paper()`` gives the
    paper's values wherever we changed one (the PD gains).
    """

    # --- body (paper: box 9.1 m long, 11.47 kg; thickness not given) ---
    body_length: float = 9.1  # m
    body_height: float = 1.0  # m, our choice (paper silent)
    body_mass: float = 11.47  # kg
    # hip points in the body frame: front (+hip_x, hip_y), rear (-hip_x, hip_y)
    hip_x: float = 4.05  # m, 0.5 m in from the ends of the body (our choice)
    hip_y: float = -0.5  # m, on the bottom face of the body (our choice)

    # --- legs (paper: 4.9 m each; split not given -> 2.45 + 2.45) ---
    upper_length: float = 2.45  # m
    lower_length: float = 2.45  # m
    upper_width: float = 0.5  # m, only enters the inertia
    lower_width: float = 0.4  # m, only enters the inertia
    upper_mass: float = 0.30  # kg
    lower_mass: float = 0.24  # kg

    # --- joints, per joint in the order hip0, knee0, hip1, knee1, ... (a scalar or a
    # (hip, knee) pair is expanded) ---
    joint_lower: Sequence[float] = (-1.1, -1.6)  # rad
    joint_upper: Sequence[float] = (1.1, -0.1)  # rad
    joint_speed_limit: Sequence[float] = (4.0, 6.0)  # rad/s (paper Alg. 2 clips joint speed)
    kp: Sequence[float] = 400.0  # Nm/rad. Paper: 100 (see docs/physics.md "Stance"; ModelConfig.paper())
    kd: Sequence[float] = (8.0, 4.0)  # Nms/rad. Paper: (2, 1)
    torque_limit: Sequence[float] = 400.0  # Nm, |tau| clamp (paper silent)
    joint_limits: bool = True  # enforce joint position limits in the simulator
    speed_limits: bool = True  # clip joint speeds after each substep (paper Alg. 2)
    fixed_base: bool = False  # pin the body in space (for tests and leg-only studies)

    # --- world and contact ---
    gravity: float = -10.0  # m/s^2 along y (BipedalWalker's value)
    friction: float = 2.5  # Coulomb coefficient, legs vs terrain
    body_friction: float = 2.5  # Coulomb coefficient, body vs terrain (body contact = a fall)
    contact_stiffness: float = 2.0e4  # N/m, normal penalty spring
    contact_damping: float = 20.0  # Ns/m, normal penalty damper (compression only)
    friction_stiffness: float = 2.0e4  # N/m, tangential stick spring (static friction)
    friction_damping: float = 20.0  # Ns/m, tangential damper

    # --- time stepping ---
    pd_dt: float = 0.01  # s, one PD tick (100 Hz); torque is held over a tick
    substeps: int = 10  # physics substeps per PD tick -> dt = pd_dt / substeps
    ticks_per_step: int = 4  # PD ticks per policy step (25 Hz policy)
    # "explicit": the contact spring-dampers act with the force at the substep's start (every
    # shipped policy trained so); "implicit": their stiffness and damping (normal, and tangential
    # while sticking) enter the substep's mass matrix, linearised, as MuJoCo's implicitfast does
    # for damping, so the substep is no longer bounded by the spring on the 0.06 kg foot
    contact_integrator: str = "explicit"
    # implicit only: where in the substep the linearised contact force is taken (0.5: its middle;
    # 1: its end, backward Euler, twice the numerical damping); stable at any dt for both
    contact_theta: float = 0.5

    # --- contact points ---
    body_points_per_edge: int = 5  # points on the bottom and top face each, corners included
    shin_point: bool = True  # a contact point at the middle of each lower leg
    # legs as segments: each upper and lower leg is also a capsule of this radius tested
    # against the terrain's convex corners (box corners, gap edges), so a corner between the
    # leg's contact points pushes back and cannot pass through it (docs/physics.md)
    segment_contacts: bool = True
    segment_radius: float = 0.1  # m
    # body outline: a terrain vertex (box or gap corner, heightfield sample) inside the body's
    # rectangle is a body contact (a fall) even where it pokes between the body's contact points
    body_outline: bool = True

    def __post_init__(self):
        for name in ("joint_lower", "joint_upper", "joint_speed_limit", "kp", "kd", "torque_limit"):
            setattr(self, name, _per_joint(getattr(self, name), name))
        self.validate()

    # ------------------------------------------------------------------
    @property
    def dt(self) -> float:
        """Physics substep in seconds."""
        return self.pd_dt / self.substeps

    @property
    def step_dt(self) -> float:
        """Duration of one policy step in seconds."""
        return self.pd_dt * self.ticks_per_step

    @property
    def total_mass(self) -> float:
        return self.body_mass + N_LEGS * (self.upper_mass + self.lower_mass)

    @property
    def tip_mass(self) -> float:
        """A lower bound of the effective mass of a foot (free-free rod tip: m / 4), kg."""
        return self.lower_mass / 4.0

    def validate(self) -> None:
        positive = (
            "body_length", "body_height", "body_mass", "upper_length", "lower_length",
            "upper_width", "lower_width", "upper_mass", "lower_mass", "pd_dt",
            "contact_stiffness", "friction_stiffness", "segment_radius",
        )
        for name in positive:
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        nonneg = ("friction", "body_friction", "contact_damping", "friction_damping")
        for name in nonneg:
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
        for name in ("hip_x", "hip_y", "gravity"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"{name}: must be finite, got {getattr(self, name)!r}")
        for name in ("substeps", "ticks_per_step", "body_points_per_edge"):
            v = getattr(self, name)
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {v!r}")
        if self.body_points_per_edge < 2:
            raise ValueError("body_points_per_edge: must be >= 2 (the two corners)")
        for name in ("kp", "kd", "torque_limit", "joint_speed_limit"):
            vals = getattr(self, name)
            for i, v in enumerate(vals):
                if not (v >= 0 and not math.isnan(v)):
                    raise ValueError(f"{name}[{i}] ({JOINT_NAMES[i]}): must be >= 0, got {v}")
                if name in ("kp", "kd") and not math.isfinite(v):
                    raise ValueError(f"{name}[{i}] ({JOINT_NAMES[i]}): must be finite, got {v}")
        for i, (lo, hi) in enumerate(zip(self.joint_lower, self.joint_upper)):
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise ValueError(f"joint_lower/joint_upper[{i}] ({JOINT_NAMES[i]}): must be finite")
            if not lo < hi:
                raise ValueError(
                    f"joint_lower[{i}] ({JOINT_NAMES[i]}) = {lo} must be < joint_upper[{i}] = {hi}"
                )
        if self.speed_limits and any(v <= 0 for v in self.joint_speed_limit):
            raise ValueError("joint_speed_limit: must be > 0 for every joint when speed_limits is on")
        if self.contact_integrator not in CONTACT_INTEGRATORS:
            raise ValueError(f"contact_integrator: expected one of {CONTACT_INTEGRATORS}, "
                             f"got {self.contact_integrator!r}")
        if not (isinstance(self.contact_theta, (int, float)) and 0.5 <= self.contact_theta <= 1.0):
            raise ValueError(f"contact_theta: must be in [0.5, 1] (stable at any dt), got {self.contact_theta!r}")
        if abs(self.hip_x) > self.body_length / 2 or abs(self.hip_y) > self.body_height / 2:
            raise ValueError("hip_x/hip_y: the hip point must lie on or inside the body box")
        # Explicit penalty contacts are stable only while the stiffest spring on the lightest
        # link resolves in time: omega * dt < 2 for symplectic Euler; we ask for a 2x margin.
        # (the implicit integrator has no such bound: it is stable at any dt; the fidelity it
        # keeps at a long dt is measured by bench/stable_step.py)
        omega = math.sqrt(max(self.contact_stiffness, self.friction_stiffness) / self.tip_mass)
        explicit = self.contact_integrator == "explicit"
        if explicit and omega * self.dt > 1.0:
            raise ValueError(
                f"dt: {self.dt:.3g} s (pd_dt / substeps) is too long for contact_stiffness "
                f"{self.contact_stiffness:g} N/m on a {self.tip_mass:.3g} kg foot: need "
                f"dt <= {1.0 / omega:.3g} s (omega * dt <= 1); raise substeps or soften contacts"
            )
        damp = max(self.contact_damping, self.friction_damping) * self.dt / self.tip_mass
        if explicit and damp > 1.0:
            raise ValueError(
                f"contact_damping/friction_damping: c * dt / m_tip = {damp:.3g} > 1 is unstable "
                f"with explicit damping at dt = {self.dt:.3g} s"
            )
        # PD with torque held over a tick: stable while Kp * pd_dt^2 / I_lower < 1 (margin 4x)
        i_knee = self.lower_mass * self.lower_length**2 / 3.0
        for i, k in enumerate(self.kp):
            if k * self.pd_dt**2 / i_knee > 1.0:
                raise ValueError(
                    f"kp[{i}] ({JOINT_NAMES[i]}) = {k} is too stiff for a PD tick of {self.pd_dt} s "
                    f"(torque is held over the tick): need kp <= {i_knee / self.pd_dt**2:.3g}"
                )

    # ------------------------------------------------------------------
    @classmethod
    def paper(cls, **overrides) -> "ModelConfig":
        """The paper's PD gains (Kp 100, Kd 2 / 1) with every other default."""
        kw = dict(kp=PAPER_KP, kd=PAPER_KD)
        kw.update(overrides)
        return cls(**kw)

    def replace(self, **changes) -> "ModelConfig":
        return dataclasses.replace(self, **changes)


LIDAR_METHODS = ("march", "exact")


@dataclass
class LidarConfig:
    """LiDAR rays cast from a point on the body, marched on the terrain SDF.

    Angles are measured from the body's forward axis (counter-clockwise positive), so
    -90 deg is straight down out of the body and the default fan looks forward-down.
    Distances are reported divided by ``max_range`` (1.0 = nothing hit).
    """

    n_rays: int = 20
    max_range: float = 20.0  # m
    angle_min: float = -90.0  # deg, first ray
    angle_max: float = -12.0  # deg, last ray
    origin: Tuple[float, float] = (4.55, 0.0)  # m, body frame: the front face of the body
    body_frame: bool = True  # rays turn with the body (False: world-fixed fan)
    min_step: float = 0.1  # m, smallest march step (taken only where the SDF proves it empty)
    safe_steps: bool = True  # False: the old march, whose min_step could step over thin features
    max_steps: int = 96  # march iterations before giving up (reported as no hit)
    tolerance: float = 1e-4  # m, hit accuracy
    # "march": sphere tracing on the SDF (the default, what every shipped policy saw);
    # "exact": each ray intersected analytically with the heightfield's segments, the gaps'
    # walls and floors and the boxes (taichi_quad.lidar.cast_exact)
    method: str = "march"

    def __post_init__(self):
        self.origin = _pair(self.origin, "origin")
        if not isinstance(self.n_rays, int) or self.n_rays < 1:
            raise ValueError(f"n_rays: must be an integer >= 1, got {self.n_rays!r}")
        for name in ("max_range", "min_step", "tolerance"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name}: must be a finite number > 0, got {v!r}")
        if not isinstance(self.max_steps, int) or self.max_steps < 1:
            raise ValueError(f"max_steps: must be an integer >= 1, got {self.max_steps!r}")
        if self.method not in LIDAR_METHODS:
            raise ValueError(f"method: expected one of {LIDAR_METHODS}, got {self.method!r}")
        if not self.angle_min <= self.angle_max:
            raise ValueError(f"angle_min ({self.angle_min}) must be <= angle_max ({self.angle_max})")

    @property
    def angles_rad(self):
        import numpy as np

        if self.n_rays == 1:
            return np.array([math.radians(self.angle_min)])
        return np.radians(np.linspace(self.angle_min, self.angle_max, self.n_rays))
