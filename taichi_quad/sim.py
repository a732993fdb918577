"""Batched reduced-coordinate simulator of the 2-D quadruped, written as Taichi kernels.

One :class:`Simulator` holds ``n_envs`` independent robots, each on its own terrain.

Dynamics (per env, 11 DoF, see :mod:`taichi_quad.config` for the coordinates)
------------------------------------------------------------------------------
* ``M(q) qdd = Q``: the mass matrix is assembled from per-link Jacobians; it has an
  arrowhead structure (3 base DoF, four 2-DoF legs), so it is solved exactly by a Schur
  complement (four 2x2 and one 3x3 inverse) instead of a dense 11x11 Cholesky.
* ``Q`` = joint torques + gravity + contact forces (mapped by ``J^T``) - velocity-product
  (centripetal) terms.  In 2-D there is no gyroscopic term.
* PD at 100 Hz: ``tau = clip(Kp (q* - q) - Kd qd, +-torque_limit)`` computed at the start of
  each PD tick and held over its substeps (``pd_dt / substeps`` each).
* Integration: semi-implicit Euler.  Joint speeds are clipped after each update (paper
  Alg. 2) and joint limits are enforced by stopping the joint exactly at its limit (the
  limit holds under any torque).  The base velocity is then set from the system's linear
  and angular momentum, which are advanced by the external impulses only; so momentum is
  conserved to round-off in flight whatever the joints do, and joint clipping and limits act
  as internal impulses.
* Contacts: penalty springs on contact points (knees, shins, feet, body faces) against the
  terrain SDF: normal spring-damper (force >= 0) and a tangential stick spring with an
  anchor point, capped by Coulomb's mu * f_n (true static friction: no creep on a slope).
  A body point below the surface sets ``body_contact`` (the fall signal).

Shapes: every per-env array is ``(n_envs, ...)``.  Getters return NumPy copies; the
``*_into`` methods write into any array Taichi accepts (NumPy, or a torch tensor on the
arch's device, without a copy).
"""

from typing import Optional, Union

import numpy as np
import taichi as ti

from .config import N_JOINTS, N_LEGS, N_Q, LidarConfig, ModelConfig
from .model import SEG_UPPER, Model
from .terrain import CourseConfig, CoursePool, Terrain, TerrainBatch, TerrainField, generate_courses

RUNAWAY_SPEED = 1.0e4  # m/s or rad/s: any |qd| above this is a blow-up
RUNAWAY_POS = 1.0e6  # m: |x| or |y| above this is a blow-up


@ti.func
def _perp(v):
    return ti.Vector([-v[1], v[0]])


@ti.func
def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


@ti.func
def _rot(th, v):
    c = ti.cos(th)
    s = ti.sin(th)
    return ti.Vector([c * v[0] - s * v[1], s * v[0] + c * v[1]])


@ti.data_oriented
class Simulator:
    """``n_envs`` quadrupeds stepped in parallel.

    Parameters
    ----------
    n_envs: number of independent envs.
    config: :class:`ModelConfig` (robot, joints, contact, time step).
    lidar: :class:`LidarConfig`.
    terrain_samples, max_boxes, max_gaps: terrain capacity per env (defaults fit the
        paper's course from :func:`generate_courses`).
    terrain: initial terrain: a :class:`Terrain` (copied to all envs), a
        :class:`TerrainBatch` with ``n_envs`` rows, or ``None`` for flat ground at y = 0.

    serial: run the env loop on one thread (default: only for n_envs <= 8, where a parallel
        launch's dispatch cost exceeds the work).

    ``ti.init`` must have been called (see :func:`taichi_quad.init`); the float precision
    is Taichi's ``default_fp``.
    """

    def __init__(self, n_envs: int, config: Optional[ModelConfig] = None, lidar: Optional[LidarConfig] = None,
                 terrain_samples: Optional[int] = None, max_boxes: int = 8, max_gaps: int = 8,
                 terrain: Union[None, Terrain, TerrainBatch] = None, serial: Optional[bool] = None):
        if not isinstance(n_envs, (int, np.integer)) or n_envs < 1:
            raise ValueError(f"n_envs: must be an integer >= 1, got {n_envs!r}")
        self.n_envs = int(n_envs)
        self.serial = bool(self.n_envs <= 8 if serial is None else serial)
        # Taichi's CPU range-for hands out big chunks by default (one thread did all the work
        # at 512 envs); small chunks balance the envs over the threads
        self.block_dim = 8
        self.np_float = np.float64 if ti.lang.impl.get_runtime().default_fp == ti.f64 else np.float32
        self.config = config if config is not None else ModelConfig()
        self.model = Model.from_config(self.config)
        self.lidar_config = lidar if lidar is not None else LidarConfig()
        cfg, m = self.config, self.model
        N = self.n_envs

        # ---- compile-time constants ----
        self.dt = cfg.dt
        self.substeps = cfg.substeps
        self.pd_dt = cfg.pd_dt
        self.l1 = cfg.upper_length
        self.l2 = cfg.lower_length
        self.mb = cfg.body_mass
        self.mu_ = cfg.upper_mass
        self.ml = cfg.lower_mass
        self.mtot = cfg.total_mass
        self.Ib = m.body_inertia
        self.Iu = m.upper_inertia
        self.Il = m.lower_inertia
        self.g = cfg.gravity
        self.hips = tuple(tuple(float(v) for v in h) for h in m.hips)
        self.kp = cfg.kp
        self.kd = cfg.kd
        self.tau_max = cfg.torque_limit
        self.q_lo = cfg.joint_lower
        self.q_hi = cfg.joint_upper
        self.v_max = cfg.joint_speed_limit
        self.use_limits = bool(cfg.joint_limits)
        self.use_speed = bool(cfg.speed_limits)
        self.fixed = bool(cfg.fixed_base)
        self.kn = cfg.contact_stiffness
        self.cn = cfg.contact_damping
        self.kt = cfg.friction_stiffness
        self.ct = cfg.friction_damping
        self.mu_leg = cfg.friction
        self.mu_body = cfg.body_friction
        self.n_lp = m.n_leg_points
        self.n_bp = m.n_body_points
        self.n_cp = m.n_contact_points
        lc = self.lidar_config
        self.n_rays = lc.n_rays
        self.ray_origin = tuple(float(v) for v in lc.origin)
        self.ray_body_frame = bool(lc.body_frame)
        self.ray_range = float(lc.max_range)
        self.ray_steps = int(lc.max_steps)
        self.ray_tol = float(lc.tolerance)
        self.ray_min_step = float(lc.min_step)
        self.ray_refine = 12  # regula-falsi iterations after a ray steps inside the terrain

        # ---- static tables ----
        self.leg_pts = ti.Vector.field(2, float, shape=self.n_lp)  # (segment, distance)
        self.leg_pts_lower = ti.field(ti.i32, shape=self.n_lp)
        self.body_pts = ti.Vector.field(2, float, shape=self.n_bp)
        self.ray_angles = ti.field(float, shape=self.n_rays)
        self.leg_pts.from_numpy(m.leg_points.astype(self.np_float))
        self.leg_pts_lower.from_numpy(m.lower_point_mask.astype(np.int32))
        self.body_pts.from_numpy(m.body_points.astype(self.np_float))
        self.ray_angles.from_numpy(lc.angles_rad.astype(self.np_float))

        # ---- state (n_envs, ...) ----
        self.q = ti.field(float, shape=(N, N_Q))
        self.qd = ti.field(float, shape=(N, N_Q))
        self.anchor = ti.Vector.field(2, float, shape=(N, self.n_cp))
        self.in_contact = ti.field(ti.i32, shape=(N, self.n_cp))
        # ---- control ----
        self.target = ti.field(float, shape=(N, N_JOINTS))
        self.body_force = ti.Vector.field(3, float, shape=N)  # Fx (N), Fy (N), torque (Nm)
        # ---- outputs of the last step() / tick() ----
        self.tau = ti.field(float, shape=(N, N_JOINTS))
        self.tau_abs_mean = ti.field(float, shape=(N, N_JOINTS))
        self.qdd_mean = ti.field(float, shape=(N, N_JOINTS))
        self.qdd_sq_mean = ti.field(float, shape=(N, N_JOINTS))
        self.contact_force = ti.Vector.field(2, float, shape=(N, self.n_cp))
        self.foot_contact = ti.field(ti.i32, shape=(N, N_LEGS))
        self.foot_contact_frac = ti.field(float, shape=(N, N_LEGS))  # fraction of the last call's substeps in contact
        self.body_contact = ti.field(ti.i32, shape=N)
        self.blowup = ti.field(ti.i32, shape=N)
        self.lidar_out = ti.field(float, shape=(N, self.n_rays))

        course = CourseConfig()
        ns = terrain_samples if terrain_samples is not None else course.n_samples
        # every contact point lies within this x-distance of the body centre
        reach = max(cfg.body_length / 2, abs(cfg.hip_x) + cfg.upper_length + cfg.lower_length) + 0.5
        self.terrain = TerrainField(N, ns, max_boxes, max_gaps, bound_halfwidth=reach)
        if terrain is None:
            terrain = Terrain.flat(0.0)
        self.set_terrain(terrain)
        self.blowup_count = 0  # blow-ups seen by step()/tick() since construction

    # ==================================================================
    # Public API
    # ==================================================================
    def _ids(self, env_ids) -> np.ndarray:
        if env_ids is None:
            return np.arange(self.n_envs, dtype=np.int32)
        ids = np.asarray(env_ids)
        if ids.dtype == bool:
            if ids.shape != (self.n_envs,):
                raise ValueError(f"env_ids: boolean mask must have shape ({self.n_envs},), got {ids.shape}")
            ids = np.nonzero(ids)[0]
        ids = ids.astype(np.int64).reshape(-1)
        if ids.size and (ids.min() < 0 or ids.max() >= self.n_envs):
            raise ValueError(f"env_ids: out of range [0, {self.n_envs})")
        if len(np.unique(ids)) != len(ids):
            raise ValueError("env_ids: duplicate ids")
        return ids.astype(np.int32)

    def _rows(self, name, arr, n_rows, width) -> np.ndarray:
        a = np.asarray(arr, dtype=np.float64)
        if a.ndim == 0:
            raise ValueError(f"{name}: expected an array of shape ({n_rows}, {width}), got a scalar")
        if a.ndim == 1 and n_rows == 1 and a.shape[0] == width:
            a = a[None]
        if a.ndim == 1 and a.shape[0] == width:
            a = np.broadcast_to(a, (n_rows, width))
        if a.shape != (n_rows, width):
            raise ValueError(f"{name}: expected shape ({n_rows}, {width}), got {np.shape(arr)}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"{name}: contains NaN or inf")
        return np.ascontiguousarray(a, dtype=self.np_float)

    def set_state(self, q, qd=None, env_ids=None) -> None:
        """Set ``q`` (n, 11) and ``qd`` (n, 11, zeros if None) of the envs ``env_ids`` (all if
        None).  Contact anchors, flags, outputs and the blow-up flag of those envs are cleared.
        Joint angles outside the joint limits (when enforced) raise ``ValueError``."""
        ids = self._ids(env_ids)
        q = self._rows("q", q, len(ids), N_Q)
        qd = np.zeros_like(q) if qd is None else self._rows("qd", qd, len(ids), N_Q)
        if self.use_limits:
            lo = np.array(self.q_lo) - 1e-6
            hi = np.array(self.q_hi) + 1e-6
            bad = (q[:, 3:] < lo) | (q[:, 3:] > hi)
            if bad.any():
                r, j = np.argwhere(bad)[0]
                raise ValueError(
                    f"q: joint {j} of row {r} is {q[r, 3 + j]:.4f} rad, outside its limits "
                    f"[{self.q_lo[j]}, {self.q_hi[j]}]"
                )
        if len(ids):
            self._set_state(ids, q, qd)

    def get_state(self, env_ids=None):
        """NumPy copies ``(q, qd)``, each (n, 11)."""
        q = np.empty((self.n_envs, N_Q), self.np_float)
        qd = np.empty((self.n_envs, N_Q), self.np_float)
        self._state_into(q, qd)
        if env_ids is None:
            return q, qd
        ids = self._ids(env_ids)
        return q[ids], qd[ids]

    def state_into(self, q_out, qd_out) -> None:
        """Write q and qd of all envs into arrays of shape (n_envs, 11) (NumPy or torch)."""
        self._state_into(q_out, qd_out)

    def set_targets(self, targets, env_ids=None) -> None:
        """Joint position targets in radians, (n, 8) in the order hip0, knee0, ..., knee3."""
        ids = self._ids(env_ids)
        t = self._rows("targets", targets, len(ids), N_JOINTS)
        if len(ids):
            self._set_rows(self.target, ids, t)

    def set_body_force(self, force, env_ids=None) -> None:
        """An external force on the body's centre of mass, (n, 3): Fx, Fy in N and a torque in
        Nm, applied at every substep until changed."""
        ids = self._ids(env_ids)
        f = self._rows("force", force, len(ids), 3)
        if len(ids):
            self._set_body_force(ids, f)

    def reset_envs(self, env_ids, q, qd=None, targets=None, body_force=None) -> None:
        """:meth:`set_state` plus, in the same launch, new joint targets (n, 8) and body forces
        (n, 3) for the envs ``env_ids`` (each None: targets = q's joint angles, force = 0)."""
        ids = self._ids(env_ids)
        q = self._rows("q", q, len(ids), N_Q)
        self.set_state(q, qd, ids)  # validates and clears contact state
        t = q[:, 3:] if targets is None else self._rows("targets", targets, len(ids), N_JOINTS)
        f = np.zeros((len(ids), 3), self.np_float) if body_force is None else self._rows("body_force", body_force, len(ids), 3)
        if len(ids):
            self._set_controls(ids, np.ascontiguousarray(t), f)

    def read_outputs(self) -> dict:
        """All per-env results of the last call in one launch (NumPy arrays): ``q``, ``qd``
        (n, 11), ``foot_contacts`` (n, 4) bool, ``body_contacts`` (n,) bool, ``blowup`` (n,) bool,
        ``mean_abs_torques``, ``joint_accelerations``, ``joint_acceleration_sq`` (n, 8),
        ``foot_contact_fraction`` (n, 4): the fraction of the call's substeps each lower leg touched."""
        n = self.n_envs
        f = self.np_float
        out = dict(q=np.empty((n, N_Q), f), qd=np.empty((n, N_Q), f), foot_contacts=np.empty((n, N_LEGS), np.int32),
                   body_contacts=np.empty(n, np.int32), blowup=np.empty(n, np.int32),
                   mean_abs_torques=np.empty((n, N_JOINTS), f), joint_accelerations=np.empty((n, N_JOINTS), f),
                   joint_acceleration_sq=np.empty((n, N_JOINTS), f), foot_contact_fraction=np.empty((n, N_LEGS), f))
        self._read_outputs(out["q"], out["qd"], out["foot_contacts"], out["body_contacts"], out["blowup"],
                           out["mean_abs_torques"], out["joint_accelerations"], out["joint_acceleration_sq"],
                           out["foot_contact_fraction"])
        for k in ("foot_contacts", "body_contacts", "blowup"):
            out[k] = out[k].astype(bool)
        return out

    def set_terrain(self, terrain: Union[Terrain, TerrainBatch], env_ids=None) -> None:
        """Give envs a new terrain: a :class:`Terrain` (copied to each) or a
        :class:`TerrainBatch` with one row per env id."""
        ids = self._ids(env_ids)
        if isinstance(terrain, Terrain):
            terrain = TerrainBatch.stack([terrain] * len(ids))
        if not isinstance(terrain, TerrainBatch):
            raise ValueError(f"terrain: expected a Terrain or TerrainBatch, got {type(terrain).__name__}")
        if len(ids):
            self.terrain.write(ids, terrain)

    def random_courses(self, source: Union[np.random.Generator, CoursePool], course: Optional[CourseConfig] = None,
                       env_ids=None) -> TerrainBatch:
        """Install fresh random courses for ``env_ids`` (all if None) and return them.
        ``source``: a NumPy Generator (courses generated now, with ``course``) or a
        :class:`CoursePool` (pre-generated fresh courses, cheaper for frequent small resets)."""
        ids = self._ids(env_ids)
        if isinstance(source, CoursePool):
            batch = source.take(len(ids))
        else:
            batch = generate_courses(len(ids), source, course if course is not None else CourseConfig())
        self.set_terrain(batch, ids)
        return batch

    def sync(self) -> None:
        """Wait for all launched kernels to finish (for timing)."""
        ti.sync()

    def step(self, targets=None, n_ticks: Optional[int] = None) -> None:
        """Advance every env by ``n_ticks`` PD ticks (default: one policy step,
        ``config.ticks_per_step``), optionally setting new joint targets first.

        Envs flagged in :attr:`blowup_flags` are frozen until :meth:`set_state` resets them."""
        if targets is not None:
            self.set_targets(targets)
        n = self.config.ticks_per_step if n_ticks is None else int(n_ticks)
        if n < 1:
            raise ValueError(f"n_ticks: must be >= 1, got {n_ticks}")
        self.blowup_count += int(self._advance(n))

    def tick(self, targets=None) -> None:
        """One PD tick of ``pd_dt`` (10 ms by default)."""
        self.step(targets, n_ticks=1)

    def lidar(self, env_ids=None) -> np.ndarray:
        """Cast the rays; distances / max_range in [0, 1], shape (n_envs, n_rays), or
        (len(env_ids), n_rays) for the selected envs only."""
        if env_ids is None:
            self._lidar()
            return self._read(self.lidar_out)
        ids = self._ids(env_ids)
        if len(ids):
            self._lidar_ids(ids)
        return self._read(self.lidar_out)[ids]

    def lidar_into(self, out) -> None:
        """Cast the rays and write (n_envs, n_rays) normalised distances into ``out``."""
        self._lidar()
        self._copy2(self.lidar_out, out)

    def sdf(self, points, env_ids=None):
        """Terrain SDF of envs ``env_ids`` at ``points`` (n, k, 2): (distance (n, k), normal (n, k, 2))."""
        ids = self._ids(env_ids)
        p = np.asarray(points, dtype=np.float64)
        if p.ndim != 3 or p.shape[0] != len(ids) or p.shape[2] != 2:
            raise ValueError(f"points: expected shape ({len(ids)}, k, 2), got {p.shape}")
        d = np.zeros(p.shape[:2], dtype=self.np_float)
        n = np.zeros(p.shape, dtype=self.np_float)
        self._sdf(ids, np.ascontiguousarray(p, dtype=self.np_float), d, n)
        return d, n

    # ---- outputs (NumPy copies) ----
    @property
    def foot_contacts(self) -> np.ndarray:
        """(n_envs, 4) bool: a lower-leg contact point touches the terrain (last substep)."""
        return self._read(self.foot_contact).astype(bool)

    @property
    def body_contacts(self) -> np.ndarray:
        """(n_envs,) bool: a body point touched the terrain at any substep of the last call."""
        return self._read(self.body_contact).astype(bool)

    @property
    def torques(self) -> np.ndarray:
        """(n_envs, 8) joint torques (Nm) applied in the last PD tick."""
        return self._read(self.tau)

    @property
    def mean_abs_torques(self) -> np.ndarray:
        """(n_envs, 8) mean |torque| (Nm) over the PD ticks of the last call."""
        return self._read(self.tau_abs_mean)

    @property
    def joint_accelerations(self) -> np.ndarray:
        """(n_envs, 8) mean joint acceleration (rad/s^2) over the last call: delta qd / time."""
        return self._read(self.qdd_mean)

    @property
    def joint_acceleration_sq(self) -> np.ndarray:
        """(n_envs, 8) mean over the substeps of the last call of the squared joint
        acceleration (rad^2/s^4), with qdd = (qd_new - qd_old) / dt per substep."""
        return self._read(self.qdd_sq_mean)

    @property
    def contact_forces(self) -> np.ndarray:
        """(n_envs, n_contact_points, 2) world-frame contact forces (N) at the last substep;
        points are leg-major (leg 0: knee, shin, foot; ...) then the body points."""
        return self._read(self.contact_force, vec=True)

    @property
    def blowup_flags(self) -> np.ndarray:
        """(n_envs,) bool: the env's state became non-finite or ran away; it is frozen at its
        last good state until set_state resets it."""
        return self._read(self.blowup).astype(bool)

    # ==================================================================
    # Kernels: small helpers
    # ==================================================================
    @ti.kernel
    def _set_rows(self, f: ti.template(), ids: ti.types.ndarray(), vals: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for r, j in ti.ndrange(ids.shape[0], vals.shape[1]):
            f[ids[r], j] = vals[r, j]

    @ti.kernel
    def _set_body_force(self, ids: ti.types.ndarray(), vals: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for r in range(ids.shape[0]):
            self.body_force[ids[r]] = ti.Vector([vals[r, 0], vals[r, 1], vals[r, 2]])

    @ti.kernel
    def _copy1(self, f: ti.template(), out: ti.types.ndarray()):
        ti.loop_config(serialize=True)  # a copy is cheaper than a parallel launch here
        for i in range(f.shape[0]):
            out[i] = f[i]

    @ti.kernel
    def _copy2(self, f: ti.template(), out: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for i in range(f.shape[0]):
            for j in range(f.shape[1]):
                out[i, j] = f[i, j]

    @ti.kernel
    def _copy2v(self, f: ti.template(), out: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for i in range(f.shape[0]):
            for j in range(f.shape[1]):
                v = f[i, j]
                out[i, j, 0] = v[0]
                out[i, j, 1] = v[1]

    def _read(self, f, dtype=None, vec=False) -> np.ndarray:
        shape = f.shape + ((2,) if vec else ())
        out = np.empty(shape, dtype=dtype or (np.int32 if f.dtype == ti.i32 else self.np_float))
        if vec:
            self._copy2v(f, out)
        elif len(f.shape) == 1:
            self._copy1(f, out)
        else:
            self._copy2(f, out)
        return out

    @ti.kernel
    def _state_into(self, q_out: ti.types.ndarray(), qd_out: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for e in range(self.n_envs):
            for i in range(N_Q):
                q_out[e, i] = self.q[e, i]
                qd_out[e, i] = self.qd[e, i]

    @ti.kernel
    def _set_state(self, ids: ti.types.ndarray(), q: ti.types.ndarray(), qd: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for r in range(ids.shape[0]):
            e = ids[r]
            for i in range(N_Q):
                self.q[e, i] = q[r, i]
                self.qd[e, i] = qd[r, i]
            for c in range(self.n_cp):
                self.in_contact[e, c] = 0
                self.anchor[e, c] = ti.Vector([0.0, 0.0])
                self.contact_force[e, c] = ti.Vector([0.0, 0.0])
            for j in range(N_JOINTS):
                self.tau[e, j] = 0.0
                self.tau_abs_mean[e, j] = 0.0
                self.qdd_mean[e, j] = 0.0
                self.qdd_sq_mean[e, j] = 0.0
            for k in range(N_LEGS):
                self.foot_contact[e, k] = 0
                self.foot_contact_frac[e, k] = 0.0
            self.body_contact[e] = 0
            self.blowup[e] = 0

    @ti.kernel
    def _set_controls(self, ids: ti.types.ndarray(), t: ti.types.ndarray(), f: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for r in range(ids.shape[0]):
            e = ids[r]
            for j in range(N_JOINTS):
                self.target[e, j] = t[r, j]
            self.body_force[e] = ti.Vector([f[r, 0], f[r, 1], f[r, 2]])

    @ti.kernel
    def _read_outputs(self, q: ti.types.ndarray(), qd: ti.types.ndarray(), feet: ti.types.ndarray(),
                      body: ti.types.ndarray(), blow: ti.types.ndarray(), tau: ti.types.ndarray(),
                      qdd: ti.types.ndarray(), qdd_sq: ti.types.ndarray(), feet_frac: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for e in range(self.n_envs):
            for i in range(N_Q):
                q[e, i] = self.q[e, i]
                qd[e, i] = self.qd[e, i]
            for k in range(N_LEGS):
                feet[e, k] = self.foot_contact[e, k]
                feet_frac[e, k] = self.foot_contact_frac[e, k]
            for j in range(N_JOINTS):
                tau[e, j] = self.tau_abs_mean[e, j]
                qdd[e, j] = self.qdd_mean[e, j]
                qdd_sq[e, j] = self.qdd_sq_mean[e, j]
            body[e] = self.body_contact[e]
            blow[e] = self.blowup[e]

    @ti.kernel
    def _sdf(self, ids: ti.types.ndarray(), p: ti.types.ndarray(), d: ti.types.ndarray(), n: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for r, k in ti.ndrange(p.shape[0], p.shape[1]):
            dd, nn = self.terrain.sdf(ids[r], ti.Vector([p[r, k, 0], p[r, k, 1]]))
            d[r, k] = dd
            n[r, k, 0] = nn[0]
            n[r, k, 1] = nn[1]

    # ==================================================================
    # Physics
    # ==================================================================
    # The stage functions below are shared by the forward kernels and the differentiable path
    # (taichi_quad.diff).  They are written so that Taichi's reverse-mode autodiff compiles
    # them quickly: no local matrix is mutated element by element or re-assigned (each is
    # built once from scalar expressions held in Python lists); element stores into local
    # matrices made the AD passes of Taichi 1.7 take minutes (measured in the README's
    # "Differentiable simulation" section).
    @ti.func
    def _kin(self, q):
        """Kinematics at q: K (6x4), column k = [rh, u1, u2] of leg k (hip point relative to
        the body centre, unit vectors along the upper and lower leg), and (cos, sin) of pitch."""
        th = q[2]
        c = ti.cos(th)
        s = ti.sin(th)
        Kv = [0.0] * (6 * N_LEGS)  # Kv[6 k + i] = K[i, k]: scalar variables
        for k in ti.static(range(N_LEGS)):
            rh, u1, u2 = self._leg_kin(c, s, th, self.hips[k][0], self.hips[k][1], q[3 + 2 * k], q[4 + 2 * k])
            Kv[6 * k + 0] = rh[0]
            Kv[6 * k + 1] = rh[1]
            Kv[6 * k + 2] = u1[0]
            Kv[6 * k + 3] = u1[1]
            Kv[6 * k + 4] = u2[0]
            Kv[6 * k + 5] = u2[1]
        K = ti.Matrix([[Kv[6 * k + i] for k in ti.static(range(N_LEGS))] for i in ti.static(range(6))])
        return K, ti.Vector([c, s])

    @ti.func
    def _leg_kin(self, c, s, th, hx, hy, q_hip, q_knee):
        """One leg's frame (rh, u1, u2) from the pitch (cos c, sin s, angle th), its hip point
        (hx, hy) in the body frame and its joint angles."""
        p1 = th + q_hip
        p2 = p1 + q_knee
        return (ti.Vector([c * hx - s * hy, s * hx + c * hy]), ti.Vector([ti.sin(p1), -ti.cos(p1)]),
                ti.Vector([ti.sin(p2), -ti.cos(p2)]))

    @ti.func
    def _leg_point(self, seg, dist, u1, u2):
        """Offsets of the point ``dist`` metres down segment ``seg`` (0 upper, 1 lower) of a leg:
        r1 from the hip and r2 from the knee (zero on the upper leg)."""
        lower = seg != SEG_UPPER
        r2x = ti.select(lower, dist * u2[0], 0.0)
        r2y = ti.select(lower, dist * u2[1], 0.0)
        r1 = ti.Vector([ti.select(lower, self.l1 * u1[0] + r2x, dist * u1[0]),
                        ti.select(lower, self.l1 * u1[1] + r2y, dist * u1[1])])
        return r1, ti.Vector([r2x, r2y])

    @ti.func
    def _blocks(self, K, mtot, Ib):
        """Mass-matrix blocks: A (3x3 base), B (3x8 base-joint), D (2x8: leg k's 2x2 block in
        columns 2k, 2k+1).  ``mtot``: the robot's total mass, ``Ib``: the body's inertia (the
        forward kernels pass the config's constants, the differentiable path its parameters)."""
        a02 = 0.0
        a12 = 0.0
        a22 = Ib
        Bc = [0.0] * (3 * N_JOINTS)  # Bc[3 column + row]: scalar variables
        Dc = [0.0] * (2 * N_JOINTS)  # Dc[2 column + row]
        for k in ti.static(range(N_LEGS)):
            rh = ti.Vector([K[0, k], K[1, k]])
            u1 = ti.Vector([K[2, k], K[3, k]])
            u2 = ti.Vector([K[4, k], K[5, k]])
            for link in ti.static(range(2)):
                m = ti.static(self.mu_ if link == 0 else self.ml)
                I = ti.static(self.Iu if link == 0 else self.Il)
                r1, r2 = self._leg_point(link, ti.static(0.5 * (self.l1 if link == 0 else self.l2)), u1, u2)
                r0 = rh + r1
                c0 = _perp(r0)
                c1 = _perp(r1)
                a02 = a02 + m * c0[0]
                a12 = a12 + m * c0[1]
                a22 = a22 + (m * c0.dot(c0) + I)
                ca = ti.static(2 * k)
                Bc[3 * ca] = Bc[3 * ca] + m * c1[0]
                Bc[3 * ca + 1] = Bc[3 * ca + 1] + m * c1[1]
                Bc[3 * ca + 2] = Bc[3 * ca + 2] + (m * c0.dot(c1) + I)
                Dc[2 * ca] = Dc[2 * ca] + (m * c1.dot(c1) + I)
                if ti.static(link == 1):
                    c2 = _perp(r2)
                    cb = ti.static(2 * k + 1)
                    Bc[3 * cb] = Bc[3 * cb] + m * c2[0]
                    Bc[3 * cb + 1] = Bc[3 * cb + 1] + m * c2[1]
                    Bc[3 * cb + 2] = Bc[3 * cb + 2] + (m * c0.dot(c2) + I)
                    Dc[2 * cb] = Dc[2 * cb] + (m * c1.dot(c2) + I)
                    Dc[2 * ca + 1] = Dc[2 * ca + 1] + (m * c1.dot(c2) + I)
                    Dc[2 * cb + 1] = Dc[2 * cb + 1] + (m * c2.dot(c2) + I)
        A = ti.Matrix([[mtot, 0.0, a02], [0.0, mtot, a12], [a02, a12, a22]])
        B = ti.Matrix([[Bc[3 * j + i] for j in ti.static(range(N_JOINTS))] for i in ti.static(range(3))])
        D = ti.Matrix([[Dc[2 * j + i] for j in ti.static(range(N_JOINTS))] for i in ti.static(range(2))])
        return A, B, D

    @ti.func
    def _no_contact(self, e, c):
        if self.in_contact[e, c]:
            self.in_contact[e, c] = 0
            self.contact_force[e, c] = ti.Vector([0.0, 0.0])

    @ti.func
    def _contact_law(self, p, v, d, n, a_prev, was, mu):
        """The penalty contact law at a point p (velocity v) at signed distance d < 0 with
        outward normal n: a normal spring-damper (force >= 0) and a tangential stick spring
        from the anchor (``a_prev`` when the point was already in contact, else p itself) capped
        by Coulomb's ``mu`` * f_n; sliding, the stick spring stretches no further than Coulomb
        allows.  Returns (force, new anchor).  Pure: shared by the forward kernels and the
        differentiable path."""
        vn = v[0] * n[0] + v[1] * n[1]
        fn = ti.max(-self.kn * d - self.cn * vn, 0.0)
        tx = n[1]
        ty = -n[0]
        ax = ti.select(was != 0, a_prev[0], p[0])
        ay = ti.select(was != 0, a_prev[1], p[1])
        s0 = (p[0] - ax) * tx + (p[1] - ay) * ty
        ft0 = -self.kt * s0 - self.ct * (v[0] * tx + v[1] * ty)
        fmax = mu * fn
        ft = ti.min(ti.max(ft0, -fmax), fmax)
        s = ti.select(ft != ft0, -ft / self.kt, s0)
        return ti.Vector([fn * n[0] + ft * tx, fn * n[1] + ft * ty]), ti.Vector([p[0] - s * tx, p[1] - s * ty])

    @ti.func
    def _contact(self, e, c, p, v, mu, hbound):
        """Penalty contact at point p (velocity v) of contact slot c; returns (force, touching).
        ``hbound`` bounds the terrain's height near the robot: points above it skip the SDF."""
        F = ti.Vector([0.0, 0.0])
        touching = 0
        if p[1] >= hbound:
            self._no_contact(e, c)
        else:
            d, n = self.terrain.sdf(e, p)
            if d < 0.0:
                touching = 1
                F, a = self._contact_law(p, v, d, n, self.anchor[e, c], self.in_contact[e, c], mu)
                self.anchor[e, c] = a
                self.in_contact[e, c] = 1
                self.contact_force[e, c] = F
            else:
                self._no_contact(e, c)
        return F, touching

    @ti.func
    def _base_forces(self, bf, mtot):
        """Start of the force sums: (Qb, Fext, Text) from the external body force ``bf``
        (Fx, Fy, torque) and all of gravity's linear part (``mtot``: the total mass)."""
        Qb = ti.Vector([bf[0], bf[1] + mtot * self.g, bf[2]])
        Fext = ti.Vector([bf[0], bf[1] + mtot * self.g])
        return Qb, Fext, bf[2]

    @ti.func
    def _leg_frame(self, k: ti.template(), K):
        """(rh, u1, u2) of leg k: hip offset from the body centre, unit upper and lower leg."""
        return ti.Vector([K[0, k], K[1, k]]), ti.Vector([K[2, k], K[3, k]]), ti.Vector([K[4, k], K[5, k]])

    @ti.func
    def _link_force(self, k: ti.template(), link: ti.template(), K, qd):
        """Gravity's torques and the velocity-product (centripetal) forces of link ``link``
        (0 upper, 1 lower) of leg k: increments (dQb (3), dText, dQa, dQk) of the base forces,
        the external torque and the leg's two joint forces."""
        ja = ti.static(3 + 2 * k)
        rh, u1, u2 = self._leg_frame(k, K)
        w0 = qd[2]
        w1 = w0 + qd[ja]
        w2 = w1 + qd[ja + 1]
        m = ti.static(self.mu_ if link == 0 else self.ml)
        r1, r2 = self._leg_point(link, ti.static(0.5 * (self.l1 if link == 0 else self.l2)), u1, u2)
        avp = -w0 * w0 * rh - w1 * w1 * (r1 - r2) - w2 * w2 * r2
        r0 = rh + r1
        Fi = -m * avp
        Fg = m * ti.Vector([0.0, self.g])
        F = Fi + Fg
        return ti.Vector([Fi[0], Fi[1], _cross(r0, F)]), _cross(r0, Fg), _cross(r1, F), _cross(r2, F)

    @ti.func
    def _leg_contact_point(self, k: ti.template(), lp, K, q, qd):
        """Contact point ``lp`` = (segment, distance) of leg k: offsets r0 (from the body
        centre), r1 (from the hip), r2 (from the knee), world position and velocity."""
        rh, u1, u2 = self._leg_frame(k, K)
        return self._leg_point_state(rh, u1, u2, lp, q, qd, qd[3 + 2 * k], qd[4 + 2 * k])

    @ti.func
    def _leg_point_state(self, rh, u1, u2, lp, q, qd, w_hip, w_knee):
        """:meth:`_leg_contact_point` from the leg's frame and joint speeds."""
        r1, r2 = self._leg_point(int(lp[0]), lp[1], u1, u2)
        r0 = rh + r1
        v = ti.Vector([qd[0], qd[1]]) + qd[2] * _perp(r0) + w_hip * _perp(r1) + w_knee * _perp(r2)
        return r0, r1, r2, ti.Vector([q[0], q[1]]) + r0, v

    @ti.func
    def _body_contact_point(self, bp, cs, q, qd):
        """Body contact point ``bp`` (body frame): offset r0 from the centre, position, velocity."""
        r0 = ti.Vector([cs[0] * bp[0] - cs[1] * bp[1], cs[1] * bp[0] + cs[0] * bp[1]])
        v = ti.Vector([qd[0], qd[1]]) + qd[2] * _perp(r0)
        return r0, ti.Vector([q[0], q[1]]) + r0, v

    @ti.func
    def _forces(self, e, q, qd, tau, K, cs):
        """Generalised forces: Qb (3), Qj (8) in total, plus the external force (2) and torque
        about the body's centre of mass, lower-leg contact flags (4) and body contact.  Updates
        the contact anchors and flags of env e.  (The differentiable path sums the same terms
        in the same order from stored contact forces: ``DiffSimulator._k_forces``.)"""
        Qb, Fext, Text = self._base_forces(self.body_force[e], self.mtot)
        Qj = ti.Vector.zero(float, N_JOINTS)
        feet = ti.Vector.zero(ti.i32, N_LEGS)
        hbound = self.terrain.height_bound(e, q[0])
        for k in ti.static(range(N_LEGS)):
            Qa = tau[2 * k]
            Qk = tau[2 * k + 1]
            for link in ti.static(range(2)):
                dQb, dT, dQa, dQk = self._link_force(k, link, K, qd)
                Qb += dQb
                Text += dT
                Qa += dQa
                Qk += dQk
            for j in range(self.n_lp):  # contacts: knee, shin, foot
                r0, r1, r2, p, v = self._leg_contact_point(k, self.leg_pts[j], K, q, qd)
                F, touching = self._contact(e, k * self.n_lp + j, p, v, self.mu_leg, hbound)
                if touching:
                    Qb += ti.Vector([F[0], F[1], _cross(r0, F)])
                    Fext += F
                    Text += _cross(r0, F)
                    Qa += _cross(r1, F)
                    Qk += _cross(r2, F)
                    if self.leg_pts_lower[j]:
                        feet[k] = 1
            Qj[2 * k] = Qa
            Qj[2 * k + 1] = Qk
        body = 0
        for j in range(self.n_bp):
            r0, p, v = self._body_contact_point(self.body_pts[j], cs, q, qd)
            F, touching = self._contact(e, N_LEGS * self.n_lp + j, p, v, self.mu_body, hbound)
            if touching:
                Qb += ti.Vector([F[0], F[1], _cross(r0, F)])
                Fext += F
                Text += _cross(r0, F)
                body = 1
        return Qb, Qj, Fext, Text, feet, body

    @ti.func
    def _pd(self, j: ti.template(), target, q, qd, kp, kd):
        """PD torque of joint j, clipped to its torque limit."""
        u = kp * (target - q[3 + j]) - kd * qd[3 + j]
        return ti.min(ti.max(u, -self.tau_max[j]), self.tau_max[j])

    @ti.func
    def _solve(self, A, B, D, Qb, Qj):
        """Exact solve of the arrowhead system [[A, B], [B^T, blockdiag(D_k)]] a = [Qb, Qj].
        Returns (a_base (3), a_joints (8), S^-1 (3x3), D^-1 (2x8, leg k's block in columns 2k, 2k+1))."""
        S0, r0, D0 = self._leg_schur(0, B, D, Qj)
        S1, r1, D1 = self._leg_schur(1, B, D, Qj)
        S2, r2, D2 = self._leg_schur(2, B, D, Qj)
        S3, r3, D3 = self._leg_schur(3, B, D, Qj)
        Dis = (D0, D1, D2, D3)
        S = A - S0 - S1 - S2 - S3
        r = Qb - r0 - r1 - r2 - r3
        ab = ti.Vector([0.0, 0.0, 0.0])
        Sinv = ti.Matrix.zero(float, 3, 3)
        if ti.static(not self.fixed):
            Sinv = S.inverse()
            ab = S.inverse() @ r
        aj = [0.0] * N_JOINTS
        for k in ti.static(range(N_LEGS)):
            rk0 = Qj[2 * k] - B[0, 2 * k] * ab[0] - B[1, 2 * k] * ab[1] - B[2, 2 * k] * ab[2]
            rk1 = Qj[2 * k + 1] - B[0, 2 * k + 1] * ab[0] - B[1, 2 * k + 1] * ab[1] - B[2, 2 * k + 1] * ab[2]
            aj[2 * k] = Dis[k][0, 0] * rk0 + Dis[k][0, 1] * rk1
            aj[2 * k + 1] = Dis[k][1, 0] * rk0 + Dis[k][1, 1] * rk1
        Dinv = ti.Matrix([[Dis[j // 2][i, j % 2] for j in ti.static(range(N_JOINTS))] for i in ti.static(range(2))])
        return ab, ti.Vector(aj), Sinv, Dinv

    @ti.func
    def _leg_schur(self, k: ti.template(), B, D, Qj):
        """Leg k's part of the Schur complement: (B_k D_k^-1 B_k^T, B_k D_k^-1 Qj_k, D_k^-1)."""
        Dk = ti.Matrix([[D[0, 2 * k], D[0, 2 * k + 1]], [D[1, 2 * k], D[1, 2 * k + 1]]])
        Di = Dk.inverse()
        Bk = ti.Matrix([[B[i, 2 * k], B[i, 2 * k + 1]] for i in ti.static(range(3))])
        BD = Bk @ Di
        return BD @ Bk.transpose(), BD @ ti.Vector([Qj[2 * k], Qj[2 * k + 1]]), Di

    @ti.func
    def _joint_response(self, k: ti.template(), i: ti.template(), B, Sinv, Dinv):
        """Column 3 + 2k + i of M^-1: the velocity change of all 11 DoF per unit generalised
        impulse on joint (leg k, 0 = hip / 1 = knee), from the factors of :meth:`_solve`."""
        d0 = Dinv[0, 2 * k + i]
        d1 = Dinv[1, 2 * k + i]
        r = ti.Vector([-(B[m, 2 * k] * d0 + B[m, 2 * k + 1] * d1) for m in ti.static(range(3))])
        ab = Sinv @ r
        x = [ab[0], ab[1], ab[2]] + [0.0] * N_JOINTS
        for leg in ti.static(range(N_LEGS)):
            r0 = -(B[0, 2 * leg] * ab[0] + B[1, 2 * leg] * ab[1] + B[2, 2 * leg] * ab[2])
            r1 = -(B[0, 2 * leg + 1] * ab[0] + B[1, 2 * leg + 1] * ab[1] + B[2, 2 * leg + 1] * ab[2])
            if ti.static(leg == k):
                if ti.static(i == 0):
                    r0 = r0 + 1.0
                else:
                    r1 = r1 + 1.0
            x[3 + 2 * leg] = Dinv[0, 2 * leg] * r0 + Dinv[0, 2 * leg + 1] * r1
            x[4 + 2 * leg] = Dinv[1, 2 * leg] * r0 + Dinv[1, 2 * leg + 1] * r1
        return ti.Vector(x)

    @ti.func
    def _substep(self, e, q, qd, tau, K, cs, A, B, D):
        """One semi-implicit Euler substep.  K, cs, A, B, D are the kinematics and mass blocks
        at q; the same quantities at the new q are returned for the next substep."""
        Qb, Qj, Fext, Text, feet, body = self._forces(e, q, qd, tau, K, cs)
        vel, pb, Sinv, Dinv = self._free_velocity(qd, A, B, D, Qb, Qj)
        vel = self._limit_velocity(q, vel, B, Sinv, Dinv)
        q_new, qd_new, K1, cs1, A1, B1, D1 = self._project(q, qd, vel, pb, Fext, Text, self.mtot, self.Ib)
        return q_new, qd_new, feet, body, K1, cs1, A1, B1, D1

    @ti.func
    def _free_velocity(self, qd, A, B, D, Qb, Qj):
        """Velocity after an unconstrained Euler step, qd + dt M^-1 Q; also the momentum pb
        (linear (2), angular about the body centre) at qd and the solve's factors."""
        dt = self.dt
        vb = ti.Vector([qd[0], qd[1], qd[2]])
        vj = ti.Vector([qd[3 + j] for j in ti.static(range(N_JOINTS))])
        pb = A @ vb + B @ vj  # linear momentum (2) and angular momentum about the body centre
        ab, aj, Sinv, Dinv = self._solve(A, B, D, Qb, Qj)
        vel = ti.Vector([vb[i] + dt * ab[i] for i in ti.static(range(3))] +
                        [vj[j] + dt * aj[j] for j in ti.static(range(N_JOINTS))])
        return vel, pb, Sinv, Dinv

    @ti.func
    def _velocity_bounds(self, q):
        """Allowed joint-speed interval (lo, hi) (8 each): the speed limit (paper Alg. 2) and
        the speed that lands the joint exactly on its position limit within one substep."""
        dt = self.dt
        vlo = [0.0] * N_JOINTS
        vhi = [0.0] * N_JOINTS
        for j in ti.static(range(N_JOINTS)):
            lo = -1.0e30
            hi = 1.0e30
            if ti.static(self.use_speed):
                lo = -self.v_max[j]
                hi = self.v_max[j]
            if ti.static(self.use_limits):
                hi = ti.min(hi, ti.max((self.q_hi[j] - q[3 + j]) / dt, 0.0))
                lo = ti.max(lo, ti.min((self.q_lo[j] - q[3 + j]) / dt, 0.0))
            vlo[j] = lo
            vhi[j] = hi
        return ti.Vector(vlo), ti.Vector(vhi)

    @ti.func
    def _limit_velocity(self, q, vel, B, Sinv, Dinv):
        """Joint speed and position limits applied to the velocity ``vel`` at q (see
        :meth:`_limit_sweeps`)."""
        vel_out, _imp, _side, _clamp = self._limit_sweeps(q, vel, B, Sinv, Dinv)
        return vel_out

    @ti.func
    def _limit_sweeps(self, q, vel, B, Sinv, Dinv):
        """Joint speed and position limits applied to the velocity ``vel`` at q.  Violations
        are removed by impulses along the joint (internal: momentum is kept; inelastic: energy
        can only drop), two projected Gauss-Seidel sweeps, then an exact clamp of the remainder.
        Returns the limited velocity and a record for the adjoint (``DiffSimulator._b_limits``):
        the impulse of sweep s on joint j at index 8 s + j (16), the bound it hit there (-1 lower,
        1 upper, 0 none) and the bound the final clamp applied per joint (8)."""
        imp = ti.Vector.zero(float, 2 * N_JOINTS)
        side = ti.Vector.zero(ti.i32, 2 * N_JOINTS)
        clamp = ti.Vector.zero(ti.i32, N_JOINTS)
        if ti.static(self.use_speed or self.use_limits):
            vlo, vhi = self._velocity_bounds(q)
            active = 1
            for sweep in ti.static(range(2)):
                if active:
                    active = 0
                    for k in ti.static(range(N_LEGS)):
                        for i in ti.static(range(2)):
                            j = ti.static(2 * k + i)
                            cur = vel[3 + j]
                            tgt = ti.min(ti.max(cur, vlo[j]), vhi[j])
                            if tgt != cur:
                                x = self._joint_response(k, i, B, Sinv, Dinv)
                                im = (tgt - cur) / x[3 + j]
                                vel += im * x
                                imp[sweep * N_JOINTS + j] = im
                                side[sweep * N_JOINTS + j] = 1 if tgt == vhi[j] else -1
                                active = 1
            for j in ti.static(range(N_JOINTS)):
                if vel[3 + j] > vhi[j]:
                    clamp[j] = 1
                elif vel[3 + j] < vlo[j]:
                    clamp[j] = -1
                vel[3 + j] = ti.min(ti.max(vel[3 + j], vlo[j]), vhi[j])
        return vel, imp, side, clamp

    @ti.func
    def _project(self, q, qd, vel, pb, Fext, Text, mtot, Ib):
        """Integrate positions with ``vel`` and set the base velocity from the momentum pb
        advanced by the external impulses.  Returns q, qd and the kinematics and mass blocks at
        the new q."""
        dt = self.dt
        vb_new = ti.Vector([vel[0], vel[1], vel[2]])
        vj_new = ti.Vector([vel[3 + j] for j in ti.static(range(N_JOINTS))])
        qb = [q[0], q[1], q[2]]
        if ti.static(not self.fixed):
            for i in ti.static(range(3)):
                qb[i] = q[i] + dt * vb_new[i]
        q_new = ti.Vector(qb + [q[3 + j] + dt * vj_new[j] for j in ti.static(range(N_JOINTS))])
        K1, cs1 = self._kin(q_new)
        A1, B1, D1 = self._blocks(K1, mtot, Ib)
        vbp = [0.0, 0.0, 0.0]
        if ti.static(not self.fixed):
            # base velocity from momentum advanced by the external impulses only
            P = ti.Vector([pb[0], pb[1]]) + dt * Fext
            L = pb[2] + dt * Text - dt * _cross(ti.Vector([vb_new[0], vb_new[1]]), P)
            vb_proj = A1.inverse() @ (ti.Vector([P[0], P[1], L]) - B1 @ vj_new)
            for i in ti.static(range(3)):
                vbp[i] = vb_proj[i]
        qd_new = ti.Vector(vbp + [vj_new[j] for j in ti.static(range(N_JOINTS))])
        return q_new, qd_new, K1, cs1, A1, B1, D1

    @ti.kernel
    def _advance(self, n_ticks: ti.i32) -> ti.i32:
        """Advance all envs by n_ticks PD ticks; returns the number of new blow-ups."""
        n_bad = 0
        ti.loop_config(serialize=self.serial, block_dim=self.block_dim)
        for e in range(self.n_envs):
            if self.blowup[e] == 0:
                q = ti.Vector([self.q[e, i] for i in ti.static(range(N_Q))])
                qd = ti.Vector([self.qd[e, i] for i in ti.static(range(N_Q))])
                q0 = q
                qd0 = qd
                K, cs = self._kin(q)
                A, B, D = self._blocks(K, self.mtot, self.Ib)
                tau = ti.Vector.zero(float, N_JOINTS)
                tau_abs = ti.Vector.zero(float, N_JOINTS)
                qdd_sq = ti.Vector.zero(float, N_JOINTS)
                feet = ti.Vector.zero(ti.i32, N_LEGS)
                feet_sum = ti.Vector.zero(float, N_LEGS)
                body = 0
                bad = 0
                for _t in range(n_ticks):
                    if bad == 0:
                        for j in ti.static(range(N_JOINTS)):
                            tau[j] = self._pd(j, self.target[e, j], q, qd, self.kp[j], self.kd[j])
                            tau_abs[j] += ti.abs(tau[j])
                        for _s in range(self.substeps):
                            q_new, qd_new, f, b, K1, cs1, A1, B1, D1 = self._substep(e, q, qd, tau, K, cs, A, B, D)
                            for j in ti.static(range(N_JOINTS)):
                                a = (qd_new[3 + j] - qd[3 + j]) / self.dt
                                qdd_sq[j] += a * a
                            q = q_new
                            qd = qd_new
                            K = K1
                            cs = cs1
                            A = A1
                            B = B1
                            D = D1
                            feet = f
                            feet_sum += ti.cast(f, float)
                            body = body | b
                        for i in ti.static(range(N_Q)):
                            # NaN fails every comparison, so this also catches NaN
                            if not (ti.abs(qd[i]) < RUNAWAY_SPEED):
                                bad = 1
                        if not (ti.abs(q[0]) < RUNAWAY_POS and ti.abs(q[1]) < RUNAWAY_POS):
                            bad = 1
                if bad:
                    q = q0
                    qd = qd0
                    self.blowup[e] = 1
                    n_bad += 1
                for i in ti.static(range(N_Q)):
                    self.q[e, i] = q[i]
                    self.qd[e, i] = qd[i]
                T = n_ticks * self.pd_dt
                ns = n_ticks * self.substeps
                for j in ti.static(range(N_JOINTS)):
                    self.tau[e, j] = tau[j]
                    self.tau_abs_mean[e, j] = tau_abs[j] / n_ticks
                    self.qdd_mean[e, j] = (qd[3 + j] - qd0[3 + j]) / T
                    self.qdd_sq_mean[e, j] = qdd_sq[j] / ns
                for k in ti.static(range(N_LEGS)):
                    self.foot_contact[e, k] = feet[k]
                    self.foot_contact_frac[e, k] = feet_sum[k] / ns
                self.body_contact[e] = body
        return n_bad

    @ti.kernel
    def _lidar(self):
        ti.loop_config(serialize=self.serial, block_dim=self.block_dim)
        for e, r in ti.ndrange(self.n_envs, self.n_rays):
            self.lidar_out[e, r] = self._cast(e, r)

    @ti.kernel
    def _lidar_ids(self, ids: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for i in range(ids.shape[0]):
            for r in range(self.n_rays):
                self.lidar_out[ids[i], r] = self._cast(ids[i], r)

    @ti.func
    def _cast(self, e, r):
        """Distance / range along ray r of env e (1 = no hit)."""
        th = self.q[e, 2]
        X = ti.Vector([self.q[e, 0], self.q[e, 1]])
        ang = self.ray_angles[r]
        o = X + ti.Vector([self.ray_origin[0], self.ray_origin[1]])
        if ti.static(self.ray_body_frame):
            ang += th
            o = X + _rot(th, ti.Vector([self.ray_origin[0], self.ray_origin[1]]))
        dirv = ti.Vector([ti.cos(ang), ti.sin(ang)])
        R = self.ray_range
        t = 0.0
        # skip straight down to the terrain's local height bound: nothing is hit above it
        hb = self.terrain.height_bound(e, o[0])
        if dirv[1] < 0.0 and o[1] > hb:
            reach = self.terrain.bound_halfwidth / ti.max(ti.abs(dirv[0]), 1e-6)
            t = ti.min(ti.min((o[1] - hb) / -dirv[1], reach), R)
        lo = t
        dlo = 0.0
        res = R
        for _it in range(self.ray_steps):
            d, _n = self.terrain.sdf(e, o + t * dirv)
            if d < self.ray_tol:
                res = t
                if d < 0.0 and t > 0.0:
                    # stepped inside: regula falsi (Illinois) on [lo, t], exact on flat pieces
                    a = lo
                    fa = dlo
                    b = t
                    fb = d
                    side = 0
                    for _b in range(self.ray_refine):
                        mid = b - fb * (b - a) / (fb - fa)
                        dm, _nm = self.terrain.sdf(e, o + mid * dirv)
                        if ti.abs(dm) < self.ray_tol * 0.1:
                            a = mid
                            b = mid
                            break
                        if dm < 0.0:
                            b = mid
                            fb = dm
                            if side == -1:
                                fa *= 0.5
                            side = -1
                        else:
                            a = mid
                            fa = dm
                            if side == 1:
                                fb *= 0.5
                            side = 1
                    res = 0.5 * (a + b)
                break
            if t >= R:
                break
            lo = t
            dlo = d
            t = ti.min(t + ti.max(d, self.ray_min_step), R)
        return ti.min(res, R) / R
