"""Paired continuations: resume a set of training runs from one of their checkpoints with other
flags, so that a late-training change is compared with the runs' own continuation from the same
weights, optimiser state and courses.

Seed-to-seed spread in this project is large (10-25 points between seeds at equal steps), so a
change that only acts late in training (a lower KL target, say: ``--desired-kl 0.005``) is measured most
cheaply this way: both arms share the first part, only the second half is trained again, and
``python experiments/compare_runs.py BASE WORK --from-iteration K`` then compares the two by seed at
every selection evaluation both have.

    python experiments/continue_runs.py --base <runs> --seeds 0 1 2 --from-iteration 250 \\
        --ppo "--desired-kl 0.005" --work <runs_b>

For each seed it copies ``BASE/seed<S>/`` (config.json, metrics.jsonl and
``checkpoints/iter_<K>.pt``) to ``WORK/seed<S>/`` and runs ``python rl/ppo.py --resume
WORK/seed<S>/checkpoints/iter_<K>.pt --progress false`` plus the flags: it trains to the run's
``--total-steps`` and writes its checkpoints, its selection results and ``best.pt`` there.
Every option not in the flags is the checkpoint's (``--resume`` takes them from it); a resume
accepts changes only of the options it allows (``RESUMABLE_CHANGES`` in
``taichi_quad/rl/checkpoint.py``).
"""
import argparse
import shutil
import subprocess
import sys
import time
from pathlib import Path

TRAIN = [sys.executable, "-m", "taichi_quad.rl"]  # the default training command, python rl/ppo.py


def prepare(base: Path, work: Path, seed: int, iteration: int) -> Path:
    """Copy the part of ``base``'s run that the continuation starts from; returns the checkpoint."""
    src, dst = base / f"seed{seed}", work / f"seed{seed}"
    ckpt = src / "checkpoints" / f"iter_{iteration:05d}.pt"
    if not ckpt.is_file():
        raise FileNotFoundError(f"no checkpoint {ckpt} to continue from")
    if dst.exists():
        raise FileExistsError(f"{dst} exists; choose another --work or remove it")
    (dst / "checkpoints").mkdir(parents=True)
    for name in ("config.json", "metrics.jsonl"):
        shutil.copy2(src / name, dst / name)
    shutil.copy2(ckpt, dst / "checkpoints" / ckpt.name)
    return dst / "checkpoints" / ckpt.name


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--base", required=True, help="a folder of seed<S>/ runs (experiments/time_to_success.py's --work)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--from-iteration", type=int, default=250)
    ap.add_argument("--ppo", default="", help="rl/ppo.py flags for the continuation, e.g. '--desired-kl 0.005'")
    ap.add_argument("--work", required=True, help="where the continued runs go")
    args = ap.parse_args(argv)
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    for seed in args.seeds:
        ckpt = prepare(Path(args.base), work, seed, args.from_iteration)
        cmd = [*TRAIN, "--resume", str(ckpt), "--progress", "false",
               *args.ppo.split()]
        print(f"[{time.strftime('%H:%M:%S')}] seed {seed}: {' '.join(cmd[1:])}", flush=True)
        t0 = time.time()
        with open(work / f"seed{seed}.log", "w") as f:
            rc = subprocess.call(cmd, stdout=f, stderr=subprocess.STDOUT)
        if rc != 0:
            raise SystemExit(f"seed {seed}: training exited with {rc}; see {work / f'seed{seed}.log'}")
        print(f"[{time.strftime('%H:%M:%S')}] seed {seed}: trained {time.time() - t0:.0f} s", flush=True)


if __name__ == "__main__":
    main()
