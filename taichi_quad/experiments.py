"""The named experiments of Table 1 (and ours): each is a set of ``rl/ppo.py`` flags.

``experiments/run.py`` runs them one after another (one seed each); ``experiments/sweep.py``
runs them x seeds as a Ray Tune sweep (``taichi_quad.sweep``).
"""
import shlex

STEPS = 6_000_000
# Every row trains from the 'tables' preset (taichi_quad.rl.config.PRESETS) unless it names
# another: the [256, 256] networks, 5 epochs, no checkpoint selection, training in the default
# 10 substeps and the paper's DRS at 4 m/s that every committed table was made with, so that
# they stay reproducible while the default command moves on (docs/decisions.md).
PRESET = "--preset tables"

# name: (paper's row, ppo.py flags, paper's rough success/fall, flat success/fall)
EXPERIMENTS = {
    "baseline": ("baseline, [2,0]", "--reward baseline", (0, 0), None),
    "exp1_static_vxvy2": ("1: static, [2,0]", "--reward static --target vxvy --reward-kw v_target=2", (70, 2), (65, 0)),
    "exp1_static_vxvy2_60s": ("1 with a 60 s time limit (1500 steps)",
                              "--reward static --target vxvy --reward-kw v_target=2 --env-kw max_episode_steps=1500",
                              (70, 2), (65, 0)),
    "exp2_static_vxvy5": ("2: static, [5,0]", "--reward static --target vxvy --reward-kw v_target=5", (0, 19), (0, 17)),
    "exp3_static_vxvy4": ("3: static, [4,0]", "--reward static --target vxvy", (85, 14), (94, 5)),
    "exp4_static_vx4": ("4: static, vx=4", "--reward static", (72, 25), (83, 17)),
    "exp5_drs": ("5: DRS, vx=4", "--reward drs", (91, 7), (92, 5)),
    "drs_table": ("DRS, App. B table's reading", "--reward drs-table", None, None),
    "blind_drs": ("DRS, blind (LiDAR zeroed)", "--reward drs --blind true", None, None),
    "exp5_paper_preset": ("5 with the paper's PPO preset", "--preset paper --reward drs --total-steps 250000", (91, 7),
                          (92, 5)),
    "drs_long": ("5: DRS, vx=4, 10 M steps (the shipped policy)", "--reward drs --total-steps 10000000", (91, 7),
                 (92, 5)),
    "paper_reward": ("5 with the literal reward (quadratic, acc x1)", "--reward drs --reward-kw velocity_shape=quadratic,acc_scale=1 --total-steps 2000000",
                     (91, 7), (92, 5)),
    "paper_gains": ("5 with the paper's gains (Kp 100, Kd 2/1)", "--reward drs --gains paper --total-steps 2000000", (91, 7),
                    (92, 5)),
    # the challenging course (TaichiQuadChallenging-v0): docs/challenging.md
    "hard_drs": ("DRS, vx=4, challenging course", "--reward drs --course challenging", None, None),
    "hard_blind_drs": ("DRS, blind, challenging course", "--reward drs --blind true --course challenging", None, None),
    "hard_drs_curriculum": ("DRS, challenging course, terrain curriculum",
                            "--reward drs --course challenging --curriculum true", None, None),
    "hard_blind_drs_curriculum": ("DRS, blind, challenging course, terrain curriculum",
                                  "--reward drs --blind true --course challenging --curriculum true", None, None),
    "hard_static_vx4": ("static, vx=4, challenging course", "--reward static --course challenging", None, None),
    "hard_static_vxvy4": ("static, [4,0], challenging course", "--reward static --target vxvy --course challenging",
                          None, None),
    "hard_baseline": ("baseline, challenging course", "--reward baseline --course challenging", None, None),
    "hard_blind_baseline": ("baseline, blind, challenging course", "--reward baseline --blind true --course challenging",
                            None, None),
    "hard_drs_v6": ("DRS, challenging course, target 6 m/s", "--reward drs --course challenging --reward-kw v_target=6",
                    None, None),
    # the paper's smoothness terms on the challenging course (docs/challenging.md, "Smoothness")
    "hard_drs_acc5": ("DRS, challenging, acceleration penalty x5 (acc_scale 0.01)",
                      "--reward drs --course challenging --reward-kw acc_scale=0.01", None, None),
    "hard_drs_substep": ("DRS, challenging, substep accelerations (impacts, limit stops)",
                         "--reward drs --course challenging --reward-kw qdd=substep", None, None),
    "hard_drs_torque3": ("DRS, challenging, torque penalty x3",
                         "--reward drs --course challenging --reward-kw torque_scale=3", None, None),
    # the vision benchmark (docs/challenging.md, "The vision course"): one reward, three
    # observations, the current trainer (the 'parallel' preset), on the vision course at d = 1
    "vision_seeing": ("progress reward, LiDAR, vision course",
                      "--preset parallel --reward baseline --course vision --total-steps 8000000", None, None),
    "vision_blind": ("progress reward, blind, vision course",
                     "--preset parallel --reward baseline --course vision --blind true --total-steps 8000000",
                     None, None),
    "vision_privileged": ("progress reward, privileged heights, vision course",
                          "--preset parallel --reward baseline --course vision --env-kw privileged=true "
                          "--total-steps 8000000", None, None),
    # the privileged heights where the LiDAR's rays meet level ground (0-19.6 m, dense near the
    # body) instead of every metre from 1 to 20 m: placement apart from exactness
    "vision_privileged_lidar": ("progress reward, privileged heights at the LiDAR's footprint, vision course",
                                "--preset parallel --reward baseline --course vision "
                                "--env-kw privileged=true,privileged_points=lidar --total-steps 8000000", None, None),
    # the terrain as exact numbers (the next 4 obstacles' kind, edges and height, and the ground
    # under the body) instead of heights at points: what a body-frame LiDAR sees continuously,
    # without quantising an edge to the spacing of the points
    "vision_privileged_obstacles": ("progress reward, privileged obstacle list, vision course",
                                    "--preset parallel --reward baseline --course vision "
                                    "--env-kw privileged=true,privileged_points=obstacles --total-steps 8000000",
                                    None, None),
    "vision_noisy": ("progress reward, LiDAR with 1 % noise and 5 % dropout, vision course",
                     "--preset parallel --reward baseline --course vision --env-kw lidar_noise=0.01,lidar_dropout=0.05 "
                     "--total-steps 8000000", None, None),
    # the same with the terrain curriculum over d (levels 0 .. 1: promoted on success,
    # demoted on failure); from scratch at d = 1 the seeing arm crossed 0-2 % of its training
    # courses after 1.7 M steps, where on the challenging course the same reward crossed 40 %
    "vision_seeing_curriculum": ("progress reward, LiDAR, vision course, terrain curriculum",
                                 "--preset parallel --reward baseline --course vision --curriculum true "
                                 "--total-steps 8000000", None, None),
    "vision_blind_curriculum": ("progress reward, blind, vision course, terrain curriculum",
                                "--preset parallel --reward baseline --course vision --blind true --curriculum true "
                                "--total-steps 8000000", None, None),
    "vision_privileged_curriculum": ("progress reward, privileged heights, vision course, terrain curriculum",
                                     "--preset parallel --reward baseline --course vision --env-kw privileged=true "
                                     "--curriculum true --total-steps 8000000", None, None),
    "vision_noisy_curriculum": ("progress reward, LiDAR with 1 % noise and 5 % dropout, vision course, terrain curriculum",
                                "--preset parallel --reward baseline --course vision --env-kw lidar_noise=0.01,"
                                "lidar_dropout=0.05 --curriculum true --total-steps 8000000", None, None),
}

# the gait map (docs/gait.md): the energy reward (after Fu et al. 2021) at each target speed and
# two energy weights (the default per W, and 3x), the current trainer, the default course
GAIT_SPEEDS = (1, 2, 3, 4, 6, 8, 10)  # m/s
GAIT_WEIGHTS = {"w1": 0.0008, "w3": 0.0024}  # reward per W of mechanical power
for _v in GAIT_SPEEDS:
    for _k, _w in GAIT_WEIGHTS.items():
        EXPERIMENTS[f"gait_v{_v}_{_k}"] = (f"energy reward, {_v} m/s, {_w:g} per W",
                                          f"--preset parallel --reward energy --reward-kw v_target={_v},energy_weight={_w:g} "
                                          "--total-steps 6000000", None, None)
# the gait map's reference: DRS at 4 m/s (the shipped policy's reward) with the gait map's trainer
EXPERIMENTS["gait_drs_v4"] = ("DRS, 4 m/s, the gait map's trainer", "--preset parallel --reward drs --total-steps 6000000",
                              None, None)


def flags(name: str, seed=None, total_steps=None) -> list:
    """The ``rl/ppo.py`` arguments of experiment ``name`` (its own ``--total-steps`` unless
    ``total_steps`` overrides it; ``--seed`` if given)."""
    if name not in EXPERIMENTS:
        raise ValueError(f"unknown experiment {name!r}; known: {', '.join(EXPERIMENTS)}")
    args = shlex.split(EXPERIMENTS[name][1])
    if total_steps is not None and "--total-steps" in args:
        i = args.index("--total-steps")
        del args[i:i + 2]
    if "--total-steps" not in args:
        args += ["--total-steps", str(STEPS if total_steps is None else int(total_steps))]
    if "--preset" not in args:
        args += shlex.split(PRESET)
    if seed is not None:
        args += ["--seed", str(int(seed))]
    return args
