"""What the robot learned: gait diagram, joint trajectories, velocity, filmstrips, torque and
joint acceleration (the paper's Figs. 7, 9, 10), from saved rollouts.

    python analysis/plot_gaits.py                        # shipped DRS policy vs shipped static policy
    python analysis/plot_gaits.py --policy runs/x/checkpoints/last.pt --compare random --seed 3
    python analysis/plot_gaits.py --rollout a.npz --compare-rollout b.npz   # plot saved rollouts only

Writes to ``--out`` (default ``figures/``), 150 dpi PNG:

1. ``gait.png``: stance (foot on the ground) bars per leg over the episode and over a 3 s
   window, with the gait named from the footfall phases (gallop, bound, trot, pace, pronk, walk);
2. ``joints.png``: the 25 Hz joint position commands and the actual angles of all 8 joints,
   policy beside the comparison policy (the paper's Fig. 10);
3. ``velocity.png``: vx and vy over the episode, the 4 m/s target, obstacles marked;
4. ``filmstrip_gap.png``, ``filmstrip_stump.png``: overlaid snapshots crossing the first gap and
   the first stump, with the LiDAR rays (the paper's Fig. 7);
5. ``torque_acc.png``: mean |torque| and RMS joint acceleration per joint in stance vs swing, for
   both policies (what DRS shapes).

The gait analysis itself (stride statistics, gait names, stance/swing statistics) is
``taichi_quad.analysis.gait``.  Rollouts are collected with ``taichi_quad.analysis.rollout.collect`` and cached as
``<out>/rollouts/<policy>_seed<seed>.npz``; they are reused unless ``--recollect``.
"""
import argparse
from pathlib import Path

import numpy as np

from taichi_quad.analysis import rollout as ro
from taichi_quad.config import JOINT_NAMES, N_JOINTS, N_LEGS
from taichi_quad.analysis.gait import (classify_gait, gait_stats, obstacle_spans, stance_intervals,
                                       stance_swing_stats, steady_window, step_contacts, time_spans)

DPI = 150
FOOTER = []  # the command, commit, machine and date main() stamps on every figure
JOINTS = [name.replace("hip", "hip ").replace("knee", "knee ") for name in JOINT_NAMES]
LEG_COLORS = ("tab:blue", "tab:cyan", "tab:red", "tab:orange")


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(plt, fig, path):
    """Write ``fig`` with the footer line that names its command, commit and machine."""
    if FOOTER:
        fig.text(0.005, 0.002, FOOTER[0], fontsize=5.5, color="0.4", va="bottom")
    fig.savefig(path, dpi=DPI)
    plt.close(fig)


def _label(d):
    name = Path(d["policy"]).stem if d["policy"] not in ro.BUILTIN else d["policy"]
    return f"{name} ({d['outcome']})"


def _shade_obstacles(ax, d, text=True):
    for kind, a, b in obstacle_spans(d):
        sp = time_spans(d, a, b)
        if sp is None:
            continue
        ax.axvspan(*sp, color="tab:blue" if kind == "gap" else "saddlebrown", alpha=0.12, lw=0)
        if text:
            ax.text(0.5 * (sp[0] + sp[1]), 1.0, kind, transform=ax.get_xaxis_transform(), ha="center", va="bottom",
                    fontsize=7, color="0.3")


# ----------------------------------------------------------------------
# figures
# ----------------------------------------------------------------------
def fig_gait(d, path):
    plt = _plt()
    t = d["t"][1:] - d["step_dt"]  # step i covers [t_i, t_i + dt]
    c = step_contacts(d)
    w0, w1 = steady_window(d, 5.0)
    sel = t >= 1.5  # the gait is measured over the episode after the start push settles
    duty = d["contact_frac"][sel].mean(0) if "contact_frac" in d else None
    stats = gait_stats(c[sel], d["step_dt"], duty)
    name = classify_gait(stats)
    fig, axes = plt.subplots(2, 1, figsize=(11, 5.5), gridspec_kw=dict(height_ratios=[1, 1]))
    for ax, (a, b) in zip(axes, [(t[0], t[-1]), (w0, w1)]):
        for k in range(N_LEGS):
            iv = [(s, e - s) for s, e in stance_intervals(c[:, k], t) if e > a and s < b]
            ax.broken_barh(iv, (3 - k - 0.4, 0.8), color=LEG_COLORS[k])
        ax.set_yticks(range(N_LEGS))
        ax.set_yticklabels([f"leg {k}: {ro.LEG_NAMES[k]}" for k in range(N_LEGS)][::-1])
        ax.set_xlim(a, b)
        ax.set_xlabel("time (s)")
        ax.grid(axis="x", alpha=0.3)
    _shade_obstacles(axes[0], d)
    axes[0].axvspan(w0, w1, fill=False, ec="k", ls="--", lw=0.8)
    axes[0].set_title(f"Stance (lower leg touched the ground during the 40 ms step) per leg, whole episode: {_label(d)}",
                      fontsize=10, pad=14)
    per = stats["period"]
    ph = ", ".join(f"{p:.2f}" for p in stats["phase"][1:])
    duty = ", ".join(f"{x:.2f}" for x in stats["duty"])
    axes[1].set_title(f"Zoom on {w1 - w0:.1f} s (dashed box above). Gait from t > 1.5 s: {name};\nstride "
                      f"{1 / per if np.isfinite(per) else float('nan'):.2f} Hz (CV {stats['stride_cv']:.2f}), duty {duty}; "
                      f"touchdown phase vs leg 0: {ph}", fontsize=9)
    fig.tight_layout()
    _save(plt, fig, path)
    return name, stats


def fig_joints(runs, path, window=4.0):
    plt = _plt()
    fig, axes = plt.subplots(8, len(runs), figsize=(6 * len(runs), 14), sharex="col", squeeze=False)
    for col, d in enumerate(runs):
        t = d["t"]
        w0, _ = steady_window(d, window)
        sel = (t >= w0) & (t <= w0 + window)
        sel_u = sel[1:]  # commands: one per step, applied over (t[i], t[i+1])
        for j in range(N_JOINTS):
            ax = axes[j, col]
            ax.step(t[1:][sel_u], d["target"][sel_u, j], where="pre", color="0.45", lw=1.2, label="command (25 Hz)")
            ax.plot(t[sel], d["q"][sel, 3 + j], color=LEG_COLORS[j // 2], lw=1.6, label="actual")
            ax.set_ylabel(f"{JOINTS[j]}\n(rad)", fontsize=8)
            ax.grid(alpha=0.3)
            if j == 0:
                ax.set_title(_label(d))
                ax.legend(fontsize=7, loc="upper right")
        axes[-1, col].set_xlabel("time (s)")
    fig.suptitle(f"Joint position commands and actual angles over {window:.0f} s (on plain ground where the course allows)")
    fig.tight_layout(rect=(0, 0, 1, 0.985))
    _save(plt, fig, path)


def fig_velocity(runs, path, v_target=4.0):
    plt = _plt()
    fig, axes = plt.subplots(2, 1, figsize=(11, 6), sharex=True)
    dt = runs[0]["step_dt"]
    for i, d in enumerate(runs):
        v = np.diff(d["q"][:, :2], axis=0) / dt  # mean velocity over each 40 ms step
        for ax, k, name in zip(axes, (0, 1), ("vx", "vy")):
            ax.plot(d["t"][1:], v[:, k], lw=1.3 if i == 0 else 0.9, alpha=1.0 if i == 0 else 0.7,
                    label=_label(d), color="tab:blue" if i == 0 else "tab:gray")
    axes[0].axhline(v_target, color="tab:green", ls="--", lw=1, label=f"target {v_target:g} m/s")
    axes[1].axhline(0, color="k", lw=0.5)
    _shade_obstacles(axes[0], runs[0])
    _shade_obstacles(axes[1], runs[0], text=False)
    axes[0].set_ylabel("vx (m/s)")
    axes[1].set_ylabel("vy (m/s)")
    axes[1].set_xlabel("time (s)")
    axes[0].legend(fontsize=8, loc="lower right")
    axes[0].set_title("Body velocity (mean over each 40 ms step); shaded: body over a gap (blue) or stump (brown), "
                      f"for {_label(runs[0])}", fontsize=9, pad=14)
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    _save(plt, fig, path)


def fig_filmstrip(d, kind, path, n_snap=8):
    """Overlaid snapshots while the body crosses the widest gap / tallest stump it got past (else
    the first one of ``kind``); False if the course has none or the body never came near it."""
    import taichi_quad as tq
    from taichi_quad.draw import draw_scene

    plt = _plt()
    x = d["q"][:, 0]
    if kind == "gap":  # the widest gap (the tallest stump) that the body got past, else the first one
        obs = [(g[1] - g[0], g[0], g[1]) for g in d["terrain_gaps"]]
    else:
        obs = [(bx[3] - float(np.interp(bx[0], d["terrain_x0"] + d["terrain_dx"] * np.arange(len(d["terrain_heights"])),
                                           d["terrain_heights"])), bx[0], bx[1]) for bx in d["terrain_boxes"]]
    if not obs:
        return False
    passed = [o for o in obs if x.max() > o[2]]
    size, a, b = max(passed) if passed else min(obs, key=lambda o: o[1])
    idx = np.nonzero((x > a - 7) & (x < b + 5))[0]
    if len(idx) < 2:
        return False
    pick = np.unique(np.linspace(idx[0], idx[-1], n_snap).round().astype(int))
    model = tq.Model.from_config(tq.ModelConfig())
    terrain = ro.terrain_of(d)
    lidar_cfg = tq.LidarConfig()
    # the LiDAR fan is drawn for the last snapshot before the body centre reaches the obstacle
    before = [i for i in pick if x[i] < a]
    ray_at = before[-1] if before else pick[0]
    fig, ax = plt.subplots(figsize=(11, 4.6))
    cmap = plt.get_cmap("viridis")
    x_range = (a - 16, b + 20)
    for n, i in enumerate(pick):
        frac = n / max(1, len(pick) - 1)
        draw_scene(ax, terrain, model, q=d["q"][i], lidar=d["lidar"][i] if i == ray_at else None,
                   lidar_config=lidar_cfg, x_range=x_range, robot_color=cmap(0.1 + 0.8 * frac),
                   alpha=0.35 + 0.65 * frac, draw_terrain=(n == 0))
        ax.text(d["q"][i, 0], d["q"][i, 1] + 2.0 + 1.2 * (n % 2), f"{d['t'][i]:.2f} s", ha="center", fontsize=7,
                color=cmap(0.1 + 0.8 * frac))
    ys = d["q"][pick, 1]
    ax.set_ylim(min(-9, ys.min() - 8), ys.max() + 5)
    ax.set_xlim(*x_range)
    what = f"{size:.1f} m wide" if kind == "gap" else f"{size:.1f} m high, {b - a:.1f} m wide"
    ax.set_title(f"Crossing a {kind} ({what}): {_label(d)}; snapshots every "
                 f"{np.median(np.diff(pick)) * d['step_dt']:.2f} s; LiDAR rays at {d['t'][ray_at]:.2f} s (red: hit)",
                 fontsize=9)
    fig.tight_layout()
    _save(plt, fig, path)
    return True


def fig_torque_acc(runs, path):
    plt = _plt()
    fig, axes = plt.subplots(2, len(runs), figsize=(6 * len(runs), 7), squeeze=False, sharey="row")
    x = np.arange(N_JOINTS)
    for col, d in enumerate(runs):
        s = stance_swing_stats(d)
        for row, (key, unit) in enumerate((("torque", "mean |torque| (Nm)"), ("joint_acc", "RMS joint acc. (rad/s²)"))):
            ax = axes[row, col]
            st, sw = s[key]
            ax.bar(x - 0.2, st, 0.4, label="stance (leg's foot on ground)", color="tab:brown")
            ax.bar(x + 0.2, sw, 0.4, label="swing", color="tab:cyan")
            ax.set_xticks(x)
            ax.set_xticklabels(JOINTS, rotation=30, fontsize=8)
            ax.set_ylabel(unit)
            ax.grid(axis="y", alpha=0.3)
            if row == 0:
                ax.set_title(_label(d))
                ax.legend(fontsize=8)
    fig.suptitle("Torque and joint acceleration by phase of the leg (whole episode)")
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    _save(plt, fig, path)


def get_rollout(policy, seed, rough, out_dir: Path, recollect=False, max_steps=0, course="", tag=None):
    """One episode of ``policy`` (cached under ``out_dir/rollouts``); ``course``: a preset's
    name or a CourseConfig, ``tag`` its name in the cache file (default: ``course``)."""
    name = policy if policy in ro.BUILTIN else Path(policy).stem
    tag = course if tag is None else tag
    path = out_dir / "rollouts" / f"{name}_seed{seed}{'' if rough else '_flat'}{'_' + tag if tag else ''}.npz"
    if path.exists() and not recollect:
        return ro.load(path)
    res = ro.collect(policy, seed, rough, max_steps=max_steps, course=course)
    ro.save(res, path)
    return ro.load(path)


def make_all(d, others, out: Path):
    out.mkdir(parents=True, exist_ok=True)
    runs = [d] + others
    written = []
    name, stats = fig_gait(d, out / "gait.png")
    written.append(out / "gait.png")
    fig_joints(runs, out / "joints.png")
    fig_velocity(runs, out / "velocity.png")
    fig_torque_acc(runs, out / "torque_acc.png")
    written += [out / "joints.png", out / "velocity.png", out / "torque_acc.png"]
    for kind in ("gap", "stump"):
        p = out / f"filmstrip_{kind}.png"
        if fig_filmstrip(d, kind, p):
            written.append(p)
        else:
            print(f"no {kind} reached: {p.name} not written")
    return written, name, stats


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--policy", default=str(ro.SHIPPED), help="checkpoint, exported policy, or random|stand")
    ap.add_argument("--compare", default=str(ro.SHIPPED.parent / "static.pt"),
                    help="second policy for the side-by-side figures ('' for none)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--flat", action="store_true")
    ap.add_argument("--course", default="", help="course preset (default, challenging); default: the policy's own")
    ap.add_argument("--course-kw", default="", help="CourseConfig keys on top of --course (default: the default "
                    "preset), e.g. 'n_obstacles=0' for plain ground")
    ap.add_argument("--steps", type=int, default=0, help="stop rollouts after this many steps (0: episode limit)")
    ap.add_argument("--rollout", default="", help="plot this saved rollout instead of collecting")
    ap.add_argument("--compare-rollout", default="")
    ap.add_argument("--recollect", action="store_true")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    ap.add_argument("--out", default="figures")
    args = ap.parse_args(argv)
    out = Path(args.out)
    import shlex
    import sys
    import time

    import taichi_quad as tq
    from taichi_quad.provenance import git_commit, machine

    command = shlex.join(["python", "analysis/plot_gaits.py", *(sys.argv[1:] if argv is None else argv)])
    FOOTER[:] = [f"{command} | commit {git_commit()} | {machine()} | {time.strftime('%Y-%m-%d')}"]

    if not args.rollout or (args.compare and not args.compare_rollout):
        tq.init(args.arch)
    for p in (args.policy, args.compare):
        if p and p not in ro.BUILTIN and not args.rollout and not Path(p).exists():
            ap.error(f"policy file {p} does not exist")
    course, tag = args.course, args.course
    if args.course_kw.strip():
        from taichi_quad.rl.evaluate import evaluation_course

        try:
            course = evaluation_course(args.course or "default", args.course_kw)
        except ValueError as exc:
            ap.error(str(exc))
        tag = (args.course or "default") + "_" + "".join(c if c.isalnum() else "_" for c in args.course_kw)
    d = ro.load(args.rollout) if args.rollout else get_rollout(args.policy, args.seed, not args.flat, out,
                                                               args.recollect, args.steps, course, tag)
    others = []
    if args.compare_rollout:
        others.append(ro.load(args.compare_rollout))
    elif args.compare:
        others.append(get_rollout(args.compare, d["seed"], d["rough"], out, args.recollect, args.steps, course, tag))
    written, name, stats = make_all(d, others, out)
    print(f"{_label(d)}: gait {name}, stride period {stats['period']:.3f} s, duty {np.round(stats['duty'], 2)}")
    for p in written:
        print(f"wrote {p}")


if __name__ == "__main__":
    main()
