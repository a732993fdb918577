"""Batched reduced-coordinate simulator of the 2-D quadruped, written as Taichi kernels.

One :class:`Simulator` holds ``n_envs`` independent robots, each on its own terrain.  Its step
kernel fuses all substeps of a call for all envs; the equations are the stage functions of
:mod:`taichi_quad.dynamics` (shared with the differentiable path, :mod:`taichi_quad.diff`), the
LiDAR is :func:`taichi_quad.lidar.cast`, the terrain is a
:class:`~taichi_quad.terrain_field.TerrainField`.  This module holds the state, the contact
bookkeeping and the public API.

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

from . import _checks
from . import dynamics as dyn
from . import lidar as lidar_mod
from .config import N_JOINTS, N_LEGS, N_Q, LidarConfig, ModelConfig
from .courses import CourseConfig, CoursePool, generate_courses
from .model import Model
from .terrain import Terrain, TerrainBatch
from .terrain_field import TerrainField

RUNAWAY_SPEED = 1.0e4  # m/s or rad/s: any |qd| above this is a blow-up
RUNAWAY_POS = 1.0e6  # m: |x| or |y| above this is a blow-up
# m: the body's points skip their contact tests when its lowest point is this far above the
# terrain's height bound (far more than the round-off between that bound and a point's own y)
BODY_SKIP_MARGIN = 1.0e-3


def _columns(widths):
    """{name: (start, stop)} of consecutive column blocks of the given widths, and the total."""
    cols, at = {}, 0
    for name, w in widths:
        cols[name] = (at, at + w)
        at += w
    return cols, at


# Simulator.read_outputs: the packed row of one env (flags as 0.0 / 1.0)
_OUT_COLUMNS, _OUT_WIDTH = _columns([
    ("q", N_Q), ("qd", N_Q), ("foot_contacts", N_LEGS), ("body_contacts", 1), ("blowup", 1),
    ("mean_abs_torques", N_JOINTS), ("joint_accelerations", N_JOINTS), ("joint_acceleration_sq", N_JOINTS),
    ("foot_contact_fraction", N_LEGS)])
_OUT_Q, _OUT_QD, _OUT_FEET, _OUT_BODY, _OUT_BLOWUP, _OUT_TAU, _OUT_QDD, _OUT_QDD_SQ, _OUT_FEET_FRAC = (
    _OUT_COLUMNS[k][0] for k in _OUT_COLUMNS)
# Simulator.reset_envs: the packed row of one reset env
_RESET_COLUMNS, _RESET_WIDTH = _columns([("q", N_Q), ("qd", N_Q), ("targets", N_JOINTS), ("force", 3)])
_RESET_Q, _RESET_QD, _RESET_T, _RESET_F = (_RESET_COLUMNS[k][0] for k in _RESET_COLUMNS)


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

    Fields (public, read by :class:`~taichi_quad.diff.DiffSimulator` and tests): ``q``, ``qd``
    (n_envs, 11); ``target`` (n_envs, 8); ``body_force`` (n_envs,) 3-vectors; ``terrain``;
    ``leg_pts`` (segment, distance) and ``body_pts`` (body frame), the contact-point tables.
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
        self.consts = dyn.Constants.from_model(self.model)  # compile-time constants of the stages
        self.lidar_consts = lidar_mod.LidarConstants.from_config(self.lidar_config)
        cfg, m = self.config, self.model
        N = self.n_envs
        self.n_rays = self.lidar_config.n_rays
        n_cp = m.n_contact_points

        # ---- static tables ----
        self.leg_pts = ti.Vector.field(2, float, shape=m.n_leg_points)  # (segment, distance)
        self.leg_pts_lower = ti.field(ti.i32, shape=m.n_leg_points)
        self.body_pts = ti.Vector.field(2, float, shape=m.n_body_points)
        self.ray_angles = ti.field(float, shape=self.n_rays)
        self.leg_pts.from_numpy(m.leg_points.astype(self.np_float))
        self.leg_pts_lower.from_numpy(m.lower_point_mask.astype(np.int32))
        self.body_pts.from_numpy(m.body_points.astype(self.np_float))
        self.ray_angles.from_numpy(self.lidar_config.angles_rad.astype(self.np_float))

        # ---- state (n_envs, ...) ----
        self.q = ti.field(float, shape=(N, N_Q))
        self.qd = ti.field(float, shape=(N, N_Q))
        self.anchor = ti.Vector.field(2, float, shape=(N, n_cp))
        self.in_contact = ti.field(ti.i32, shape=(N, n_cp))
        # segment contacts (ModelConfig.segment_contacts), one slot per leg link, 2 k + link:
        # in contact, the corner's index, the side it touched (+-1) and the stick anchor
        # (material coordinate along the link, m)
        self.seg_in = ti.field(ti.i32, shape=(N, 2 * N_LEGS))
        self.seg_corner = ti.field(ti.i32, shape=(N, 2 * N_LEGS))
        self.seg_side = ti.field(float, shape=(N, 2 * N_LEGS))
        self.seg_anchor = ti.field(float, shape=(N, 2 * N_LEGS))
        self.seg_force = ti.Vector.field(2, float, shape=(N, 2 * N_LEGS))
        # ---- control ----
        self.target = ti.field(float, shape=(N, N_JOINTS))
        self.body_force = ti.Vector.field(3, float, shape=N)  # Fx (N), Fy (N), torque (Nm)
        # ---- outputs of the last step() / tick() ----
        self.tau = ti.field(float, shape=(N, N_JOINTS))
        self.tau_abs_mean = ti.field(float, shape=(N, N_JOINTS))
        self.qdd_mean = ti.field(float, shape=(N, N_JOINTS))
        self.qdd_sq_mean = ti.field(float, shape=(N, N_JOINTS))
        self.contact_force = ti.Vector.field(2, float, shape=(N, n_cp))
        self.foot_contact = ti.field(ti.i32, shape=(N, N_LEGS))
        self.foot_contact_frac = ti.field(float, shape=(N, N_LEGS))  # fraction of the last call's substeps in contact
        self.body_contact = ti.field(ti.i32, shape=N)
        self.blowup = ti.field(ti.i32, shape=N)
        self.lidar_out = ti.field(float, shape=(N, self.n_rays))

        ns = terrain_samples if terrain_samples is not None else CourseConfig().n_samples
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
        return _checks.env_ids(env_ids, self.n_envs)

    def _rows(self, name, arr, n_rows, width) -> np.ndarray:
        return _checks.rows(name, arr, n_rows, width, self.np_float)

    def set_state(self, q, qd=None, env_ids=None) -> None:
        """Set ``q`` (n, 11) and ``qd`` (n, 11, zeros if None) of the envs ``env_ids`` (all if
        None).  Contact anchors, flags, outputs and the blow-up flag of those envs are cleared.
        Joint angles outside the joint limits (when enforced) raise ``ValueError``."""
        ids = self._ids(env_ids)
        q, qd = self._checked_state(len(ids), q, qd)
        if len(ids):
            self._set_state(ids, q, qd)

    def _checked_state(self, n, q, qd):
        """(q, qd) as (n, 11) arrays of the simulator's float type (qd zeros if None); a
        ``ValueError`` if a joint angle lies outside its limits (when enforced)."""
        q = self._rows("q", q, n, N_Q)
        qd = np.zeros_like(q) if qd is None else self._rows("qd", qd, n, N_Q)
        cfg = self.config
        if cfg.joint_limits:
            lo = np.array(cfg.joint_lower) - 1e-6
            hi = np.array(cfg.joint_upper) + 1e-6
            bad = (q[:, 3:] < lo) | (q[:, 3:] > hi)
            if bad.any():
                r, j = np.argwhere(bad)[0]
                raise ValueError(
                    f"q: joint {j} of row {r} is {q[r, 3 + j]:.4f} rad, outside its limits "
                    f"[{cfg.joint_lower[j]}, {cfg.joint_upper[j]}]"
                )
        return q, qd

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
        q, qd = self._checked_state(len(ids), q, qd)
        rows = np.empty((len(ids), _RESET_WIDTH), self.np_float)
        c = _RESET_COLUMNS
        rows[:, slice(*c["q"])] = q
        rows[:, slice(*c["qd"])] = qd
        rows[:, slice(*c["targets"])] = q[:, 3:] if targets is None else \
            self._rows("targets", targets, len(ids), N_JOINTS)
        rows[:, slice(*c["force"])] = 0.0 if body_force is None else self._rows("body_force", body_force, len(ids), 3)
        if len(ids):
            self._reset_rows(ids, rows)  # set_state's clearing and the controls, one launch

    def read_outputs(self) -> dict:
        """All per-env results of the last call in one launch (NumPy arrays): ``q``, ``qd``
        (n, 11), ``foot_contacts`` (n, 4) bool, ``body_contacts`` (n,) bool, ``blowup`` (n,) bool,
        ``mean_abs_torques``, ``joint_accelerations``, ``joint_acceleration_sq`` (n, 8),
        ``foot_contact_fraction`` (n, 4): the fraction of the call's substeps each lower leg touched.
        (The kernel fills one packed array, of which these are views: each ndarray argument of a
        launch costs about as much as the launch itself, docs/throughput.md.)"""
        packed = np.empty((self.n_envs, _OUT_WIDTH), self.np_float)
        self._read_outputs(packed)
        out = {k: packed[:, a:b] for k, (a, b) in _OUT_COLUMNS.items()}
        for k in ("body_contacts", "blowup"):
            out[k] = out[k][:, 0]
        for k in ("foot_contacts", "body_contacts", "blowup"):
            out[k] = out[k] != 0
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
            return self.terrain.write_from_pool(ids, source) if len(ids) else source.take(0)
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
        out = np.empty((len(ids), self.n_rays), self.np_float)
        if len(ids):
            self._lidar_ids(ids, out)
        return out

    def scan(self) -> None:
        """Cast the rays of every env into the device field, no copy back (for timing; see
        :meth:`lidar`)."""
        self._lidar()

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
    def segment_forces(self) -> np.ndarray:
        """(n_envs, 8, 2) world-frame forces (N) of the legs' segment contacts at the last
        substep, slot 2 k + link (link 0 upper, 1 lower leg of leg k)."""
        return self._read(self.seg_force, vec=True)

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
            self._clear_env(e)

    @ti.func
    def _clear_env(self, e):
        """Env e's contact state, outputs and blow-up flag cleared (a new state was set)."""
        for c in range(self.consts.n_contact_points):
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
        for c in range(2 * N_LEGS):
            self.seg_in[e, c] = 0
            self.seg_force[e, c] = ti.Vector([0.0, 0.0])
        self.body_contact[e] = 0
        self.blowup[e] = 0

    @ti.kernel
    def _reset_rows(self, ids: ti.types.ndarray(), rows: ti.types.ndarray()):
        """Env ids[r] from row r of ``rows`` (_RESET_COLUMNS: q, qd, targets, body force), its
        contact state cleared as by _set_state."""
        ti.loop_config(serialize=True)
        for r in range(ids.shape[0]):
            e = ids[r]
            for i in range(N_Q):
                self.q[e, i] = rows[r, _RESET_Q + i]
                self.qd[e, i] = rows[r, _RESET_QD + i]
            self._clear_env(e)
            for j in range(N_JOINTS):
                self.target[e, j] = rows[r, _RESET_T + j]
            self.body_force[e] = ti.Vector([rows[r, _RESET_F], rows[r, _RESET_F + 1], rows[r, _RESET_F + 2]])

    @ti.kernel
    def _read_outputs(self, out: ti.types.ndarray()):
        """Every output of env e into row e of ``out`` (n_envs, _OUT_WIDTH), columns _OUT_COLUMNS."""
        ti.loop_config(serialize=True)
        for e in range(self.n_envs):
            for i in ti.static(range(N_Q)):
                out[e, _OUT_Q + i] = self.q[e, i]
                out[e, _OUT_QD + i] = self.qd[e, i]
            for k in ti.static(range(N_LEGS)):
                out[e, _OUT_FEET + k] = ti.cast(self.foot_contact[e, k], float)
                out[e, _OUT_FEET_FRAC + k] = self.foot_contact_frac[e, k]
            for j in ti.static(range(N_JOINTS)):
                out[e, _OUT_TAU + j] = self.tau_abs_mean[e, j]
                out[e, _OUT_QDD + j] = self.qdd_mean[e, j]
                out[e, _OUT_QDD_SQ + j] = self.qdd_sq_mean[e, j]
            out[e, _OUT_BODY] = ti.cast(self.body_contact[e], float)
            out[e, _OUT_BLOWUP] = ti.cast(self.blowup[e], float)

    @ti.kernel
    def _sdf(self, ids: ti.types.ndarray(), p: ti.types.ndarray(), d: ti.types.ndarray(), n: ti.types.ndarray()):
        ti.loop_config(serialize=True)
        for r, k in ti.ndrange(p.shape[0], p.shape[1]):
            dd, nn = self.terrain.sdf(ids[r], ti.Vector([p[r, k, 0], p[r, k, 1]]))
            d[r, k] = dd
            n[r, k, 0] = nn[0]
            n[r, k, 1] = nn[1]

    # ==================================================================
    # The step kernel: contact bookkeeping around the stages of taichi_quad.dynamics
    # ==================================================================
    @ti.func
    def _release(self, flag: ti.template(), force: ti.template(), e, c):
        """Slot c of env e lets go: its flag and its stored force are cleared (point contacts:
        ``in_contact`` / ``contact_force``; segment contacts: ``seg_in`` / ``seg_force``)."""
        if flag[e, c]:
            flag[e, c] = 0
            force[e, c] = ti.Vector([0.0, 0.0])

    @ti.func
    def _no_contact(self, e, c):
        self._release(self.in_contact, self.contact_force, e, c)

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
                F, a, _sliding = dyn.contact_law(self.consts, p, v, d, n, self.anchor[e, c], self.in_contact[e, c], mu)
                self.anchor[e, c] = a
                self.in_contact[e, c] = 1
                self.contact_force[e, c] = F
            else:
                self._no_contact(e, c)
        return F, touching

    @ti.func
    def _forces(self, e, q, qd, tau, K, cs, c_lo, c_hi):
        """Generalised forces: Qb (3), Qj (8) in total, plus the external force (2) and torque
        about the body's centre of mass, lower-leg contact flags (4) and body contact.  Updates
        the contact anchors and flags of env e.  (The differentiable path sums the same terms
        in the same order from stored contact forces: ``DiffSimulator._k_forces``.)"""
        P = self.consts
        Qb, Fext, Text = dyn.base_forces(P, self.body_force[e], P.total_mass)
        Qj = ti.Vector.zero(float, N_JOINTS)
        feet = ti.Vector.zero(ti.i32, N_LEGS)
        hbound = self.terrain.height_bound(e, q[0])
        for k in ti.static(range(N_LEGS)):
            Qa = tau[2 * k]
            Qk = tau[2 * k + 1]
            for link in ti.static(range(2)):
                dQb, dT, dQa, dQk = dyn.link_force(P, k, link, K, qd)
                Qb += dQb
                Text += dT
                Qa += dQa
                Qk += dQk
            # contacts: knee, shin, foot (a loop, not unrolled: unrolling the leg and body points
            # over constants doubled the kernel's compile time for ~3 % of speed)
            for j in range(P.n_leg_points):
                r0, r1, r2, p, v = dyn.leg_contact_point(P, k, self.leg_pts[j], K, q, qd)
                F, touching = self._contact(e, k * P.n_leg_points + j, p, v, P.friction, hbound)
                if touching:
                    dQb, dT, dQa, dQk = dyn.contact_wrench(F, r0, r1, r2)
                    Qb += dQb
                    Fext += F
                    Text += dT
                    Qa += dQa
                    Qk += dQk
                    if self.leg_pts_lower[j]:
                        feet[k] = 1
            if ti.static(P.segment_contacts):
                for link in ti.static(range(2)):
                    F, r0, r1, r2, touching = self._segment_contact(e, k, link, K, q, qd, hbound, c_lo, c_hi)
                    if touching:
                        dQb, dT, dQa, dQk = dyn.contact_wrench(F, r0, r1, r2)
                        Qb += dQb
                        Fext += F
                        Text += dT
                        Qa += dQa
                        Qk += dQk
                        if link == 1:
                            feet[k] = 1
            Qj[2 * k] = Qa
            Qj[2 * k + 1] = Qk
        body = 0
        low = dyn.body_low(P, q, cs)
        if low >= hbound + BODY_SKIP_MARGIN:
            # every body point is above the terrain's bound (by more than any round-off between
            # this bound and a point's own y): they all let go, as _contact would find
            for j in range(P.n_body_points):
                self._no_contact(e, N_LEGS * P.n_leg_points + j)
        else:
            for j in range(P.n_body_points):
                r0, p, v = dyn.body_contact_point(self.body_pts[j], cs, q, qd)
                F, touching = self._contact(e, N_LEGS * P.n_leg_points + j, p, v, P.body_friction, hbound)
                if touching:
                    dQb, dT, _dQa, _dQk = dyn.contact_wrench(F, r0, r0, r0)
                    Qb += dQb
                    Fext += F
                    Text += dT
                    body = 1
        if ti.static(P.body_outline):
            if body == 0 and low < hbound:  # nested: Taichi's `and` does not short-circuit
                if self._outline_touches(e, q, cs, c_lo, c_hi):
                    body = 1
        return Qb, Qj, Fext, Text, feet, body

    @ti.func
    def _segment_contact(self, e, k: ti.template(), link: ti.template(), K, q, qd, hbound, c_lo, c_hi):
        """Leg k's link (0 upper, 1 lower) as a capsule against the terrain's corners: returns
        (force, r0, r1, r2 offsets of the touching point, touching).  A new contact takes the
        nearest corner within the radius and keeps it until it lets go."""
        P = self.consts
        slot = ti.static(2 * k + link)
        L = ti.static(P.upper_length if link == 0 else P.lower_length)
        rh, u1, u2 = dyn.leg_frame(k, K)
        X = ti.Vector([q[0], q[1]])
        a = X + rh
        u = u1
        if ti.static(link == 1):
            a = X + rh + P.upper_length * u1
            u = u2
        F = ti.Vector([0.0, 0.0])
        r0 = ti.Vector([0.0, 0.0])
        r1 = ti.Vector([0.0, 0.0])
        r2 = ti.Vector([0.0, 0.0])
        touching = 0
        low = ti.min(a[1], a[1] + L * u[1]) - P.segment_radius
        if low >= hbound:
            self._seg_release(e, slot)
        else:
            ci = -1
            side = 1.0
            if self.seg_in[e, slot]:
                ci = self.seg_corner[e, slot]
                side = self.seg_side[e, slot]
            else:
                best = P.segment_radius
                mid_x = a[0] + 0.5 * L * u[0]
                half_x = 0.5 * L * ti.abs(u[0]) + P.segment_radius
                for c in range(c_lo, c_hi):
                    w = self.terrain.corners[e, c]
                    if ti.abs(w[0] - mid_x) <= half_x:
                        s_c, off, cr = dyn.segment_corner(a, u, L, w)
                        dist = ti.sqrt(off[0] * off[0] + off[1] * off[1])
                        if dist < best:
                            best = dist
                            ci = c
                            side = ti.select(cr >= 0.0, 1.0, -1.0)
            if ci < 0:
                self._seg_release(e, slot)
            else:
                s_c, off, cr = dyn.segment_corner(a, u, L, self.terrain.corners[e, ci])
                d, n = dyn.segment_contact_geometry(P, u, s_c, off, cr, side, L)
                if d < 0.0:
                    lp = ti.Vector([ti.cast(link, float), s_c])
                    r0, r1, r2, p, v = dyn.leg_contact_point(P, k, lp, K, q, qd)
                    s_anchor = ti.select(self.seg_in[e, slot] != 0, self.seg_anchor[e, slot], s_c)
                    F, sa = dyn.segment_contact_law(P, u, v, d, n, s_c, s_anchor, P.friction)
                    touching = 1
                    self.seg_in[e, slot] = 1
                    self.seg_corner[e, slot] = ci
                    self.seg_side[e, slot] = side
                    self.seg_anchor[e, slot] = sa
                    self.seg_force[e, slot] = F
                else:
                    self._seg_release(e, slot)
        return F, r0, r1, r2, touching

    @ti.func
    def _corner_window(self, e, x, n_ticks):
        """[lo, hi): the indices of env e's corners (sorted by x) within the legs' reach of a
        body at x, widened by how far the body can travel in ``n_ticks`` PD ticks at 100 m/s."""
        P = self.consts
        # the legs reach further than the body's corners (the outline test scans this window too)
        reach = ti.static(max(abs(P.hips[0][0]) + P.upper_length + P.lower_length + P.segment_radius,
                              (P.body_half[0] ** 2 + P.body_half[1] ** 2) ** 0.5) + 0.5)
        span = reach + 100.0 * P.pd_dt * n_ticks
        n = self.terrain.n_corners[e]
        lo = n
        hi = 0
        for c in range(n):
            cx = self.terrain.corners[e, c][0]
            if cx >= x - span and lo == n:
                lo = c
            if cx <= x + span:
                hi = c + 1
        return lo, ti.max(hi, lo)

    @ti.func
    def _seg_release(self, e, slot):
        self._release(self.seg_in, self.seg_force, e, slot)

    @ti.func
    def _outline_touches(self, e, q, cs, c_lo, c_hi):
        """Whether a terrain vertex (a corner among ``[c_lo, c_hi)``, the call's window, or a
        heightfield sample) lies inside the body's rectangle: the body contact its contact
        points can miss.  The caller has checked that the body reaches below the terrain's height bound."""
        P = self.consts
        hx = ti.static(P.body_half[0])
        hy = ti.static(P.body_half[1])
        hit = 0
        X = ti.Vector([q[0], q[1]])
        reach = ti.abs(cs[0]) * hx + ti.abs(cs[1]) * hy
        for c in range(c_lo, c_hi):
            w = self.terrain.corners[e, c]
            if ti.abs(w[0] - X[0]) <= reach:
                if dyn.point_in_body(P, cs, X, w):
                    hit = 1
        x0 = self.terrain.x0[e]
        dx = self.terrain.dx[e]
        i0 = ti.max(ti.cast(ti.floor((X[0] - reach - x0) / dx), ti.i32), 0)
        i1 = ti.min(ti.cast(ti.ceil((X[0] + reach - x0) / dx), ti.i32), self.terrain.n_samples - 1)
        for i in range(i0, i1 + 1):
            w = ti.Vector([x0 + i * dx, self.terrain.h[e, i]])
            if dyn.point_in_body(P, cs, X, w):
                # a heightfield sample inside a gap is not solid
                d, _n = self.terrain.sdf(e, w)
                if d <= 1e-6:
                    hit = 1
        return hit

    @ti.func
    def _substep(self, e, q, qd, tau, K, cs, A, B, D, c_lo, c_hi):
        """One semi-implicit Euler substep.  K, cs, A, B, D are the kinematics and mass blocks
        at q; the same quantities at the new q are returned for the next substep."""
        P = self.consts
        Qb, Qj, Fext, Text, feet, body = self._forces(e, q, qd, tau, K, cs, c_lo, c_hi)
        vel, pb, Sinv, Dinv = dyn.free_velocity(P, qd, A, B, D, Qb, Qj)
        vel = self._limits(e, q, vel, B, Sinv, Dinv)
        q_new, qd_new, K1, cs1, A1, B1, D1 = dyn.project(P, q, qd, vel, pb, Fext, Text, P.total_mass, P.body_inertia)
        return q_new, qd_new, feet, body, K1, cs1, A1, B1, D1

    @ti.func
    def _limits(self, e, q, vel, B, Sinv, Dinv):
        """The joint-limit stage of a substep (env ``e``): the free velocity with the limits'
        impulses applied (:func:`dynamics.limit_velocity`); a subclass may replace it (the
        physics ablation bench does)."""
        return dyn.limit_velocity(self.consts, q, vel, B, Sinv, Dinv)

    @ti.kernel
    def _advance(self, n_ticks: ti.i32) -> ti.i32:
        """Advance all envs by n_ticks PD ticks; returns the number of new blow-ups."""
        P = self.consts
        n_bad = 0
        ti.loop_config(serialize=self.serial, block_dim=self.block_dim)
        for e in range(self.n_envs):
            if self.blowup[e] == 0:
                q = ti.Vector([self.q[e, i] for i in ti.static(range(N_Q))])
                qd = ti.Vector([self.qd[e, i] for i in ti.static(range(N_Q))])
                q0 = q
                qd0 = qd
                K, cs = dyn.kinematics(P, q)
                A, B, D = dyn.mass_blocks(P, K, P.total_mass, P.body_inertia)
                tau = ti.Vector.zero(float, N_JOINTS)
                tau_abs = ti.Vector.zero(float, N_JOINTS)
                qdd_sq = ti.Vector.zero(float, N_JOINTS)
                feet = ti.Vector.zero(ti.i32, N_LEGS)
                feet_sum = ti.Vector.zero(float, N_LEGS)
                body = 0
                bad = 0
                # the corners within the robot's reach for this call (it moves < 1 m per tick
                # at any speed the runaway check allows per call of a few ticks: margin below)
                c_lo, c_hi = self._corner_window(e, q[0], n_ticks)
                for _t in range(n_ticks):
                    if bad == 0:
                        for j in ti.static(range(N_JOINTS)):
                            tau[j] = dyn.pd_torque(P, j, self.target[e, j], q, qd, P.kp[j], P.kd[j])
                            tau_abs[j] += ti.abs(tau[j])
                        for _s in range(P.substeps):
                            q_new, qd_new, f, b, K1, cs1, A1, B1, D1 = self._substep(e, q, qd, tau, K, cs, A, B, D,
                                                                                     c_lo, c_hi)
                            for j in ti.static(range(N_JOINTS)):
                                a = (qd_new[3 + j] - qd[3 + j]) / P.dt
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
                T = n_ticks * P.pd_dt
                ns = n_ticks * P.substeps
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

    # ==================================================================
    # LiDAR kernels (the ray march is taichi_quad.lidar.cast)
    # ==================================================================
    @ti.kernel
    def _lidar(self):
        ti.loop_config(serialize=self.serial, block_dim=self.block_dim)
        for e, r in ti.ndrange(self.n_envs, self.n_rays):
            self.lidar_out[e, r] = lidar_mod.cast(self.lidar_consts, self.terrain, e, self.q[e, 0], self.q[e, 1],
                                                  self.q[e, 2], self.ray_angles[r])

    @ti.kernel
    def _lidar_ids(self, ids: ti.types.ndarray(), out: ti.types.ndarray()):
        """The scans of envs ids[i] into the field and into row i of ``out`` (one launch)."""
        ti.loop_config(serialize=True)
        for i in range(ids.shape[0]):
            for r in range(self.n_rays):
                e = ids[i]
                d = lidar_mod.cast(self.lidar_consts, self.terrain, e, self.q[e, 0], self.q[e, 1], self.q[e, 2],
                                   self.ray_angles[r])
                self.lidar_out[e, r] = d
                out[i, r] = d
