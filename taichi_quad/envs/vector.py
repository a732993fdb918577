"""The natively batched Gymnasium vector env over the Taichi simulator.

``QuadVecEnv`` follows Gymnasium 1.x's VectorEnv contract in each of its three autoreset modes,
chosen with ``autoreset_mode=`` (an ``AutoresetMode`` or its name; the instance's
``metadata["autoreset_mode"]`` says which):

* ``NEXT_STEP`` (the default, Gymnasium's own for vector envs, the one all of its vector
  wrappers accept): the step that ends an episode returns its true last observation; the next
  ``step`` resets that env instead of stepping it (its action is ignored) and returns the new
  episode's first observation with reward 0 and terminated = truncated = False.
* ``SAME_STEP`` (what our PPO uses: no wasted step): a finished env is reset inside the same
  ``step``; the returned observation is the new episode's first one, the true last one is in
  ``infos["final_obs"]`` with the mask ``infos["_final_obs"]``, and ``infos["final_info"]``
  holds the final step's info (plus ``episode_return`` and ``episode_length``).
* ``DISABLED``: nothing resets by itself; ``reset(options={"reset_mask": mask})`` resets the
  envs of a boolean (num_envs,) mask, and stepping a finished env without that is an error.

Every info value is an array of shape (num_envs, ...) with a boolean ``"_key"`` mask; in
``NEXT_STEP`` and ``DISABLED`` the step that ends an episode also reports ``episode_return``
and ``episode_length`` for the envs it ended.

**Observation** (44,) float32, layout in :mod:`taichi_quad.envs.layout`: body pitch, pitch
rate, vx, vy; angle and velocity of each joint (hip0, knee0, ..., knee3); the 4 lower-leg
contact flags; 20 LiDAR distances / range.  Never NaN or inf.

**Action** (8,) in [-1, 1] (clipped): joint position targets mapped affinely onto the joint
limits, target = lower + (a + 1) / 2 (upper - lower).  One env step = 4 PD ticks of 10 ms
(25 Hz policy).

**Reward**: named terms (``info["reward_<term>"]``), see :mod:`taichi_quad.envs.rewards`.

**Episode end**: *terminated* when the body touches the terrain (a fall, reward P_fall) or the
body's centre passes the course's end line (success); *truncated* at ``max_episode_steps``
(a robot stuck but standing is a failure, not a fall) or when the simulator blew up in that env
(flagged ``info["blowup"]``, counted in ``env.blowup_count``; the other envs go on).

**Start**: the default stance at x = ``start_x`` on the flat start pad of a fresh random course,
with a random horizontal force U(-init_force, init_force) N on the body during the first step.

Post-physics order per step (legged_gym): termination, reward, reset of finished envs,
observation.
"""
import dataclasses
from typing import Optional

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from ..config import DEFAULT_STANCE, N_JOINTS, N_LEGS, N_Q
from ..courses import CoursePool
from ..terrain import Terrain, TerrainBatch, next_obstacles, surface_heights
from .config import EnvConfig, with_overrides
from .layout import (OBS_DIM, OBS_LAYOUT, PRIVILEGED_AHEAD, PRIVILEGED_OBSTACLES, PRIVILEGED_UNDER, action_to_targets,
                     obs_index, privileged_footprint, targets_to_action)
from .prior import pattern_stance, pattern_targets, prior_pattern
from .render import Renderer
from .rewards import reward_terms, total

_PITCH, _PITCH_RATE, _VX, _VY = (obs_index(k) for k in ("pitch", "pitch_rate", "vx", "vy"))
_JOINTS = OBS_LAYOUT["joints"]
_TERRAIN_FIELDS = tuple(f.name for f in dataclasses.fields(TerrainBatch))


def ensure_taichi(arch: Optional[str] = None):
    """Initialise Taichi (``tq.init``) unless the program already did; ``arch`` defaults to cpu."""
    from taichi.lang import impl

    from ..runtime import init

    if impl.get_runtime().prog is None:
        init(arch or "cpu")


def _check_actions(actions, n) -> np.ndarray:
    a = np.asarray(actions)
    if a.dtype == object or not np.issubdtype(a.dtype, np.floating):
        raise ValueError(f"actions: expected a floating-point array, got dtype {a.dtype}")
    if a.shape != (n, N_JOINTS):
        raise ValueError(f"actions: expected shape ({n}, {N_JOINTS}), got {a.shape}")
    if not np.all(np.isfinite(a)):
        bad = np.argwhere(~np.isfinite(a))[0]
        raise ValueError(f"actions: non-finite value {a[tuple(bad)]} at env {bad[0]}, joint {bad[1]}")
    return np.clip(a.astype(np.float64), -1.0, 1.0)


def _autoreset_mode(mode, autoreset: bool) -> AutoresetMode:
    if mode is None:
        return AutoresetMode.NEXT_STEP if autoreset else AutoresetMode.DISABLED
    if isinstance(mode, AutoresetMode):
        return mode
    if isinstance(mode, str):
        key = mode.strip().upper().replace("-", "_")
        if key in AutoresetMode.__members__:
            return AutoresetMode[key]
        for m in AutoresetMode:
            if m.value == mode:
                return m
    raise ValueError(f"autoreset_mode: expected one of {[m.name for m in AutoresetMode]} (an AutoresetMode or its "
                     f"name), got {mode!r}")


def start_conditions(config: EnvConfig, seed: int, n: int):
    """(courses, pushes): the :class:`TerrainBatch` of ``n`` courses and the (n,) first-step
    pushes (N) that ``reset(seed=seed)`` installs in a :class:`QuadVecEnv` of ``n`` envs with
    ``config`` (the same random draws in the same order; no env is built).  Give them to
    another env's ``reset(options={"courses": ..., "pushes": ...})`` to replay those starts
    there, e.g. two configs' starts side by side in one batch.  ``tests/test_env.py`` checks
    them against an env's reset."""
    from gymnasium.utils import seeding

    if config.curriculum:
        raise ValueError("start_conditions: the curriculum draws each env's course at its level; use curriculum=False")
    rng, _ = seeding.np_random(seed)  # what VectorEnv.reset(seed=...) seeds np_random with
    courses = CoursePool(rng, config.course, size=config.pool_size).take(n)  # QuadVecEnv._make_pools + _take_courses
    return courses, rng.uniform(-config.init_force, config.init_force, n)  # then _reset_idx's pushes


class QuadVecEnv(VectorEnv):
    """``num_envs`` quadrupeds in one object (see the module docstring for the contract)."""

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": ["rgb_array", "human"], "render_fps": 25}

    def __init__(self, num_envs: int = 16, rough: Optional[bool] = None, reward=None, target: Optional[str] = None,
                 config: Optional[EnvConfig] = None, render_mode: Optional[str] = None, render_env: int = 0,
                 render_size=(600, 400), arch: Optional[str] = None, blind: Optional[bool] = None,
                 max_episode_steps: Optional[int] = None, autoreset: bool = True, autoreset_mode=None, course=None):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs: must be an integer >= 1, got {num_envs!r}")
        cfg = config if config is not None else EnvConfig()
        self.config = cfg = with_overrides(cfg, rough, reward, target, blind, max_episode_steps, course)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode: expected one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        ensure_taichi(arch)
        from ..sim import Simulator

        self.num_envs = int(num_envs)
        self.render_mode = render_mode
        self.render_env = int(render_env)
        if not 0 <= self.render_env < self.num_envs:
            raise ValueError(f"render_env: must be in [0, {self.num_envs})")
        # ``autoreset=False`` (older spelling) means DISABLED; an explicit autoreset_mode wins
        self.autoreset_mode = _autoreset_mode(autoreset_mode, autoreset)
        self.metadata = dict(type(self).metadata, autoreset_mode=self.autoreset_mode)
        self.autoreset = self.autoreset_mode != AutoresetMode.DISABLED
        self._pending = np.zeros(num_envs, bool)  # NEXT_STEP: reset at the next step; DISABLED: ended
        self.sim = Simulator(self.num_envs, cfg.model, lidar=cfg.lidar, terrain_samples=cfg.course.n_samples,
                             max_boxes=max(1, cfg.course.n_obstacles), max_gaps=max(1, cfg.course.n_obstacles))
        lo = np.full(OBS_DIM, -np.inf, np.float32)
        hi = np.full(OBS_DIM, np.inf, np.float32)
        lo[OBS_LAYOUT["contacts"]] = 0.0
        hi[OBS_LAYOUT["contacts"]] = 1.0
        lo[OBS_LAYOUT["lidar"]] = 0.0
        hi[OBS_LAYOUT["lidar"]] = 1.0
        self.single_observation_space = gym.spaces.Box(lo, hi, dtype=np.float32)
        self.single_action_space = gym.spaces.Box(-1.0, 1.0, (N_JOINTS,), dtype=np.float32)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.joint_lo = np.array(cfg.model.joint_lower)
        self.joint_hi = np.array(cfg.model.joint_upper)
        self.stance = self.sim.model.stance_q(*DEFAULT_STANCE, height_above=0.01, x=cfg.start_x)
        # where a privileged observation samples the terrain, m ahead of the front face
        # (None for "obstacles", which samples no heights ahead)
        self.privileged_ahead = {
            "uniform": lambda: PRIVILEGED_AHEAD,
            "lidar": lambda: privileged_footprint(cfg.lidar, float(self.stance[1]) + cfg.lidar.origin[1]),
            "obstacles": lambda: None}[cfg.privileged_points]()
        self.blowup_count = 0
        self._renderer = Renderer(*render_size) if render_mode is not None else None
        self._render_size = tuple(render_size)
        self._window = None  # human mode: opened at the first frame it shows (render)
        self._ready = False
        n = self.num_envs
        self._t = np.zeros(n, np.int64)
        self._ret = np.zeros(n)
        self._q = np.zeros((n, N_Q))
        self._qd = np.zeros((n, N_Q))
        self._push = np.zeros(n, bool)
        # the gait prior's stance at the last step, and which legs touched down in the stance
        # window now open (RewardConfig.touchdown_weight)
        self._prior_prev = np.zeros((n, N_LEGS), bool)
        self._touched = np.zeros((n, N_LEGS), bool)
        self._terrain = None
        self._pool = None
        self._level_pools = None
        self._level = np.zeros(n, np.int64)  # curriculum level per env (config.curriculum)
        self._last_lidar = np.zeros((n, cfg.lidar.n_rays), np.float32)
        self._feet = np.zeros((n, N_LEGS), bool)
        self._obs = np.zeros((n, OBS_DIM), np.float32)

    # ------------------------------------------------------------------
    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Reset every env onto a fresh course, or with ``options={"reset_mask": mask}`` (a
        boolean (num_envs,) array) only the masked envs, the others left as they are.

        ``options["courses"]`` (a :class:`TerrainBatch`, one row per env reset) puts those envs
        on these courses instead of fresh random ones, and ``options["pushes"]`` ((n,) N) gives
        their horizontal pushes during the first step instead of random ones; the random draws
        they replace are not made.  With :func:`start_conditions` this replays what a reset
        with a seed gives another env (``rl/evaluate.py`` runs rough and flat courses in one
        batch this way).  Later autoresets draw fresh courses as usual."""
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        courses = options.pop("courses", None)
        pushes = options.pop("pushes", None)
        if options:
            raise ValueError(f"reset: unknown options {sorted(options)} (known: reset_mask, courses, pushes)")
        if mask is not None:
            mask = np.asarray(mask)
            if mask.dtype != np.bool_ or mask.shape != (self.num_envs,):
                raise ValueError(f"reset_mask: expected a bool array of shape ({self.num_envs},), "
                                 f"got {mask.dtype} {mask.shape}")
            if not self._ready:
                raise RuntimeError("reset_mask: call reset() without a mask first")
        # checked before anything changes: a bad option leaves the env as it was
        courses, pushes = self._check_start(courses, pushes, self.num_envs if mask is None else int(mask.sum()))
        super().reset(seed=seed)
        if seed is not None or self._pool is None:
            self._make_pools()
            self._level[:] = 0
        ids = np.arange(self.num_envs) if mask is None else np.nonzero(mask)[0]
        self._pending[ids] = False
        self._ready = True
        obs = self._reset_and_observe(None if mask is None else ids, courses, pushes).copy()
        m = np.ones(self.num_envs, bool) if mask is None else mask.copy()
        info = {"x": self._q[:, 0].copy(), "_x": m}
        if self.render_mode == "human":
            self.render()
        return obs, info

    def _check_start(self, courses, pushes, n):
        """reset()'s ``courses`` and ``pushes`` options, checked for ``n`` envs (None: drawn)."""
        if courses is not None:
            if not isinstance(courses, TerrainBatch):
                raise ValueError(f"reset: options['courses'] must be a TerrainBatch, got {type(courses).__name__}")
            if courses.n != n:
                raise ValueError(f"reset: options['courses'] has {courses.n} courses for {n} envs to reset")
            courses = self._fit(courses)  # padded to the simulator's capacities (raises beyond them)
        if pushes is not None:
            pushes = np.asarray(pushes, dtype=np.float64)
            if pushes.shape != (n,) or not np.all(np.isfinite(pushes)):
                raise ValueError(f"reset: options['pushes'] must be {n} finite forces (N), got shape {pushes.shape}")
        return courses, pushes

    def _reset_and_observe(self, ids, courses=None, pushes=None):
        """Reset envs ``ids`` (all if None) onto fresh courses (or ``courses``, with ``pushes``)
        and observe them anew."""
        if ids is None:
            self._reset_idx(np.arange(self.num_envs), courses, pushes)
            return self._observe(self.sim.lidar())
        self._reset_idx(ids, courses, pushes)
        return self._observe(self.sim.lidar(env_ids=ids), rows=ids)

    def _make_pools(self):
        cfg = self.config
        self._pool = CoursePool(self.np_random, cfg.course, size=cfg.pool_size)
        L = cfg.curriculum_levels
        self._level_pools = [CoursePool(self.np_random, cfg.course, size=max(16, cfg.pool_size // 4), level=l / (L - 1))
                             for l in range(L)] if cfg.curriculum else None

    def _take_courses(self, ids):
        """Install fresh courses (from the pool of each env's curriculum level) in the envs
        ``ids`` and return them as a batch in the order of ``ids``."""
        if self._level_pools is None:
            return self.sim.random_courses(self._pool, env_ids=ids)
        lv = self._level[ids]
        parts, order = [], []
        for l in np.unique(lv):
            sel = np.nonzero(lv == l)[0]
            parts.append(self.sim.random_courses(self._level_pools[l], env_ids=ids[sel]))
            order.append(sel)
        batch = parts[0] if len(parts) == 1 else TerrainBatch.concat(parts)
        inv = np.empty(len(ids), np.int64)
        inv[np.concatenate(order)] = np.arange(len(ids))
        return batch.rows(inv)

    def _update_levels(self, done, success, fell):
        """The curriculum's level moves of the envs that ended this step."""
        L = self.config.curriculum_levels
        x_half = self.config.start_x + 0.5 * (self._terrain.end_x - self.config.start_x)
        up = done & success
        down = done & (fell | (~success & (self._q[:, 0] < x_half)))
        top = up & (self._level >= L - 1)
        self._level = np.clip(self._level + up - down, 0, L - 1)
        if top.any():
            self._level[top] = self.np_random.integers(0, L, int(top.sum()))

    def curriculum_levels(self) -> np.ndarray:
        """(num_envs,) the curriculum difficulty in [0, 1] each env's next course is drawn at
        (all 1.0 with the curriculum off)."""
        if not self.config.curriculum:
            return np.ones(self.num_envs)
        return self._level / (self.config.curriculum_levels - 1)

    @property
    def needs_reset(self) -> np.ndarray:
        """(num_envs,) bool, a copy: the envs whose episode ended and that wait for a reset
        (DISABLED: ``reset(options={"reset_mask": ...})`` must come before they step again;
        NEXT_STEP: the next ``step`` resets them).  All False in SAME_STEP mode."""
        return self._pending.copy()

    def _reset_idx(self, ids, courses=None, pushes=None):
        if len(ids) == 0:
            return
        if courses is None:
            batch = self._take_courses(ids)
        else:
            batch = courses
            self.sim.set_terrain(batch, ids)
        if self._terrain is None:
            self._terrain = TerrainBatch.stack([batch[0]] * self.num_envs, n_samples=batch.heights.shape[1],
                                               max_boxes=batch.boxes.shape[1], max_gaps=batch.gaps.shape[1])
        for f in _TERRAIN_FIELDS:
            getattr(self._terrain, f)[ids] = getattr(batch, f)
        force = np.zeros((len(ids), 3))
        force[:, 0] = (self.np_random.uniform(-self.config.init_force, self.config.init_force, len(ids))
                       if pushes is None else pushes)
        stance = np.tile(self.stance, (len(ids), 1))
        self.sim.reset_envs(ids, stance, targets=stance[:, 3:], body_force=force)
        self._q[ids] = self.stance
        self._qd[ids] = 0.0
        self._feet[ids] = False  # set_state clears the contact flags
        self._push[ids] = True
        self._t[ids] = 0
        self._ret[ids] = 0.0
        self._prior_prev[ids] = False
        self._touched[ids] = False

    def _fit(self, batch: TerrainBatch) -> TerrainBatch:
        """``batch`` padded to this env's terrain capacities (the simulator's)."""
        t = self.sim.terrain
        if batch.heights.shape[1] == t.n_samples and batch.boxes.shape[1] == t.max_boxes and \
                batch.gaps.shape[1] == t.max_gaps:
            return batch
        return TerrainBatch.stack([batch[i] for i in range(batch.n)], n_samples=t.n_samples, max_boxes=t.max_boxes,
                                  max_gaps=t.max_gaps)

    def _observe(self, lidar, rows=slice(None)) -> np.ndarray:
        """Fill the observation rows ``rows`` of ``self._obs`` from the cached state."""
        q, qd, obs = self._q[rows], self._qd[rows], self._obs
        obs[rows, _PITCH] = q[:, 2]
        obs[rows, _PITCH_RATE] = qd[:, 2]
        obs[rows, _VX] = qd[:, 0]
        obs[rows, _VY] = qd[:, 1]
        obs[rows, _JOINTS.start:_JOINTS.stop:2] = q[:, 3:]  # angle, velocity interleaved per joint
        obs[rows, _JOINTS.start + 1:_JOINTS.stop:2] = qd[:, 3:]
        obs[rows, OBS_LAYOUT["contacts"]] = self._feet[rows]
        if self.config.privileged:
            obs[rows, OBS_LAYOUT["lidar"]] = self.privileged_scan(rows)
        elif self.config.lidar_noise or self.config.lidar_dropout:
            obs[rows, OBS_LAYOUT["lidar"]] = self._noisy(lidar)
        else:
            obs[rows, OBS_LAYOUT["lidar"]] = 0.0 if self.config.blind else lidar
        self._last_lidar[rows] = lidar
        np.clip(obs[rows], -self.config.obs_clip, self.config.obs_clip, out=obs[rows])
        if not np.all(np.isfinite(obs[rows])):  # cannot happen: blow-ups are reset before this
            raise RuntimeError("non-finite observation")
        return obs

    def _noisy(self, lidar) -> np.ndarray:
        """The LiDAR reading with the config's noise and dropout (EnvConfig.lidar_noise,
        lidar_dropout), clipped to [0, 1]; draws from the env's RNG."""
        cfg, rng = self.config, self.np_random
        out = np.asarray(lidar, np.float64)
        if cfg.lidar_noise:
            out = out + rng.normal(0.0, cfg.lidar_noise, out.shape)
        if cfg.lidar_dropout:
            out = np.where(rng.random(out.shape) < cfg.lidar_dropout, 1.0, out)
        return np.clip(out, 0.0, 1.0)

    def privileged_scan(self, rows=slice(None)) -> np.ndarray:
        """(m, 20) in [0, 1]: the height of the terrain's surface below the LiDAR's origin height
        at the points ``privileged_ahead`` ahead of the body's front face (``EnvConfig.
        privileged_points``), level in the world frame, divided by the LiDAR's range (what
        ``EnvConfig.privileged`` observes); with ``privileged_points="obstacles"``, the
        next obstacles instead (``privileged_obstacles``)."""
        ids = np.arange(self.num_envs)[rows]
        q = self._q[ids]
        lc = self.config.lidar
        if self.privileged_ahead is None:
            return self.privileged_obstacles(q, ids)
        x = q[:, :1] + lc.origin[0] + self.privileged_ahead[None, :]
        y = surface_heights(self._terrain, x, ids)
        return np.clip((q[:, 1:2] - y) / lc.max_range, 0.0, 1.0).astype(np.float32)

    def privileged_obstacles(self, q, ids) -> np.ndarray:
        """(m, 20) in [0, 1], the terrain as exact numbers (``EnvConfig(privileged_points=
        "obstacles")``) for the envs ``ids`` in the states ``q`` (m, 11): for each of the next
        ``PRIVILEGED_OBSTACLES`` obstacles that end ahead of the body's hind face, 1 for a stump
        (0 for a gap), its near and far edge ahead of the hind face, and the base's height above
        its top (a gap: above the ground it lands on); then the base's height above the surface
        at ``PRIVILEGED_UNDER`` of the body's half length. Lengths are divided by the LiDAR's
        range and clipped to [0, 1]; a slot with no obstacle reads 0, 1, 1, 1."""
        lc, half = self.config.lidar, 0.5 * self.config.model.body_length
        hind = q[:, 0] - half
        stump, x0, x1, top = next_obstacles(self._terrain, hind, PRIVILEGED_OBSTACLES, ids)
        scale = lambda d: np.clip(np.nan_to_num(d, posinf=lc.max_range) / lc.max_range, 0.0, 1.0)  # noqa: E731
        per = np.stack([stump.astype(np.float64), scale(x0 - hind[:, None]), scale(x1 - hind[:, None]),
                        scale(q[:, 1:2] - top)], axis=2)  # (m, k, 4)
        per[~np.isfinite(x0)] = (0.0, 1.0, 1.0, 1.0)
        under = surface_heights(self._terrain, q[:, :1] + half * PRIVILEGED_UNDER[None, :], ids)
        return np.concatenate([per.reshape(len(ids), -1), scale(q[:, 1:2] - under)], axis=1).astype(np.float32)

    def step(self, actions):
        if not self._ready:
            raise RuntimeError("call reset() before step()")
        a = _check_actions(actions, self.num_envs)
        n = self.num_envs
        mode = self.autoreset_mode
        if mode == AutoresetMode.DISABLED and self._pending.any():
            e = np.nonzero(self._pending)[0]
            raise RuntimeError(f"env(s) {e.tolist()} ended and autoreset is DISABLED: reset them first with "
                               f"reset(options={{'reset_mask': mask}})")
        pending = self._pending.copy() if mode == AutoresetMode.NEXT_STEP else np.zeros(n, bool)
        x0 = self._q[:, 0].copy()
        y0 = self._q[:, 1].copy()
        pitch0 = self._q[:, 2].copy()
        joints0 = self._q[:, 3:].copy()
        self.last_targets = self.policy_targets(a)  # rad (n, 8), what this step's PD ticks track
        self.sim.set_targets(self.last_targets)
        self.sim.step()
        pushed = np.nonzero(self._push)[0]
        if len(pushed):
            self.sim.set_body_force(np.zeros((len(pushed), 3)), env_ids=pushed)
            self._push[:] = False
        out = self.sim.read_outputs()
        self.last_outputs = out  # the simulator's outputs of this step, before any autoreset (for analysis)
        self._q, self._qd = out["q"].astype(np.float64), out["qd"].astype(np.float64)
        self._feet = out["foot_contacts"]
        self._t += 1
        # ---- termination ----
        # NEXT_STEP: ``pending`` envs are reset by this step; what their physics did is ignored
        blow = out["blowup"] & ~pending
        fell = out["body_contacts"] & ~blow & ~pending
        end_x = self._terrain.end_x
        success = (self._q[:, 0] > end_x) & ~fell & ~blow & ~pending
        terminated = fell | success
        truncated = ((self._t >= self.config.max_episode_steps) & ~terminated & ~pending) | blow
        # ---- reward ----
        dt = self.sim.config.step_dt
        rc = self.config.reward
        qdd_sq = out["joint_accelerations"].astype(np.float64) ** 2 if rc.qdd == "step" \
            else out["joint_acceleration_sq"].astype(np.float64)
        tau_abs = out["mean_abs_torques"].astype(np.float64)
        contacts = self._feet
        # mechanical power (W): per joint the step's mean |tau| x |delta q| / step time, summed
        power = np.sum(tau_abs * np.abs(self._q[:, 3:] - joints0), axis=1) / dt
        # the gait prior's stance now, for the phase and touchdown terms (computed once for both)
        stance = self.prior_stance() if rc.phase_weight > 0 or rc.touchdown_weight > 0 else None
        terms = reward_terms(rc, vx=(self._q[:, 0] - x0) / dt, vy=(self._q[:, 1] - y0) / dt, dx=self._q[:, 0] - x0,
                             pitch=self._q[:, 2], pitch_prev=pitch0, tau_abs=tau_abs,
                             tau_max=np.array(self.sim.config.torque_limit), qdd_sq=qdd_sq, contacts=contacts,
                             fell=fell, success=success, power=power,
                             stance=stance if rc.phase_weight > 0 else None,
                             missed=self._skipped_stances(stance, contacts) if rc.touchdown_weight > 0 else None)
        for k in terms:
            terms[k] = np.where(blow | pending, 0.0, terms[k])
        reward = total(terms)
        self._ret += reward
        ones = np.ones(n, bool)
        info = {
            "success": success, "fell": fell, "blowup": blow, "x": self._q[:, 0].copy(),
            "progress": self._q[:, 0] - self.config.start_x, "episode_step": self._t.copy(),
            "torque": tau_abs, "power": power,
        }
        for k, v in terms.items():
            info[f"reward_{k}"] = v
        if self.config.curriculum:
            ended = (terminated | truncated) & ~pending
            if ended.any():
                self._update_levels(ended, success, fell)
            info["curriculum_level"] = self.curriculum_levels()
        stepped = ~pending
        for k in list(info):
            info[f"_{k}"] = stepped.copy() if pending.any() else ones
        done = terminated | truncated
        obs = self._observe(self.sim.lidar())
        if blow.any():
            self.blowup_count += int(blow.sum())
        if mode != AutoresetMode.SAME_STEP and done.any():
            info["episode_return"] = np.where(done, self._ret, 0.0)
            info["episode_length"] = np.where(done, self._t, 0)
            info["_episode_return"] = done.copy()
            info["_episode_length"] = done.copy()
        if pending.any():
            ids = np.nonzero(pending)[0]
            obs = self._reset_and_observe(ids)
            info["x"][ids] = self._q[ids, 0]
            info["_x"][:] = True
        if mode != AutoresetMode.SAME_STEP:
            self._pending = done.copy()
        if done.any() and mode == AutoresetMode.SAME_STEP:
            ids = np.nonzero(done)[0]
            info["final_obs"] = obs.copy()
            info["_final_obs"] = done.copy()
            final = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in info.items()
                     if not k.startswith("_") and k != "final_obs"}
            final["episode_return"] = self._ret.copy()
            final["episode_length"] = self._t.copy()
            for k in list(final):
                final[f"_{k}"] = done.copy()
            info["final_info"] = final
            info["_final_info"] = done.copy()
            obs = self._reset_and_observe(ids)  # reset finished envs, then observe them anew
        if self.render_mode == "human":
            self.render()
        return obs.copy(), reward.astype(np.float64), terminated, truncated, info

    # ------------------------------------------------------------------
    def get_state_dict(self) -> dict:
        """Everything needed to continue exactly where this env is (for checkpoints)."""
        sim = self.sim
        fields = ("q", "qd", "anchor", "in_contact", "target", "body_force", "blowup", "foot_contact", "seg_in",
                  "seg_corner", "seg_side", "seg_anchor")
        pool = self._pool
        return dict(
            sim={f: sim.read_block(f) for f in fields},
            terrain={f: getattr(self._terrain, f).copy() for f in _TERRAIN_FIELDS},
            t=self._t.copy(), ret=self._ret.copy(), q=self._q.copy(), qd=self._qd.copy(), feet=self._feet.copy(),
            obs=self._obs.copy(), push=self._push.copy(), last_lidar=self._last_lidar.copy(),
            prior_prev=self._prior_prev.copy(), touched=self._touched.copy(),
            rng=self.np_random.bit_generator.state, blowup_count=self.blowup_count,
            pool_batch=None if pool._batch is None else {f: getattr(pool._batch, f).copy() for f in _TERRAIN_FIELDS},
            pool_next=pool._next, pending=self._pending.copy(), level=self._level.copy(),
            level_pools=None if self._level_pools is None else [
                (None if p._batch is None else {f: getattr(p._batch, f).copy() for f in _TERRAIN_FIELDS}, p._next)
                for p in self._level_pools],
        )

    def set_state_dict(self, d: dict) -> None:
        """Restore :meth:`get_state_dict` (same num_envs and config)."""
        if d["t"].shape[0] != self.num_envs:
            raise ValueError(f"state dict is for {d['t'].shape[0]} envs, this env has {self.num_envs}")
        if not self._ready:
            self.reset()
        self._terrain = TerrainBatch(**{f: v.copy() for f, v in d["terrain"].items()})
        self.sim.set_terrain(self._terrain)
        for f, v in d["sim"].items():
            self.sim.write_block(f, v)
        self._t, self._ret, self._q, self._qd = d["t"].copy(), d["ret"].copy(), d["q"].copy(), d["qd"].copy()
        self._feet, self._obs, self._push = d["feet"].copy(), d["obs"].copy(), d["push"].copy()
        self._last_lidar = d["last_lidar"].copy()
        if "touched" in d:  # a state saved before the touchdown record: its windows start afresh
            self._prior_prev, self._touched = d["prior_prev"].copy(), d["touched"].copy()
        self.np_random.bit_generator.state = d["rng"]
        self.blowup_count = d["blowup_count"]
        self._make_pools()
        pools = [(self._pool, (d["pool_batch"], d["pool_next"]))]
        if self._level_pools is not None and d.get("level_pools") is not None:
            pools += list(zip(self._level_pools, d["level_pools"]))
        for pool, (b, nxt) in pools:
            if b is not None:
                pool._batch = TerrainBatch(**{f: v.copy() for f, v in b.items()})
            pool._next = nxt
        self._level = d.get("level", np.zeros(self.num_envs, np.int64)).copy()
        self._pending = d.get("pending", np.zeros(self.num_envs, bool)).copy()

    # ------------------------------------------------------------------ public read API
    def state(self) -> dict:
        """A snapshot (NumPy copies) of every env as the last step left it, after any
        autoreset: ``q``, ``qd`` (n, 11), ``foot_contacts`` (n, 4) bool (what the observation
        holds), ``lidar`` (n, 20) (the readings, also in a blind env), ``episode_step`` (n,)."""
        return dict(q=self._q.copy(), qd=self._qd.copy(), foot_contacts=self._feet.copy(),
                    lidar=self._last_lidar.copy(), episode_step=self._t.copy())

    def action_to_targets(self, actions) -> np.ndarray:
        """Joint position targets (rad) for actions in [-1, 1] (..., 8) (the env's mapping)."""
        return action_to_targets(actions, self.joint_lo, self.joint_hi)

    def policy_targets(self, actions) -> np.ndarray:
        """The joint targets (n, 8, rad) the next step sets for ``actions`` (n, 8): the actions
        mapped onto the joint limits; with a gait prior (``EnvConfig.gait_prior``), the
        pattern's targets at each env's episode time plus the actions as a residual of
        ``prior_residual`` times their half range, clipped to the joint limits."""
        cfg = self.config
        if not cfg.gait_prior:
            return self.action_to_targets(actions)
        n = len(actions)
        base = pattern_targets(*self._prior_cycle(n), np.full(n, cfg.prior_hip_amp), np.full(n, cfg.prior_knee_amp))
        half = 0.5 * (self.joint_hi - self.joint_lo)
        return np.clip(base + cfg.prior_residual * half * np.asarray(actions, np.float64), self.joint_lo, self.joint_hi)

    def prior_stance(self) -> np.ndarray:
        """The legs (n, 4, bool) the gait prior has in stance at each env's current episode time
        (the end of the step just taken; what ``RewardConfig.phase_weight`` compares the foot
        contacts with)."""
        if not self.config.gait_prior:
            raise ValueError("prior_stance: this env has no gait prior (EnvConfig.gait_prior)")
        return pattern_stance(*self._prior_cycle(self.num_envs))

    def _skipped_stances(self, stance, contacts) -> np.ndarray:
        """The legs (n, 4) whose prior stance window ended at the step just taken with no foot
        contact in any of its steps (the step that closes it included), given the prior's
        ``stance`` now (:meth:`prior_stance`); advances the record of the open windows."""
        self._touched |= (stance | self._prior_prev) & np.asarray(contacts, bool)
        ended = self._prior_prev & ~stance
        missed = ended & ~self._touched
        self._touched &= ~ended
        self._prior_prev = stance
        return missed

    def _prior_cycle(self, n):
        """(time, touchdown phases, frequency, duty) of the gait prior's cycle for ``n`` envs at
        their episode times: the arguments ``pattern_targets`` and ``pattern_stance`` share."""
        cfg = self.config
        phases, own_duty = prior_pattern(cfg.gait_prior)
        return self._t * cfg.model.step_dt, phases, np.full(n, cfg.prior_freq), np.full(n, cfg.prior_duty or own_duty)

    def targets_to_action(self, targets) -> np.ndarray:
        """The actions (..., 8) whose targets are ``targets`` (rad); inverse of :meth:`action_to_targets`."""
        return targets_to_action(targets, self.joint_lo, self.joint_hi)

    @property
    def stance_action(self) -> np.ndarray:
        """The action (8,) that holds the default stance the envs start in."""
        return self.targets_to_action(self.stance[3:])

    def course(self, i: int) -> Terrain:
        """The course env ``i`` is on now (a copy)."""
        if self._terrain is None:
            raise RuntimeError("call reset() first: the envs have no courses yet")
        return self._terrain[int(i)]

    def courses(self) -> TerrainBatch:
        """The courses of all envs (copies), one row per env."""
        if self._terrain is None:
            raise RuntimeError("call reset() first: the envs have no courses yet")
        return TerrainBatch(**{f: getattr(self._terrain, f).copy() for f in _TERRAIN_FIELDS})

    def set_course(self, terrain: Terrain, env_ids=None) -> None:
        """Put envs ``env_ids`` (all if None) on ``terrain`` now, robots where they are; their
        next reset draws a fresh random course as usual."""
        if self._terrain is None:
            raise RuntimeError("call reset() first")
        ids = np.arange(self.num_envs) if env_ids is None else np.asarray(env_ids, dtype=np.int64).reshape(-1)
        b = self._terrain
        batch = TerrainBatch.stack([terrain] * len(ids), n_samples=b.heights.shape[1], max_boxes=b.boxes.shape[1],
                                   max_gaps=b.gaps.shape[1])
        self.sim.set_terrain(batch, ids)
        for f in _TERRAIN_FIELDS:
            getattr(b, f)[ids] = getattr(batch, f)

    def frame(self, i: Optional[int] = None) -> np.ndarray:
        """The frame (H, W, 3) uint8 of env ``i`` (default ``render_env``) as the last reset or
        step left it, whatever the render mode (the renderer is made at the first call when the
        env was built without one)."""
        if self._terrain is None:
            raise RuntimeError("call reset() first: the envs have no courses to draw yet")
        e = self.render_env if i is None else int(i)
        if not 0 <= e < self.num_envs:
            raise ValueError(f"i: must be in [0, {self.num_envs}), got {i}")
        if self._renderer is None:
            self._renderer = Renderer(*self._render_size)
        return self._renderer.render(self._terrain[e], self.sim.model, self._q[e], self._last_lidar[e],
                                     self.config.lidar)

    def render(self):
        """Gymnasium 1.x's vector contract.  ``rgb_array``: a tuple of ``num_envs`` frames
        (H, W, 3) uint8, env 0 first (:meth:`frame` draws one env only); ``human``: show env
        ``render_env`` in the window (called by every step and reset), return None.  The window
        opens at the first frame it shows; without a display it draws off-screen and warns once
        (:mod:`taichi_quad.envs.viewer`).  None before the first reset, or with no render mode."""
        if self.render_mode is None or self._terrain is None:
            return None
        if self.render_mode == "rgb_array":
            return tuple(self.frame(e) for e in range(self.num_envs))
        self._show(self.frame())
        return None

    def _show(self, frame: np.ndarray) -> None:
        """Human mode: ``frame`` of env ``render_env`` into the window (opened now if not yet)."""
        if self._window is None:
            from .viewer import Window

            self._window = Window(*self._render_size, title=f"taichi_quad: env {self.render_env}",
                                  fps=self.metadata["render_fps"], headless="offscreen")
        if not self._window.closed:
            e = self.render_env
            self._window.events()
            self._window.show(frame, [f"env {e}  step {int(self._t[e])}  x {self._q[e, 0]:.1f} m"])

    def close(self, **kwargs):
        """Close the window, if one opened (safe to call again, without a window, and on an env
        whose constructor failed)."""
        self._ready = False
        if getattr(self, "_window", None) is not None:
            self._window.close()
            self._window = None


def deprecated_vec_env(deprecated_id: str, new_id: str, **kwargs) -> QuadVecEnv:
    """The vector entry point of a deprecated id: its new id's vector env, with a warning."""
    from .single import deprecation

    deprecation(deprecated_id, new_id)
    return QuadVecEnv(**kwargs)
