"""Train and evaluate the paper's Table 1 experiments (and ours), one after another.

    python experiments/run.py                      # every experiment below, in order
    python experiments/run.py exp5_drs blind_drs   # some of them
    python experiments/run.py --list               # names and commands
    python experiments/run.py --table              # only rebuild experiments/results.md

Each experiment is a ``python rl/ppo.py`` command line (the only thing that differs between
them is written in EXPERIMENTS) followed by ``python rl/evaluate.py`` on its last checkpoint
(100 rough + 100 flat courses, deterministic policy, unseen seeds).  Outputs, committed:

* ``experiments/<name>/train.csv``: the per-iteration training log (compact CSV of
  ``runs/<name>/metrics.jsonl``: wall-clock, env steps, return, success and fall rates, entropy,
  each reward term);
* ``experiments/<name>/eval.json``: the evaluation;
* ``experiments/<name>/command.txt``: the exact commands, the git commit and the machine;
* ``experiments/results.md``: the table of all of them beside the paper's numbers.

Full checkpoints stay in ``runs/<name>/`` (not committed).
"""
import argparse
import csv
import json
import shlex
import subprocess
import time
from pathlib import Path

from taichi_quad.experiments import EXPERIMENTS, flags
from taichi_quad.provenance import git_commit, machine

ROOT = Path(__file__).resolve().parents[1]
CSV_KEYS = ["iteration", "global_step", "wall_s", "episode_return", "episode_length", "success_rate", "fall_rate",
            "entropy", "kl", "lr", "reward_per_step", "reward_velocity", "reward_torque", "reward_joint_acc",
            "reward_progress", "reward_angle", "reward_fall", "reward_success", "collect_s", "update_s"]


def commands(name: str):
    # the same flags as a sweep's trial: the experiment's own, its step budget, the networks its
    # results were trained with (HIDDEN) and no checkpoint selection (SELECT)
    train = f"python rl/ppo.py --envs 512 {shlex.join(flags(name))} --run-name {name} --progress false"
    ev = f"python rl/evaluate.py runs/{name}/checkpoints/last.pt --out experiments/{name}/eval.json"
    return train, ev


def to_csv(jsonl: Path, out: Path):
    rows = [json.loads(line) for line in jsonl.read_text().splitlines() if line.strip()]
    keys = [k for k in CSV_KEYS if any(k in r for r in rows)]
    with open(out, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(keys)
        for r in rows:
            w.writerow(["" if r.get(k) is None else (f"{r[k]:.5g}" if isinstance(r[k], float) else r[k]) for k in keys])


def run(name: str):
    out = ROOT / "experiments" / name
    out.mkdir(parents=True, exist_ok=True)
    run_dir = ROOT / "runs" / name
    if run_dir.exists():
        raise SystemExit(f"error: {run_dir} exists; move it away to rerun {name}")
    train, ev = commands(name)
    t0 = time.time()
    print(f"[{name}] {train}", flush=True)
    subprocess.run(shlex.split(train), cwd=ROOT, check=True)
    t_train = time.time() - t0
    print(f"[{name}] {ev}", flush=True)
    subprocess.run(shlex.split(ev), cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    to_csv(run_dir / "metrics.jsonl", out / "train.csv")
    (out / "command.txt").write_text(f"{train}\n{ev}\n# commit {git_commit()}; {machine()}; "
                                     f"training wall-clock {t_train:.0f} s\n")


def table() -> str:
    lines = ["| experiment | ours rough: success / fall | ours flat: success / fall | paper rough | paper flat | "
             "env steps | training wall-clock |", "|---|---|---|---|---|---:|---:|"]
    for name, (label, _, p_rough, p_flat) in EXPERIMENTS.items():
        d = ROOT / "experiments" / name
        if not (d / "eval.json").exists():
            continue
        e = json.loads((d / "eval.json").read_text())
        rows = list(csv.DictReader(open(d / "train.csv")))
        steps = int(float(rows[-1]["global_step"]))
        wall = float(rows[-1]["wall_s"]) if rows[-1].get("wall_s") else float("nan")

        def f(r):
            return f"{100 * r['success_rate']:.0f} % / {100 * r['fall_rate']:.0f} %"

        def p(x):
            return "-" if x is None else f"{x[0]} % / {x[1]} %"

        lines.append(f"| {label} (`{name}`) | {f(e['rough'])} | {f(e['flat'])} | {p(p_rough)} | {p(p_flat)} | "
                     f"{steps / 1e6:.2f} M | {wall / 60:.1f} min |")
    return "\n".join(lines) + "\n"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("names", nargs="*")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--table", action="store_true")
    args = ap.parse_args()
    bad = [n for n in args.names if n not in EXPERIMENTS]
    if bad:
        ap.error(f"unknown experiment(s) {bad}; known: {', '.join(EXPERIMENTS)}")
    if args.list:
        for n in EXPERIMENTS:
            print(n, *commands(n), sep="\n  ")
        return
    if not args.table:
        for n in args.names or list(EXPERIMENTS):
            run(n)
    md = table()
    (ROOT / "experiments" / "results.md").write_text(
        "# Table 1 on taichi_quad\n\nWritten by `python experiments/run.py --table` from each experiment's "
        f"`eval.json` (100 rough + 100 flat courses, deterministic policy, unseen seeds).\nMachine: {machine()}.\n\n"
        + md)
    print(md)


if __name__ == "__main__":
    main()
