"""What an env is built from (:class:`EnvConfig`), and building one from command-line style
overrides (:meth:`EnvConfig.from_overrides`), the allowed keys taken from the dataclasses'
own fields."""
import dataclasses
from dataclasses import dataclass, field, fields, replace
from typing import Optional

import numpy as np

from ..config import LidarConfig, ModelConfig
from ..courses import CourseConfig, course_config
from .layout import OBS_LAYOUT
from .prior import prior_pattern
from .rewards import RewardConfig, make_reward

GAINS = ("default", "paper")  # ModelConfig() (Kp 400, Kd 8/4) or ModelConfig.paper() (Kp 100, Kd 2/1)


@dataclass
class EnvConfig:
    """Everything an env is built from; ``model``, ``lidar``, ``course`` and ``reward`` are the
    simulator's, the course generator's and the reward's own configs."""

    model: ModelConfig = field(default_factory=ModelConfig)
    lidar: LidarConfig = field(default_factory=LidarConfig)
    course: CourseConfig = field(default_factory=CourseConfig)
    reward: RewardConfig = field(default_factory=RewardConfig)
    max_episode_steps: int = 750  # 30 s at 25 Hz (the course needs ~23 s at 4 m/s)
    start_x: float = 6.0  # m, body centre at reset
    init_force: float = 50.0  # N, bound of the random horizontal push in the first step
    blind: bool = False  # zero the LiDAR part of the observation
    # the LiDAR part of the observation holds the terrain's height instead, sampled at fixed
    # points ahead (PRIVILEGED_AHEAD): an upper bound on what sight can give (an "oracle")
    privileged: bool = False
    # where the privileged observation samples the height: "uniform", 1, 2, .. 20 m ahead of the
    # body's front face (PRIVILEGED_AHEAD); "lidar", where the LiDAR's rays meet level ground
    # from the start stance (privileged_footprint): as dense near the body as the LiDAR;
    # "obstacles", no points but the terrain as exact numbers: the next 4 obstacles' kind, edges
    # and height, and the ground under the body (QuadVecEnv.privileged_obstacles)
    privileged_points: str = "uniform"
    # a LiDAR with realistic errors (both 0: the exact reading): each ray's normalised distance
    # gets Gaussian noise of this standard deviation (1.0 = the full range), and each ray drops
    # out (reads 1.0, "nothing hit") with this probability, drawn per step from the env's RNG
    lidar_noise: float = 0.0
    lidar_dropout: float = 0.0
    pool_size: int = 256  # courses generated per batch for resets
    obs_clip: float = 1.0e4  # |obs| bound (a last guard; blow-ups are reset before this)
    # terrain curriculum (legged_gym style): each env has a difficulty level 0 .. levels - 1 and
    # its courses are drawn at level / (levels - 1) (CourseConfig.ranges_at); a crossing raises
    # the env's level, a fall or a timeout short of half the course lowers it, and an env that
    # crosses at the top level goes to a random level.  Off: courses at the config's own ranges.
    curriculum: bool = False
    curriculum_levels: int = 10
    # a gait prior (envs/prior.py; "" = none, the paper's mapping): the joint targets are a
    # footfall pattern's open-loop targets at the episode's time (a key of analysis.gait.PATTERNS,
    # e.g. "trot" or "transverse_gallop") plus the action as a residual, prior_residual of the
    # action's own half range (the policy sees the cycle only through its joints)
    gait_prior: str = ""
    prior_freq: float = 3.0  # Hz, stride frequency
    prior_duty: float = 0.0  # stance fraction in (0, 1); 0: the pattern's own
    prior_hip_amp: float = 0.6  # rad, hip sweep about the stance angle
    prior_knee_amp: float = 0.9  # rad, knee lift in swing
    prior_residual: float = 0.3  # the residual's range, a fraction of the actions' half range

    def __post_init__(self):
        if not isinstance(self.max_episode_steps, int) or self.max_episode_steps < 1:
            raise ValueError(f"max_episode_steps: must be an integer >= 1, got {self.max_episode_steps!r}")
        if self.lidar.n_rays != OBS_LAYOUT["lidar"].stop - OBS_LAYOUT["lidar"].start:
            raise ValueError("lidar.n_rays: the 44-D observation layout has 20 rays")
        if not (self.init_force >= 0 and np.isfinite(self.init_force)):
            raise ValueError("init_force: must be a finite number >= 0")
        if not (np.isfinite(self.lidar_noise) and self.lidar_noise >= 0):
            raise ValueError(f"lidar_noise: must be a finite number >= 0, got {self.lidar_noise!r}")
        if not (np.isfinite(self.lidar_dropout) and 0 <= self.lidar_dropout < 1):
            raise ValueError(f"lidar_dropout: must be in [0, 1), got {self.lidar_dropout!r}")
        if (self.lidar_noise or self.lidar_dropout) and (self.blind or self.privileged):
            raise ValueError("lidar_noise / lidar_dropout: apply to the LiDAR reading, not to a blind or privileged one")
        if self.privileged_points not in ("uniform", "lidar", "obstacles"):
            raise ValueError(f"privileged_points: 'uniform', 'lidar' or 'obstacles', got {self.privileged_points!r}")
        if self.blind and self.privileged:
            raise ValueError("blind and privileged: the observation's terrain part is either zeroed or privileged")
        if not isinstance(self.curriculum_levels, int) or self.curriculum_levels < 2:
            raise ValueError(f"curriculum_levels: must be an integer >= 2, got {self.curriculum_levels!r}")
        if self.gait_prior:
            prior_pattern(self.gait_prior)  # raises on an unknown name
            if not (np.isfinite(self.prior_freq) and self.prior_freq > 0):
                raise ValueError(f"prior_freq: must be a finite number > 0 (Hz), got {self.prior_freq!r}")
            for name in ("prior_hip_amp", "prior_knee_amp", "prior_residual"):
                v = getattr(self, name)
                if not (np.isfinite(v) and v >= 0):
                    raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
            if not (np.isfinite(self.prior_duty) and 0 <= self.prior_duty < 1):
                raise ValueError(f"prior_duty: must be in [0, 1) (0: the pattern's own), got {self.prior_duty!r}")
        elif self.reward.phase_weight > 0:
            raise ValueError("reward phase_weight: rewards agreement with a gait prior's stance phase; set gait_prior too")
        elif self.reward.touchdown_weight > 0:
            raise ValueError("reward touchdown_weight: charges the gait prior's skipped stances; set gait_prior too")

    @classmethod
    def from_overrides(cls, reward: str = "drs", target: str = "vx", blind: bool = False, gains: str = "default",
                       reward_kw: str = "", env_kw: str = "", course: str = "default") -> "EnvConfig":
        """The config the training and evaluation command lines describe.

        ``reward``: a reward preset name (:func:`make_reward`); ``target``: "vx" or "vxvy";
        ``gains``: "default" or "paper"; ``reward_kw``: "key=value,..." overrides of
        :class:`RewardConfig` fields; ``env_kw``: "key=value,..." overrides of this class's
        scalar fields (``max_episode_steps``, ``init_force``, ...) and, with a dotted key, of
        the nested configs' scalar fields (``course.gap_depth=6``, ``model.friction=1.5``,
        ``lidar.max_range=25``); ``course``: a course preset name (:data:`~taichi_quad.courses.COURSES`),
        which the ``course.*`` keys then modify.  An unknown key or value raises ``ValueError``
        naming it."""
        if gains not in GAINS:
            raise ValueError(f"gains: expected one of {GAINS}, got {gains!r}")
        rkw = parse_kv(reward_kw, _scalar_fields(RewardConfig) - {"mode"}, "reward_kw")
        rkw.setdefault("target", target)
        ekw = parse_kv(env_kw, _override_keys(), "env_kw")
        nested = {name: {} for name in _NESTED}
        top = {}
        for k, v in ekw.items():
            if "." in k:
                part, key = k.split(".", 1)
                nested[part][key] = v
            else:
                top[k] = v
        model = ModelConfig.paper(**nested["model"]) if gains == "paper" else ModelConfig(**nested["model"])
        return cls(model=model, lidar=LidarConfig(**nested["lidar"]),
                   course=course_config(course, **nested["course"]),
                   reward=make_reward(reward, **rkw), blind=bool(blind), **top)

    def replace(self, **changes) -> "EnvConfig":
        return dataclasses.replace(self, **changes)


_NESTED = {"model": ModelConfig, "lidar": LidarConfig, "course": CourseConfig}


def _scalar_fields(cls) -> set:
    """Names of the fields of dataclass ``cls`` that hold a number, a bool, a string or None."""
    out = set()
    inst = cls()
    for f in fields(cls):
        v = getattr(inst, f.name)
        if v is None or isinstance(v, (bool, int, float, str)):
            out.add(f.name)
    return out


def _override_keys() -> set:
    keys = _scalar_fields(EnvConfig) - {"blind"}  # blind has its own option
    for name, cls in _NESTED.items():
        keys |= {f"{name}.{k}" for k in _scalar_fields(cls)}
    return keys


def parse_kv(text: str, allowed, what: str) -> dict:
    """ "a=1,b=none,c=huber" -> {"a": 1, "b": None, "c": "huber"}; keys must be in ``allowed``."""
    out = {}
    for item in filter(None, (t.strip() for t in text.split(","))):
        if "=" not in item:
            raise ValueError(f"{what}: expected key=value, got {item!r}")
        k, v = (t.strip() for t in item.split("=", 1))
        if k not in allowed:
            raise ValueError(f"{what}: unknown key {k!r}; known: {', '.join(sorted(allowed))}")
        if v.lower() == "none":
            out[k] = None
        elif v.lower() in ("true", "false"):
            out[k] = v.lower() == "true"
        else:
            try:
                out[k] = int(v) if v.lstrip("+-").isdigit() else float(v)
            except ValueError:
                out[k] = v
    return out


def with_overrides(cfg: EnvConfig, rough: Optional[bool] = None, reward=None, target: Optional[str] = None,
                   blind: Optional[bool] = None, max_episode_steps: Optional[int] = None, course=None) -> EnvConfig:
    """``cfg`` with the env constructor's keyword overrides applied (None: keep).  ``course``:
    a preset name or a CourseConfig (replaces the config's course; ``rough`` then applies)."""
    overrides = {}
    crs = cfg.course if course is None else course_config(course)
    if rough is not None:
        crs = replace(crs, rough=bool(rough))
    if crs is not cfg.course:
        overrides["course"] = crs
    rew = cfg.reward if reward is None else make_reward(reward)  # a name, or a RewardConfig
    if target is not None:
        rew = replace(rew, target=target)
    overrides["reward"] = rew
    if blind is not None:
        overrides["blind"] = bool(blind)
    if max_episode_steps is not None:
        overrides["max_episode_steps"] = int(max_episode_steps)
    return replace(cfg, **overrides)
