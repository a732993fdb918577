"""Time to a good policy: wall clock from the start of the default training command to a
checkpoint that crosses the validation courses, per training seed.

    python experiments/time_to_success.py --seeds 0 1 2            # ~10 min per seed on the 2-core dev box

For each seed it runs ``python rl/ppo.py --envs 512 --seed S`` (plus ``--ppo`` flags) as a new user
would and stops it with Ctrl-C (SIGINT; the trainer saves and exits) once ``--minutes`` of wall
clock have passed since the process started, compile included.  Nothing else runs meanwhile: on
2 cores an evaluation beside the training would slow it.  Then, from the checkpoints the run
wrote (``iter_*.pt``, every ``checkpoint_every`` iterations, each with its wall clock in the run's
``metrics.jsonl``):

* the **curve**: every ``--curve-every``-th checkpoint on ``--curve-episodes`` rough + flat
  validation courses (success and falls against wall clock and env steps);
* the **thresholds**: at each of ``--at`` minutes (default 2.5 and 5) the newest checkpoint
  written by then, on ``--episodes`` (default 500) rough + 500 flat validation courses, against
  the goals (>= 90 % success and <= 7 % falls at 2.5 min, >= 95 % and <= 3 % at 5 min).

Validation courses (seed base 2**20 + 1000), never the test courses.  Writes
``bench/results/time_to_success.json``, ``.md`` and ``.png`` (success against wall clock, one
line per seed), with the median and the worst seed.
"""
import argparse
import json
import os
import signal
import statistics
import subprocess
import sys
import time
from pathlib import Path

from taichi_quad.rl.evaluate import VALIDATION_SEED_BASE as VALIDATION

ROOT = Path.cwd()  # relative paths (--out, --work, logged checkpoints) are the working directory's
TRAIN = [sys.executable, "-m", "taichi_quad.rl"]  # the default training command, python rl/ppo.py
GOALS = {2.5: (0.90, 0.07), 5.0: (0.95, 0.03)}  # minutes: (min success, max falls), both terrains


def train(seed: int, minutes: float, out_dir: Path, ppo_flags, log) -> Path:
    """Run the default training command for ``minutes`` of wall clock, then SIGINT it."""
    run = out_dir / f"seed{seed}"
    cmd = [*TRAIN, "--envs", "512", "--seed", str(seed), "--out-dir",
           str(out_dir), "--run-name", f"seed{seed}", "--progress", "false", *ppo_flags]
    log(f"seed {seed}: {' '.join(cmd[1:])} (stopped after {minutes:g} min)")
    t0 = time.time()
    with open(out_dir / f"seed{seed}.log", "w") as f:
        p = subprocess.Popen(cmd, stdout=f, stderr=subprocess.STDOUT)
        try:
            while p.poll() is None and time.time() - t0 < 60 * minutes:
                time.sleep(0.5)
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            rc = p.wait(timeout=300)
        except BaseException:
            p.kill()
            raise
    if rc != 0:
        raise RuntimeError(f"seed {seed}: training exited with {rc}; see {out_dir / f'seed{seed}.log'}")
    log(f"seed {seed}: trained {time.time() - t0:.0f} s")
    return run


def checkpoints(run: Path):
    """[(iteration, wall_s, env steps, path)] of the run's ``iter_*.pt``, by iteration."""
    rows = metrics_rows(run)
    out = []
    for p in sorted((run / "checkpoints").glob("iter_*.pt")):
        it = int(p.stem.split("_")[1])
        if it in rows:
            out.append((it, float(rows[it]["wall_s"]), int(rows[it]["global_step"]), p))
    return out


def at_time(ckpts, seconds: float):
    """The newest checkpoint written by ``seconds`` of wall clock, or None."""
    done = [c for c in ckpts if c[1] <= seconds]
    return done[-1] if done else None


def metrics_rows(run: Path) -> dict:
    """The run's metrics rows by iteration (a torn line skipped)."""
    rows = {}
    for line in (run / "metrics.jsonl").read_text().splitlines():
        try:
            m = json.loads(line)
            rows[int(m["iteration"])] = m
        except (ValueError, KeyError):
            continue
    return rows


def best_at_time(run: Path, seconds: float):
    """The run's best checkpoint on its selection courses (``--select-every``) as known by
    ``seconds`` of wall clock: (iteration, wall_s when chosen, env steps, path), or None."""
    rows = metrics_rows(run)
    known = [m for _, m in sorted(rows.items()) if "best_iteration" in m and m["wall_s"] <= seconds]
    if not known:
        return None
    it = int(known[-1]["best_iteration"])
    return it, float(known[-1]["wall_s"]), int(rows[it]["global_step"]), run / "checkpoints" / f"iter_{it:05d}.pt"


def at_time_unselected(run: Path, ckpts, seconds: float):
    """For a run that selected (``--select-every``): the newest checkpoint the same training
    would have written by ``seconds`` without the selection evaluations, i.e. by the run's
    wall clock less the seconds its evaluations took so far (``select_s``).  The training is the
    same number for number with and without them, so this is the paired comparison."""
    rows = metrics_rows(run)
    spent, cum = 0.0, {}
    for it in sorted(rows):
        spent += float(rows[it].get("select_s") or 0.0)
        cum[it] = spent
    done = [(it, wall - cum.get(it, 0.0), steps, p) for it, wall, steps, p in ckpts if wall - cum.get(it, 0.0) <= seconds]
    return done[-1] if done else None


def training_steal(run: Path):
    """The median share of CPU time the hypervisor stole per training iteration (the rows'
    ``cpu_steal``), or None for runs that did not record it."""
    v = [m["cpu_steal"] for m in metrics_rows(run).values() if m.get("cpu_steal") is not None]
    return float(statistics.median(v)) if v else None


def selects(run: Path) -> bool:
    """Whether the run chose checkpoints on selection courses as it trained."""
    return any("best_iteration" in m for m in metrics_rows(run).values())


def meets(row: dict, goal) -> bool:
    lo, hi = goal
    return all(row[f"{t}_success_rate"] >= lo and row[f"{t}_fall_rate"] <= hi for t in ("rough", "flat"))


_ENVS = {}  # (episodes, env config) -> run_terrains' envs: built once (a new env compiles its kernels, ~15 s)


def evaluate(path: Path, episodes: int, actions: str = "mean", seed_base: int = VALIDATION) -> dict:
    from taichi_quad.rl.evaluate import load_policy

    return evaluate_model(*load_policy(path), episodes, actions, seed_base)


def evaluate_model(cfg, model, norm, episodes: int, actions: str = "mean", seed_base: int = VALIDATION) -> dict:
    """A policy's success and fall rates on ``episodes`` rough + ``episodes`` flat courses: the
    validation courses (rough from seed ``VALIDATION``, flat from ``VALIDATION + 1``) unless
    ``seed_base`` names other ones."""
    from taichi_quad.rl.evaluate import eval_env_config, flat_rates, run_terrains

    envs = _ENVS.setdefault((episodes, repr(eval_env_config(cfg, True)), repr(eval_env_config(cfg, False))), {})
    res = run_terrains(cfg, model, norm, episodes, seed_base, envs=envs, actions=actions)
    return flat_rates(res)


def summarise(per_seed: dict, at_minutes) -> dict:
    """Per threshold time: how many seeds met the goal, and the median and worst seed's success
    (the worse of rough and flat)."""
    import numpy as np

    out = {}
    for mins in at_minutes:
        rows = [s["at"].get(str(mins)) for s in per_seed.values()]
        rows = [r for r in rows if r is not None and "rough_success_rate" in r]
        worse = [min(r["rough_success_rate"], r["flat_success_rate"]) for r in rows]
        out[str(mins)] = dict(seeds=len(rows), met=sum(bool(r.get("met")) for r in rows),
                              median_success=float(np.median(worse)) if worse else None,
                              worst_success=float(min(worse)) if worse else None)
    return out


def markdown(res: dict) -> str:
    lines = [f"Time to success, `python experiments/time_to_success.py {res['argv']}`; machine {res['machine']}, commit "
             f"{res['commit']}; {res['episodes']} + {res['episodes']} validation courses per threshold"
             f"{'; actions sampled from the policy, not its mean' if res.get('actions') == 'sample' else ''}.", "",
             *([f"Trained at commit(s) {', '.join(sorted(trained))}; evaluated at {res['commit']}.", ""]
               if (trained := {str(s.get('trained_at_commit'))[:7] for s in res['seeds'].values()}) != {res['commit'][:7]}
               else []),
             "| seed | at | checkpoint (wall clock, env steps) | rough success / falls | flat success / falls | goal | met |",
             "|---:|---:|---|---|---|---|---|"]
    for seed, s in res["seeds"].items():
        for mins, r in s["at"].items():
            if "rough_success_rate" not in r:
                lines.append(f"| {seed} | {mins} min | none written by then | | | | no |")
                continue
            g = GOALS.get(float(mins))
            goal = f">= {100 * g[0]:.0f} %, <= {100 * g[1]:.0f} % falls" if g else "-"
            lines.append(f"| {seed} | {mins} min | iter {r['iteration']} ({r['wall_s']:.0f} s, {r['global_step'] / 1e6:.2f} M) | "
                         f"{100 * r['rough_success_rate']:.1f} / {100 * r['rough_fall_rate']:.1f} % | "
                         f"{100 * r['flat_success_rate']:.1f} / {100 * r['flat_fall_rate']:.1f} % | {goal} | "
                         f"{'yes' if r.get('met') else 'no'} |")
    steal = {seed: s.get("training_cpu_steal") for seed, s in res["seeds"].items()}
    if any(v is not None for v in steal.values()):
        lines += ["", "CPU time stolen by the hypervisor while training (median per iteration; wall-clock figures "
                  "from runs with much of it are not comparable): " +
                  ", ".join(f"seed {k} {'n/a' if v is None else f'{100 * v:.0f} %'}" for k, v in steal.items()) + "."]
    lines += ["", "| at | seeds meeting the goal | median seed's success (worse terrain) | worst seed's |",
              "|---:|---:|---:|---:|"]
    for mins, s in res["summary"].items():
        f = (lambda v: "-" if v is None else f"{100 * v:.1f} %")
        lines.append(f"| {mins} min | {s['met']} of {s['seeds']} | {f(s['median_success'])} | {f(s['worst_success'])} |")
    return "\n".join(lines) + "\n"


def figure(res: dict, path: Path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for seed, s in res["seeds"].items():
        c = s["curve"]
        if not c:
            continue
        t = [r["wall_s"] / 60 for r in c]
        for ax, terrain in zip(axes, ("rough", "flat")):
            ax.plot(t, [100 * r[f"{terrain}_success_rate"] for r in c], "o-", ms=3, label=f"seed {seed}")
    for ax, terrain in zip(axes, ("rough", "flat")):
        for lo, _hi in GOALS.values():
            ax.axhline(100 * lo, color="0.6", lw=0.8, ls="--")
        for mins in res["at_minutes"]:
            ax.axvline(mins, color="0.6", lw=0.8, ls=":")
        ax.set_xlabel("wall clock since the command started, min")
        ax.set_title(f"{terrain} validation courses ({res['curve_episodes']} per point)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("success %")
    axes[0].legend()
    flags = " ".join(f for f in res["ppo_flags"] if f not in ("--arch", "cpu"))
    acts = ", sampled actions" if res.get("actions") == "sample" else ""
    fig.suptitle(f"python rl/ppo.py --envs 512 {flags} on {res['machine']}{acts}".replace("  ", " "))
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--minutes", type=float, default=5.5, help="wall clock per training, then Ctrl-C")
    ap.add_argument("--at", type=float, nargs="+", default=[2.5, 5.0], help="threshold times, minutes")
    ap.add_argument("--episodes", type=int, default=500, help="validation courses per terrain at each threshold")
    ap.add_argument("--curve-episodes", type=int, default=100)
    ap.add_argument("--curve-every", type=int, default=2, help="every k-th checkpoint on the curve (0: no curve)")
    ap.add_argument("--ppo", default="", help="more rl/ppo.py flags, e.g. '--envs 64 --checkpoint-every 5'")
    ap.add_argument("--work", default="runs/time_to_success", help="where the training runs go")
    ap.add_argument("--out", default="bench/results/time_to_success", help="output stem (.json, .md, .png)")
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    ap.add_argument("--actions", default="mean", choices=["mean", "sample"],
                    help="mean: the deterministic policy (the goals' test); sample: actions drawn as in training "
                         "(to measure how much the deterministic policy loses)")
    ap.add_argument("--pick", default="auto", choices=["auto", "newest", "best", "newest-unselected"],
                    help="which checkpoint a time gets: the newest written by then, or the best on the run's selection "
                         "courses known by then (runs trained with --select-every); auto: best where the run selected; "
                         "newest-unselected: the newest by the run's wall clock less its selection time (what the same "
                         "training would have had without selecting)")
    ap.add_argument("--evaluate-only", action="store_true",
                    help="no training: evaluate the runs already in --work (seed<S> folders of an earlier call)")
    args = ap.parse_args(argv)
    if args.minutes <= 0 or any(m <= 0 for m in args.at) or args.episodes < 1 or args.curve_episodes < 1:
        ap.error("--minutes, --at, --episodes and --curve-episodes must be positive")
    import shlex

    ppo = shlex.split(args.ppo) + ["--arch", args.arch]
    work = ROOT / args.work if not os.path.isabs(args.work) else Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    log = (lambda s: print(f"[{time.strftime('%H:%M:%S')}] {s}", flush=True))
    if args.evaluate_only:
        runs = {s: work / f"seed{s}" for s in args.seeds}
        missing = [str(r) for r in runs.values() if not (r / "metrics.jsonl").is_file()]
        if missing:
            ap.error(f"--evaluate-only: no training run in {', '.join(missing)}")
    else:
        # a seed folder that holds a run: the trainer would refuse it (its own check, the same rule), but
        # only after the seeds before it had trained
        from taichi_quad.rl.runner import check_fresh_run_dir

        held = []
        for s in args.seeds:
            try:
                check_fresh_run_dir(work / f"seed{s}")
            except FileExistsError:
                held.append(str(work / f"seed{s}"))
        if held:
            ap.error(f"{', '.join(held)} already hold(s) a training run: choose another --work, or evaluate them "
                     f"with --evaluate-only")
        runs = {s: train(s, args.minutes, work, ppo, log) for s in args.seeds}  # all training first, nothing beside it

    import taichi_quad as tq
    from taichi_quad.provenance import provenance

    tq.init(args.arch)
    per = {}
    for seed, run in runs.items():
        ck = checkpoints(run)
        if not ck:
            raise RuntimeError(f"seed {seed}: no iter_*.pt checkpoints in {run} (raise --minutes or lower "
                               f"--checkpoint-every)")
        curve = []
        if args.curve_every > 0:
            for it, wall, steps, p in ck[::args.curve_every]:
                curve.append(dict(iteration=it, wall_s=wall, global_step=steps, **evaluate(p, args.curve_episodes, args.actions)))
                log(f"seed {seed}: curve iter {it} ({wall:.0f} s): rough {100 * curve[-1]['rough_success_rate']:.0f} %, "
                    f"flat {100 * curve[-1]['flat_success_rate']:.0f} %")
        at = {}
        pick = args.pick if args.pick != "auto" else ("best" if selects(run) else "newest")
        if pick in ("best", "newest-unselected") and not selects(run):
            raise RuntimeError(f"seed {seed}: --pick {pick}, but {run} was trained without --select-every")
        for mins in args.at:
            c = {"newest": lambda: at_time(ck, 60 * mins), "best": lambda: best_at_time(run, 60 * mins),
                 "newest-unselected": lambda: at_time_unselected(run, ck, 60 * mins)}[pick]()
            if c is None:
                at[str(mins)] = dict(met=False)
                continue
            it, wall, steps, p = c
            r = dict(iteration=it, wall_s=wall, global_step=steps, pick=pick, checkpoint=str(p.relative_to(ROOT) if p.is_relative_to(ROOT) else p),
                     **evaluate(p, args.episodes, args.actions))
            r["met"] = meets(r, GOALS[mins]) if mins in GOALS else None
            at[str(mins)] = r
            log(f"seed {seed}: at {mins:g} min, iter {it} ({wall:.0f} s, {steps / 1e6:.2f} M steps): rough "
                f"{100 * r['rough_success_rate']:.1f} % / falls {100 * r['rough_fall_rate']:.1f} %, flat "
                f"{100 * r['flat_success_rate']:.1f} % / {100 * r['flat_fall_rate']:.1f} %; goal met: {r['met']}")
        try:
            trained = json.loads((run / "config.json").read_text()).get("git_commit")
        except (OSError, ValueError):
            trained = None
        per[str(seed)] = dict(curve=curve, at=at, trained_at_commit=trained, training_cpu_steal=training_steal(run))
    argv_s = shlex.join(sys.argv[1:] if argv is None else argv)
    res = dict(provenance(), argv=argv_s, minutes=args.minutes, at_minutes=args.at, episodes=args.episodes,
               curve_episodes=args.curve_episodes, validation_seed_base=VALIDATION, ppo_flags=ppo, actions=args.actions,
               goals={str(k): dict(min_success=v[0], max_falls=v[1]) for k, v in GOALS.items()},
               seeds=per, summary=summarise(per, args.at))
    out = ROOT / args.out if not os.path.isabs(args.out) else Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.with_suffix(".json").write_text(json.dumps(res, indent=1))
    md = markdown(res)
    out.with_suffix(".md").write_text(md)
    if any(s["curve"] for s in per.values()):
        figure(res, out.with_suffix(".png"))
    print(md)
    log(f"wrote {out}.json, .md" + (", .png" if any(s["curve"] for s in per.values()) else " (no curve, no figure)"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
