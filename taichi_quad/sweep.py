"""Named experiments x seeds as a Ray Tune sweep (``python experiments/sweep.py``).

Each trial is a function trainable in its own Ray worker process: it calls ``tq.init`` itself
with ``threads`` = the trial's CPUs (Taichi ignores OMP_NUM_THREADS), trains with our
:class:`~taichi_quad.rl.runner.Trainer`, reports every iteration with ``tune.report`` (with a
``tune.Checkpoint`` whenever the trainer writes one), resumes from ``tune.get_checkpoint()``
after a retry or a restored sweep, and at the end evaluates its policy on the test courses
(rough and flat, ``eval_episodes`` each, and with ``eval_levels`` at each difficulty of its
course family): the checkpoint its trainer chose on the selection courses where it chose one
(``--select-every``, as the 'parallel' preset does; ``best.pt``, copied into the trial folder),
else the last one.

The driver (:func:`run_sweep`) starts an embedded local Ray cluster (``ray.init()``) or joins
one (``address``, or ``RAY_ADDRESS``); a failed trial is retried once (``FailureConfig``) and
then reported as failed while the sweep goes on; re-running the same command restores the sweep
(``Tuner.restore``) and does not rerun finished trials.  Results: ``<storage>/<sweep>/``
(Ray's trial folders) and, beside them, ``summary.json`` and ``summary.md``: per experiment the
mean over seeds and a 95 % t confidence interval of success and fall rates (rough, flat), mean
speed, env steps and wall clock per trial.

What a sweep keeps for a new machine (small, and what git holds of a study): per trial folder
``params.json`` (the trial's config), ``config.json`` (the trainer's, with its commit),
``eval.json`` (the test courses), ``trial.json`` (its status and last reported result: what
:func:`summarise` reads) and ``curve.csv`` (the learning curve, at most :data:`CURVE_ROWS` rows).
Ray's own state (``experiment_state-*.json``, ``tuner.pkl``), the checkpoints and the full
``metrics.jsonl`` stay on the machine that ran it.  :func:`read_sweep` summarises from Ray's state
where it is there and from the trial records where it is not (a fresh clone), so trials of
several runs of one sweep name, on several machines, merge into one summary.
"""
import json
import math
import os
import re
import shutil
import sys
import tempfile
import time
from pathlib import Path

from .experiments import EXPERIMENTS, flags
from .stats import t_interval  # noqa: F401  (part of this module's API: the intervals of its summaries)
EVAL_KEYS = ("success_rate", "fall_rate", "mean_speed")
TRIAL_RECORD = "trial.json"  # a trial's config, last reported result and error: what summarise reads
GRID_RECORD = "grid.json"  # the experiments x seeds of a sweep's latest run: what a resume must match
# the settings every trial of a sweep shares (its record's config holds them): a rerun must ask the same
SETTINGS = ("total_steps", "extra", "eval_episodes", "eval_seed_base", "eval_levels")
CURVE = "curve.csv"  # a trial's learning curve, thinned from its metrics.jsonl
CURVE_ROWS = 100  # at most this many iterations in curve.csv (evenly spaced, the last one always)
CURVE_COLUMNS = ("iteration", "global_step", "wall_s", "steps_per_s", "episode_return", "episode_length",
                 "success_rate", "fall_rate", "entropy", "kl")


# ----------------------------------------------------------------------------- the trial
def _report(metrics: dict, files=()) -> None:
    """``tune.report(metrics)``, with a checkpoint holding copies of ``files`` if any."""
    from ray import tune

    if not files:
        tune.report(metrics)
        return
    with tempfile.TemporaryDirectory() as d:
        for f in files:
            shutil.copy(f, Path(d) / Path(f).name)
        tune.report(metrics, checkpoint=tune.Checkpoint.from_directory(d))


def trial(config: dict) -> None:
    """One training run (``config``: name, seed, cpus, total_steps or None, extra (more
    ``rl/ppo.py`` flags), eval_episodes, eval_seed_base, fail_map (test hook: {experiment:
    iteration} raises there)).  Runs inside a Ray worker."""
    from ray import tune

    import taichi_quad as tq

    ctx = tune.get_context()
    trial_dir = Path(ctx.get_trial_dir())
    prior = (config.get("prior") or {}).get(f"{config['name']}:{config['seed']}")
    if prior is not None:
        # finished in an earlier run of this sweep whose Ray state is not here (another machine):
        # its record stands; report its result again instead of training anew
        write_trial_record(trial_dir, config, prior["metrics"], None, machine=prior.get("machine"))
        (trial_dir / "prior.txt").write_text(prior["folder"] + "\n")
        tune.report(prior["metrics"])
        return
    # one line per start of this trial (retries, restored sweeps); kept in the checkpoints too,
    # since a restored sweep starts from a fresh local trial folder
    attempts = trial_dir / "attempts.txt"
    lines = attempts.read_text().splitlines() if attempts.is_file() else []
    ck = tune.get_checkpoint()
    if ck is not None:
        with ck.as_directory() as d:
            if (Path(d) / "attempts.txt").is_file():
                lines = sorted(set(lines) | set((Path(d) / "attempts.txt").read_text().splitlines()))
    lines.append(f"{time.strftime('%Y-%m-%d %H:%M:%S')} pid {os.getpid()}{' (from a checkpoint)' if ck else ''}")
    attempts.write_text("\n".join(lines) + "\n")
    threads = max(1, int(config.get("cpus", 1)))
    tq.init(config.get("arch", "cpu"), threads=threads)
    argv = flags(config["name"], config["seed"], config.get("total_steps")) + list(config.get("extra", []))
    # the trainer writes its run folder to local scratch (Ray syncs the trial folder while it
    # runs, and a checkpoint being written would race with that); the checkpoint handed to Tune
    # carries last.pt and metrics.jsonl, the trial folder gets the log and the evaluation
    scratch = Path(tempfile.mkdtemp(prefix="taichi_quad_trial_"))
    run_dir = scratch / "run"
    argv += ["--out-dir", str(scratch), "--run-name", "run", "--progress", "false"]
    base = None
    if ck is None and config.get("extend"):
        # a trial of a sweep that extends another: it trains on from that sweep's trial of the
        # same experiment and seed (its last checkpoint and log), to this sweep's --total-steps
        base = (config["extend"].get(f"{config['name']}:{config['seed']}") or {}).get("checkpoint")
        if base is None:
            raise RuntimeError(f"{config['name']} seed {config['seed']}: the sweep it extends has no such trial")
    if ck is not None or base is not None:
        (run_dir / "checkpoints").mkdir(parents=True, exist_ok=True)
        if ck is not None:
            with ck.as_directory() as d:
                _copy_resume_files(Path(d), run_dir)
        else:
            _copy_resume_files(Path(base), run_dir)
        argv += ["--resume", str(run_dir / "checkpoints" / "last.pt")]
    try:
        _train_and_evaluate(config, argv, run_dir, trial_dir, attempts)
    finally:
        # a trial's worker is killed, not exited: write its compiled kernels to the cache now,
        # or every trial (and every retry) compiles them cold again (runtime.shutdown); a failure
        # here must not hide the trial's own error
        try:
            tq.runtime.shutdown()
        except Exception as exc:  # noqa: BLE001
            print(f"[trial] taichi_quad.runtime.shutdown failed ({exc!r}); kernels not cached", flush=True)
    shutil.rmtree(scratch, ignore_errors=True)


def _copy_resume_files(src: Path, run_dir: Path) -> None:
    """A trial checkpoint's ``last.pt`` (and the log up to it) into a run folder to resume."""
    shutil.copy(src / "last.pt", run_dir / "checkpoints" / "last.pt")
    if (src / "metrics.jsonl").is_file():
        shutil.copy(src / "metrics.jsonl", run_dir / "metrics.jsonl")


def extendable_trials(path, keys) -> dict:
    """{"experiment:seed": {sweep, folder, checkpoint}} for the ``keys`` ("experiment:seed")
    among the finished trials of the sweep folder ``path``, each with its last checkpoint
    (``checkpoint_*/last.pt``, kept by Ray beside the trial's record): what ``--extend`` trains
    on from.  Raises naming the keys with no finished trial there, or whose checkpoint is not on
    this machine (a sweep trained elsewhere: its checkpoints stay on the machine that trained it)."""
    path = Path(path)
    done = finished_trials(path) if path.is_dir() else {}
    absent = [k for k in keys if k not in done]
    if absent:
        raise ValueError(f"--extend: sweep {path.name!r} has no finished trial for {', '.join(absent)}")
    out, missing = {}, []
    for key in keys:
        rec = done[key]
        cks = sorted((path / rec["folder"]).glob("checkpoint_*/last.pt"))
        if cks:
            out[key] = dict(sweep=path.name, folder=rec["folder"], checkpoint=str(cks[-1].parent.resolve()))
        else:
            missing.append(rec["folder"])
    if missing:
        raise ValueError(f"--extend: no checkpoint_*/last.pt on this machine for {', '.join(missing)} in {path}")
    return out


def _train_and_evaluate(config, argv, run_dir, trial_dir, attempts):
    from taichi_quad.rl.cli import parse_config
    from taichi_quad.rl.evaluate import run_terrains
    from taichi_quad.rl.runner import Trainer

    cfg = parse_config(argv)
    trainer = Trainer(cfg)
    t_start = time.time()
    fail_at = (config.get("fail_map") or {}).get(config["name"])

    def report(tr, m, ckpt):
        if fail_at is not None and tr.iteration >= int(fail_at):
            raise RuntimeError(f"injected failure at iteration {tr.iteration} (config 'fail')")
        row = {k: v for k, v in m.items() if isinstance(v, (int, float)) and v is not None and math.isfinite(v)}
        _report(row, () if ckpt is None else (ckpt, run_dir / "metrics.jsonl", attempts))

    last = trainer.train(run_dir, callback=report)
    for f in ("metrics.jsonl", "config.json"):
        shutil.copy(run_dir / f, trial_dir / f)
    # the policy tested: the checkpoint chosen on the selection courses where the trainer chose
    # one (--select-every; those courses are disjoint from the test courses), else the last
    model, norm, best = trainer.policy_model, trainer.norm, run_dir / "checkpoints" / "best.pt"
    ev = dict(checkpoint=str(last), seed_base=int(config.get("eval_seed_base")))
    if trainer.selector is not None and trainer.selector.best is not None and best.is_file():
        from taichi_quad.rl.evaluate import load_policy

        _, model, norm = load_policy(best)
        shutil.copy(best, trial_dir / "best.pt")  # git-ignored: the candidate for shipping, on this machine
        ev.update(checkpoint=str(best), selected=dict(trainer.selector.best))
    n_ep = int(config.get("eval_episodes", 500))
    envs = {}  # the test env, kept for the levels of its course family
    ev.update(run_terrains(trainer.cfg, model, norm, n_ep, ev["seed_base"], envs=envs))
    final = dict(done_training=1, iteration=trainer.iteration, global_step=trainer.global_step,
                 train_wall_s=trainer.wall_s(), trial_wall_s=time.time() - t_start)
    for terrain in ("rough", "flat"):
        for k in EVAL_KEYS:
            final[f"eval_{terrain}_{k}"] = float(ev[terrain][k])
    levels = [float(d) for d in config.get("eval_levels") or []]
    if levels:
        ev["levels"] = evaluate_levels(trainer.cfg, model, norm, n_ep, ev["seed_base"], levels, envs=envs)
        for key, res in ev["levels"].items():
            for terrain in ("rough", "flat"):
                for k in EVAL_KEYS:
                    final[f"eval_d{key}_{terrain}_{k}"] = float(res[terrain][k])
    (trial_dir / "eval.json").write_text(json.dumps(ev, indent=1))
    write_curve(trial_dir / "metrics.jsonl", trial_dir / CURVE)
    write_trial_record(trial_dir, config, final, None)
    _report(final, (last, run_dir / "metrics.jsonl", attempts, trial_dir / "eval.json"))


# ----------------------------------------------------------------------------- what git keeps of a trial
def _kept_result(metrics: dict) -> dict:
    """The keys of a reported result that a summary reads (Ray's bookkeeping left out)."""
    keep = ("done_training", "iteration", "global_step", "train_wall_s", "trial_wall_s")
    return {k: v for k, v in (metrics or {}).items() if k in keep or k.startswith("eval_")}


def evaluate_levels(cfg, model, norm, episodes: int, seed_base: int, levels, envs=None) -> dict:
    """{level_key(d): run_terrains result} of a policy on its own course family at each
    difficulty d of ``levels`` (``course.difficulty = d``), on the same course seeds.
    ``envs``: a dict that keeps the evaluation env (as :func:`~taichi_quad.rl.evaluate.run_terrains`
    takes it; one env serves every level)."""
    from .rl.evaluate import run_levels

    return run_levels(cfg, model, norm, episodes, seed_base, levels, cfg.env_config().course, envs=envs)


def level_key(d: float) -> str:
    """The name of difficulty ``d`` in result keys: ``eval_d<key>_rough_success_rate``."""
    return f"{float(d):g}"


def write_trial_record(trial_dir, config, metrics, error, machine=None) -> None:
    """``trial.json`` of a trial folder: its config (None if it never started), its last reported
    result (the keys a summary reads), its error (the text, or None) and the machine it ran on
    (default: the one an earlier record of this folder names, else this one)."""
    from .provenance import machine as this_machine

    rec_path = Path(trial_dir) / TRIAL_RECORD
    base = ((config or {}).get("extend") or {}).get(f"{(config or {}).get('name')}:{(config or {}).get('seed')}")
    base = None if base is None else f"{base['sweep']}/{base['folder']}"
    if machine is None and rec_path.is_file():
        machine = json.loads(rec_path.read_text()).get("machine")
    config = None if not config else {k: config[k] for k in ("name", "seed", "total_steps", "extra", "eval_episodes",
                                                             "eval_seed_base", "eval_levels") if k in config}
    if config is not None and base:
        config["extends"] = base  # the trial this one trained on from: "<sweep>/<trial folder>"
    rec = dict(config=config, metrics=_kept_result(metrics), error=None if error is None else str(error),
               machine=machine or this_machine())
    rec_path.write_text(json.dumps(rec, indent=1) + "\n")


def _trial_machine(r):
    """The machine a trial ran on (from its ``trial.json``), or None."""
    try:
        return json.loads((Path(str(r.path)) / TRIAL_RECORD).read_text()).get("machine")
    except (OSError, ValueError, TypeError):
        return None


def write_trial_records(grid) -> None:
    """A ``trial.json`` in every trial folder of a Tune result grid that has one."""
    for r in grid:
        d = Path(str(r.path))
        if d.is_dir():
            write_trial_record(d, r.config, r.metrics, r.error)


def write_curve(metrics_jsonl, out_csv, max_rows: int = CURVE_ROWS) -> int:
    """The learning curve of a run's ``metrics.jsonl`` as a CSV of :data:`CURVE_COLUMNS` and
    the reward terms, at most ``max_rows`` rows evenly spaced over the iterations (the last one
    always), 5 significant digits; returns the rows written (0 if there is no log)."""
    p = Path(metrics_jsonl)
    rows = [json.loads(line) for line in p.read_text().splitlines() if line.strip()] if p.is_file() else []
    if not rows:
        return 0
    if max_rows < 2:
        raise ValueError(f"max_rows: must be >= 2, got {max_rows}")
    terms = sorted({k for r in rows for k in r if k.startswith("reward_") and k != "reward_per_step"})
    cols = [c for c in CURVE_COLUMNS if any(c in r for r in rows)] + terms
    n = len(rows)
    picks = sorted({round(i * (n - 1) / (max_rows - 1)) for i in range(max_rows)}) if n > max_rows else range(n)

    def cell(v):
        if v is None:
            return ""
        return str(v) if isinstance(v, int) else f"{v:.5g}"

    lines = [",".join(cols)] + [",".join(cell(rows[i].get(c)) for c in cols) for i in picks]
    Path(out_csv).write_text("\n".join(lines) + "\n")
    return len(lines) - 1


def finished_trials(path) -> dict:
    """{"experiment:seed": {folder, metrics, machine}} of the finished trials a sweep folder's
    records hold (the original where a later run reported it again): what a trial of a new run
    reports instead of training (it runs where the storage folder may not be at hand)."""
    out = {}
    for r in read_trials(path):
        if r.error is None and (r.metrics or {}).get("done_training") and r.config:
            out[f"{r.config['name']}:{int(r.config['seed'])}"] = dict(folder=Path(r.path).name, metrics=r.metrics,
                                                                    machine=_trial_machine(r))
    return out


def _rank(r) -> tuple:
    """Which of several records of one (experiment, seed) a summary takes: a finished one
    (the original before a later run's copy), else a failed one, else the furthest along."""
    m = r.metrics or {}
    finished = r.error is None and bool(m.get("done_training"))
    return (finished, not getattr(r, "copy", False), r.error is not None, m.get("global_step") or -1, str(r.path))


def check_settings(path, settings: dict) -> None:
    """Refuse to run on in sweep folder ``path`` with other :data:`SETTINGS` than its trials
    were run with (their records' configs), which would mix trials of two protocols in one
    summary (or, restored, silently keep the old ones): a clear error naming the difference."""
    for r in read_trials(path):
        c = r.config or {}
        for k in SETTINGS:
            if k in c and c[k] != settings[k]:
                raise ValueError(f"sweep {Path(path).name!r} ran its trials with {k} = {c[k]!r} "
                                 f"({Path(r.path).name}), not {settings[k]!r}: run it with its own settings, "
                                 "or name a new sweep")


def read_trials(path) -> list:
    """The trials of a sweep folder from what it holds without Ray's state: one record per
    ``trial_*`` folder (``config``, ``metrics``, ``error``, ``path``, as a Tune result has them),
    from its ``trial.json``; a folder without one is a trial that has not finished (its last
    iteration from ``curve.csv``) or, with Ray's ``error.txt``, one that failed."""
    from types import SimpleNamespace

    out = []
    for d in sorted(Path(path).glob("trial_*")):
        if not d.is_dir():
            continue
        rec = d / TRIAL_RECORD
        if rec.is_file():
            r = json.loads(rec.read_text())
            err = r.get("error")
            out.append(SimpleNamespace(config=r.get("config"), metrics=r.get("metrics") or {},
                                       error=None if err is None else RuntimeError(err), path=str(d)))
            continue
        config = json.loads((d / "params.json").read_text()) if (d / "params.json").is_file() else None
        metrics = {}
        curve = d / CURVE
        if curve.is_file():
            head, *body = curve.read_text().splitlines()
            if body:
                last = dict(zip(head.split(","), body[-1].split(",")))
                metrics = dict(iteration=int(last["iteration"]), global_step=int(last["global_step"]))
        err = d / "error.txt"
        out.append(SimpleNamespace(config=config, metrics=metrics,
                                   error=RuntimeError(err.read_text()) if err.is_file() else None, path=str(d)))
    for r in out:
        r.copy = (Path(r.path) / "prior.txt").is_file()
    best = {}
    for r in out:  # one record per (experiment, seed): runs of one sweep on several machines merge
        k = _trial_key(r)
        if k not in best or _rank(r) > _rank(best[k]):
            best[k] = r
    return sorted(best.values(), key=lambda r: str(r.path))


# ----------------------------------------------------------------------------- the driver
def _line_callback():
    """A Tune callback that prints one line per trial state change (built here so that
    importing this module does not import Ray)."""
    from ray.tune import Callback

    class Lines(Callback):
        def _say(self, trial, what):
            c = trial.config
            print(f"[sweep] {c['name']} seed {c['seed']} ({trial.trial_id}): {what}", flush=True)

        def on_trial_start(self, iteration, trials, trial, **info):
            self._say(trial, "started")

        def on_trial_restore(self, iteration, trials, trial, **info):
            self._say(trial, "restored from its checkpoint")

        def on_trial_recover(self, iteration, trials, trial, **info):
            self._say(trial, "failed, retrying from its last checkpoint")

        def on_trial_complete(self, iteration, trials, trial, **info):
            r = trial.last_result or {}
            self._say(trial, f"finished: rough {100 * r.get('eval_rough_success_rate', float('nan')):.0f} %, "
                             f"flat {100 * r.get('eval_flat_success_rate', float('nan')):.0f} % success")

        def on_trial_error(self, iteration, trials, trial, **info):
            self._say(trial, "FAILED (no retries left); the sweep goes on")

    return Lines()


def run_sweep(names, seeds, sweep_name: str, storage, cpus_per_trial: int = 2, total_steps=None, extra=(),
              eval_episodes: int = 500, eval_seed_base=None, address=None, fail=None, max_failures: int = 1,
              verbose: int = 1, eval_levels=(), extend=None) -> dict:
    """Run (or resume) the sweep ``names`` x ``seeds``; returns the summary (also written to
    ``<storage>/<sweep_name>/summary.{json,md}``).  ``fail``: {experiment name: iteration} makes
    those trials raise (to exercise retries).  ``extend``: the name of another sweep under
    ``storage`` whose trials of the same experiments and seeds this one trains on from, to
    ``total_steps`` (each trial resumes that trial's last checkpoint: its weights, optimiser,
    selection record and log)."""
    import ray
    from ray import tune

    from .rl.evaluate import EVAL_SEED_BASE

    bad = [n for n in names if n not in EXPERIMENTS]
    if bad:
        raise ValueError(f"unknown experiment(s) {bad}; known: {', '.join(EXPERIMENTS)}")
    if not names or not seeds:
        raise ValueError("a sweep needs at least one experiment and one seed")
    storage = Path(storage).resolve()
    path = storage / sweep_name
    if not ray.is_initialized():
        ray.init(address=address or os.environ.get("RAY_ADDRESS"), log_to_driver=verbose > 1,
                 include_dashboard=False, runtime_env=_runtime_env())
    fail = dict(fail or {})
    restorable = tune.Tuner.can_restore(str(path))
    trials = sorted(f"{n}:{int(s)}" for n in names for s in seeds)
    settings = json.loads(json.dumps(dict(
        total_steps=total_steps, extra=list(extra), eval_episodes=int(eval_episodes),
        eval_seed_base=int(EVAL_SEED_BASE if eval_seed_base is None else eval_seed_base),
        eval_levels=[float(d) for d in eval_levels])))
    if path.is_dir():
        check_settings(path, settings)
    grid = path / GRID_RECORD
    if restorable and grid.is_file() and json.loads(grid.read_text()).get("trials") != trials:
        # Ray's restore would run the stored grid and drop what was asked: start a new run that
        # keeps the finished trials from their records instead
        print(f"[sweep] {path}: the experiments or seeds differ from its last run's; a new run keeps "
              f"the finished trials from their records", flush=True)
        restorable = False
    # without Ray's state, the trials an earlier run finished (the records git holds) are not rerun
    prior = {} if restorable or not path.is_dir() else finished_trials(path)
    ext = {}
    if extend:
        if total_steps is None:
            raise ValueError("--extend needs --total-steps: how far to train the extended trials")
        if extend == sweep_name:
            raise ValueError("--extend: name another sweep than this one")
        # the checkpoints of the trials still to train (a finished one stands on its record)
        todo = [f"{n}:{int(s)}" for n in names for s in seeds if f"{n}:{int(s)}" not in prior]
        ext = extendable_trials(storage / extend, todo) if todo and not restorable else {}
    if prior:
        print(f"[sweep] {path}: no Ray state; {len(prior)} finished trial(s) from the trial records are kept",
              flush=True)
    space = dict(name=tune.grid_search(list(names)), seed=tune.grid_search([int(s) for s in seeds]),
                 cpus=int(cpus_per_trial), total_steps=total_steps, extra=list(extra), eval_episodes=int(eval_episodes),
                 eval_seed_base=int(EVAL_SEED_BASE if eval_seed_base is None else eval_seed_base),
                 fail_map=fail, prior=prior, eval_levels=[float(d) for d in eval_levels], extend=ext)
    trainable = tune.with_resources(trial, {"cpu": int(cpus_per_trial)})
    if restorable:
        print(f"[sweep] resuming {path} (finished trials are kept; failed ones are not rerun)", flush=True)
        tuner = tune.Tuner.restore(str(path), trainable=trainable, resume_unfinished=True, resume_errored=False)
    else:
        path.mkdir(parents=True, exist_ok=True)
        grid.write_text(json.dumps(dict(trials=trials), indent=1) + "\n")
        tuner = tune.Tuner(
            trainable, param_space=space,
            run_config=tune.RunConfig(
                name=sweep_name, storage_path=str(storage), verbose=verbose, callbacks=[_line_callback()],
                checkpoint_config=tune.CheckpointConfig(num_to_keep=1),
                failure_config=tune.FailureConfig(max_failures=max_failures)))
    grid = tuner.fit()
    write_trial_records(grid)
    # a run that kept finished trials from their records holds copies of them (no config.json,
    # no commit): summarise the folder's records, which prefer the originals and also hold the
    # trials of earlier runs outside this grid
    summary = summarise(read_trials(path) if prior else grid, sweep_name)
    _write_summary(path, summary)
    return summary


def _write_summary(path: Path, summary: dict) -> None:
    """``summary.json`` and ``summary.md`` of a sweep, beside its trial folders."""
    (path / "summary.json").write_text(json.dumps(summary, indent=1))
    (path / "summary.md").write_text(markdown(summary))


def read_sweep(sweep_name: str, storage, write: bool = True, source: str = "auto") -> dict:
    """The summary of sweep ``sweep_name`` as it stands (finished, failed and unfinished trials),
    read from its folder under ``storage`` without starting Ray or training anything; safe while
    the sweep runs.  ``source``: ``"ray"`` (Ray's state: it also knows the trials not started
    yet, and refreshes each ``trial.json``), ``"trials"`` (the trial folders' records, what git
    holds) or ``"auto"`` (Ray's state where it is there).  With ``write``, also
    ``summary.{json,md}`` (marked partial if so)."""
    if source not in ("auto", "ray", "trials"):
        raise ValueError(f"source: expected 'auto', 'ray' or 'trials', got {source!r}")
    path = Path(storage).resolve() / sweep_name
    use_ray = source == "ray"
    if source == "auto":
        try:
            from ray import tune

            use_ray = tune.Tuner.can_restore(str(path))
        except ImportError:
            use_ray = False
    if use_ray:
        from ray import tune

        if not tune.Tuner.can_restore(str(path)):
            raise ValueError(f"{path}: no Ray state of a sweep there")
        grid = tune.Tuner.restore(str(path), trainable=tune.with_resources(trial, {"cpu": 1})).get_results()
        write_trial_records(grid)
    else:
        grid = read_trials(path)
        if not grid:
            raise ValueError(f"{path}: no sweep there (run experiments/sweep.py --name {sweep_name} first)")
    summary = summarise(grid, sweep_name)
    if write:
        _write_summary(path, summary)
    return summary


def _runtime_env() -> dict:
    """Workers import taichi_quad from this checkout (an editable install already does)."""
    root = str(Path(__file__).resolve().parents[1])
    pp = os.environ.get("PYTHONPATH", "")
    return {"env_vars": {"PYTHONPATH": root + (os.pathsep + pp if pp else "")}}


def _trial_key(r):
    """(experiment, seed) of a Tune result; a trial that has not started yet has no config, so
    read them from its folder's name (Tune writes "..._name=<experiment>,seed=<seed>_<date>")."""
    if r.config:
        return r.config["name"], int(r.config["seed"])
    m = re.search(r"name=([A-Za-z0-9_]+),seed=(-?[0-9]+)", Path(str(r.path)).name)
    if m is None:
        raise ValueError(f"cannot tell the experiment and seed of trial folder {r.path}")
    return m.group(1), int(m.group(2))


def summarise(grid, sweep_name: str) -> dict:
    """Per experiment: seeds done, failed (an error after its retries) and unfinished (running,
    pending, or stopped with the driver), mean and 95 % t interval of the finished seeds'
    evaluation.  ``complete`` says whether every trial has finished or failed."""
    from .provenance import provenance

    per = {}
    for r in grid:
        name, seed = _trial_key(r)
        row = per.setdefault(name, dict(seeds=[], failed=[], unfinished=[], trials=[]))
        m = r.metrics or {}
        if r.error is not None:
            err = [ln for ln in str(r.error).strip().splitlines() if ln.strip()] or ["error"]
            row["failed"].append(dict(seed=seed, error=err[-1].strip()))
            continue
        if not m.get("done_training"):
            row["unfinished"].append(dict(seed=seed, iteration=m.get("iteration"), global_step=m.get("global_step")))
            continue
        row["seeds"].append(seed)
        row["trials"].append({k: m.get(k) for k in m if k.startswith("eval_") or k in (
            "global_step", "train_wall_s", "iteration")} | dict(seed=seed))
        obs = _trial_obstacles(r)
        if obs:
            row.setdefault("obstacles", {})[seed] = obs
        gait = _trial_gait(r)
        if gait:
            row.setdefault("gait", {})[seed] = gait
    rows = {}
    order = list(EXPERIMENTS)
    for name, row in sorted(per.items(), key=lambda kv: order.index(kv[0])):  # the registry's order
        out = dict(label=EXPERIMENTS[name][0], seeds=sorted(row["seeds"]), failed=row["failed"],
                   unfinished=sorted(row["unfinished"], key=lambda u: u["seed"]), trials=row["trials"])
        for terrain in ("rough", "flat"):
            for k in EVAL_KEYS:
                m, h, n = t_interval([t[f"eval_{terrain}_{k}"] for t in row["trials"]])
                out[f"{terrain}_{k}"] = dict(mean=m, ci95=h, n=n)
        for k in ("global_step", "train_wall_s"):
            m, h, n = t_interval([t[k] for t in row["trials"]])
            out[k] = dict(mean=m, ci95=h, n=n)
        # success and falls at each evaluated difficulty, over the seeds that have it
        keys = sorted({k.split("_")[1][1:] for t in row["trials"] for k in t if re.match(r"eval_d[^_]+_rough_", k)},
                      key=float)
        if keys:
            out["levels"] = {}
            for d in keys:
                lv = {}
                for terrain in ("rough", "flat"):
                    for k in EVAL_KEYS:
                        xs = [t[f"eval_d{d}_{terrain}_{k}"] for t in row["trials"] if f"eval_d{d}_{terrain}_{k}" in t]
                        m, h, n = t_interval(xs)
                        lv[f"{terrain}_{k}"] = dict(mean=m, ci95=h, n=n)
                out["levels"][d] = lv
        if row.get("obstacles"):
            out["obstacles"] = obstacle_summary(row["obstacles"])
        if row.get("gait"):
            out["gait"] = gait_summary(row["gait"])
        rows[name] = out
    complete = not any(r["unfinished"] for r in rows.values())
    out = dict(provenance(), sweep=sweep_name, interval="two-sided 95 % Student t over training seeds",
               complete=complete, rows=rows)
    # the code the trials ran (each trial's config.json) and the machines they ran on (trial.json),
    # which a summary read later, elsewhere, may not share
    commits = sorted({c for c in (_trial_commit(r) for r in grid) if c})
    if commits:
        out["summarised_at"] = out["commit"]
        out["commit"] = ", ".join(commits)
    machines = sorted({m for m in (_trial_machine(r) for r in grid) if m})
    if machines and machines != [out["machine"]]:
        out["summarised_on"] = out["machine"]
        out["machine"] = ", ".join(machines)
    return out


def _trial_eval(r) -> dict:
    """A finished trial's ``eval.json`` (or that of the trial an earlier run of the sweep
    finished, named in ``prior.txt``); {} where there is none."""
    d = Path(str(r.path))
    if (d / "prior.txt").is_file():
        d = d.parent / (d / "prior.txt").read_text().strip()
    try:
        return json.loads((d / "eval.json").read_text())
    except (OSError, ValueError):
        return {}


def _trial_obstacles(r):
    """{level key: pass counts, rough and flat courses merged} of a finished trial evaluated at
    ``--eval-levels``, from its ``eval.json`` (or the one of the trial an earlier run of the sweep
    finished, ``prior.txt``); None where there is none (older sweeps, no levels)."""
    from .analysis.anticipation import merge_pass_counts

    ev = _trial_eval(r)
    levels = ev.get("levels") or {}
    out = {k: merge_pass_counts([lv[t]["obstacles"] for t in ("rough", "flat")]) for k, lv in levels.items()
           if all("obstacles" in lv.get(t, {}) for t in ("rough", "flat"))}
    return out or None


GAIT_ROW_KEYS = ("stride_cv_median", "duty_mean_median", "speed_median", "froude_median", "cost_of_transport_median",
                 "at_limit_max_median", "dominant_share")


def _trial_gait(r):
    """{terrain: gait summary} of a finished trial's test courses (its ``eval.json``; the gait
    block every evaluation carries, :func:`taichi_quad.analysis.gait.batch_gait`), or None."""
    ev = _trial_eval(r)
    out = {t: ev[t]["gait"] for t in ("rough", "flat") if isinstance(ev.get(t), dict) and ev[t].get("gait")}
    return out or None


def gait_summary(per_seed: dict) -> dict:
    """One experiment's gait over its seeds ({seed: {terrain: gait summary}}): per terrain, the
    mean and t interval over seeds of each of :data:`GAIT_ROW_KEYS`, the most common dominant
    gait over seeds and how many seeds had it, and per seed its dominant gait."""
    out = {}
    for t in ("rough", "flat"):
        rows = {s: g[t] for s, g in per_seed.items() if t in g and g[t].get("episodes")}
        if not rows:
            continue
        o = {}
        for k in GAIT_ROW_KEYS:
            m, h, n = t_interval([g[k] for g in rows.values() if g.get(k) is not None])
            o[k] = dict(mean=m, ci95=h, n=n)
        names = [g["dominant_gait"] for g in rows.values()]
        top = max(sorted(set(names)), key=names.count)  # a tie goes to the first name alphabetically
        o.update(dominant_gait=top, seeds_with_it=names.count(top), per_seed={str(s): g["dominant_gait"] for s, g in rows.items()})
        out[t] = o
    return out


def obstacle_summary(per_seed: dict) -> dict:
    """The per-obstacle pass counts of one experiment's seeds ({seed: {level: counts}}):
    ``levels`` {level: counts over seeds}, ``seeds`` {seed: counts over levels}, ``all``."""
    from .analysis.anticipation import merge_pass_counts

    keys = sorted({k for lv in per_seed.values() for k in lv}, key=float)
    return dict(levels={k: merge_pass_counts([lv[k] for lv in per_seed.values() if k in lv]) for k in keys},
                seeds={str(s): merge_pass_counts(list(lv.values())) for s, lv in sorted(per_seed.items())},
                all=merge_pass_counts([c for lv in per_seed.values() for c in lv.values()]))


def _trial_commit(r):
    """The short commit a finished trial trained at (from its ``config.json``), or None."""
    try:
        return json.loads((Path(str(r.path)) / "config.json").read_text())["git_commit"][:7]
    except (OSError, ValueError, KeyError, TypeError):
        return None


def status_note(r: dict) -> str:
    """" (1 failed, 2 unfinished)" for a summary row, "" when every trial finished."""
    parts = [f"{len(r[k])} {k}" for k in ("failed", "unfinished") if r.get(k)]
    return f" ({', '.join(parts)})" if parts else ""


def stat(d, digits: int = 2, scale: float = 1.0) -> str:
    """A summary statistic ``{mean, ci95}`` as "mean ± half-width" times ``scale`` ("-" if
    none; no ± where the half-width is None, for one seed)."""
    if d["mean"] is None:
        return "-"
    return f"{scale * d['mean']:.{digits}f}" + ("" if d["ci95"] is None else f" ± {scale * d['ci95']:.{digits}f}")


def pct(d) -> str:
    """A summary statistic ``{mean, ci95}`` of a rate as "mean ± half-width" in percent ("-" if none)."""
    return stat(d, 1, 100.0)


def markdown(summary: dict) -> str:
    partial = "" if summary.get("complete", True) else (
        " **Partial: some trials have not finished; their seeds are left out of the means.**")
    lines = [f"Sweep `{summary['sweep']}`: mean over seeds ± half-width of the {summary['interval']} interval; "
             f"machine {summary['machine']}, commit {summary['commit']}.{partial}", "",
             "| experiment | seeds | rough success % | rough falls % | flat success % | flat falls % | speed m/s | "
             "env steps | wall clock per trial |", "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for name, r in summary["rows"].items():
        sp = r["rough_mean_speed"]
        speed = "-" if sp["mean"] is None else f"{sp['mean']:.2f}"
        gs, wall = r["global_step"]["mean"], r["train_wall_s"]["mean"]
        steps = "-" if gs is None else f"{gs / 1e6:.2f} M"
        minutes = "-" if wall is None else f"{wall / 60:.1f} min"
        lines.append(f"| {r['label']} (`{name}`) | {len(r['seeds'])}{status_note(r)} | {pct(r['rough_success_rate'])} | "
                     f"{pct(r['rough_fall_rate'])} | {pct(r['flat_success_rate'])} | {pct(r['flat_fall_rate'])} | "
                     f"{speed} | {steps} | {minutes} |")
    lines += levels_markdown(summary) + obstacles_markdown(summary)
    return "\n".join(lines) + "\n"


def levels_markdown(summary: dict, terrains=("rough", "flat")) -> list:
    """The per-difficulty tables of a summary whose trials were evaluated at ``--eval-levels``
    (success % / falls %, mean ± t half-width per level; one table per terrain of ``terrains``),
    as lines; [] without levels.  A row's ``name`` key, where present, is what its code cell
    shows (the rows of several sweeps, keyed apart)."""
    keys = sorted({d for r in summary["rows"].values() for d in (r.get("levels") or {})}, key=float)
    if not keys:
        return []
    lines = []
    for terrain in terrains:
        lines += ["", f"Success against difficulty ({terrain} courses; success % / falls %):", "",
                  "| experiment | seeds | env steps | " + " | ".join(f"d = {d}" for d in keys) + " |",
                  "|---|---:|---:|" + "---:|" * len(keys)]
        for name, r in summary["rows"].items():
            lv = r.get("levels") or {}
            cells = [f"{pct(lv[d][f'{terrain}_success_rate'])} / {pct(lv[d][f'{terrain}_fall_rate'])}" if d in lv else "-"
                     for d in keys]
            gs = (r.get("global_step") or {}).get("mean")
            steps = "-" if gs is None else f"{gs / 1e6:.0f} M"
            lines.append(f"| {r['label']} (`{r.get('name', name)}`) | {len(r['seeds'])}{status_note(r)} | {steps} | "
                         + " | ".join(cells) + " |")
    return lines


def gait_markdown(summary: dict, terrain: str = "rough") -> list:
    """The gait of each experiment on ``terrain``'s test courses (its rows' ``gait`` block,
    :func:`gait_summary`): per seed the medians over its episodes, mean over seeds ± t
    half-width (no ± for one seed), and the dominant gait over seeds, as lines; [] without."""
    rows = {n: r for n, r in summary["rows"].items() if (r.get("gait") or {}).get(terrain)}
    if not rows:
        return []

    lines = ["", f"Gait on the {terrain} test courses (per seed the median over its episodes; mean over seeds, "
                 "± the 95 % t half-width where there are 2 or more):", "",
             "| experiment | seeds | speed m/s | Froude | stride CV | duty factor | cost of transport | "
             "worst joint at a limit % | dominant gait (seeds with it) | its share of episodes % |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---|---:|"]
    for name, r in rows.items():
        g = r["gait"][terrain]
        lines.append(f"| {r['label']} (`{r.get('name', name)}`) | {len(r['seeds'])}{status_note(r)} | "
                     f"{stat(g['speed_median'])} | {stat(g['froude_median'])} | {stat(g['stride_cv_median'])} | "
                     f"{stat(g['duty_mean_median'])} | {stat(g['cost_of_transport_median'])} | "
                     f"{stat(g['at_limit_max_median'], 0, 100)} | {g['dominant_gait']} ({g['seeds_with_it']}) | "
                     f"{stat(g['dominant_share'], 0, 100)} |")
    return lines


OBSTACLE_TABLE_EDGES = dict(gap=(0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0), stump=(0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 7.0))


def obstacles_markdown(summary: dict) -> list:
    """Per kind of obstacle, pass % per size bin (every difficulty's test courses pooled): mean
    over seeds ± t half-width, and the obstacles met, as lines; [] without per-obstacle counts."""
    from .analysis.anticipation import seed_pass_rates

    rows = {n: r for n, r in summary["rows"].items() if (r.get("obstacles") or {}).get("seeds")}
    if not rows:
        return []
    lines = []
    for kind, what in (("gap", "gap width"), ("stump", "stump height")):
        edges = OBSTACLE_TABLE_EDGES[kind]
        lines += ["", f"Passed % of the {kind}s met, by {what} (all difficulties pooled; mean over seeds ± 95 % t "
                      f"half-width, obstacles met in brackets; without ± where fewer than 2 seeds met 10 there: the pooled rate):", "",
                  "| experiment | " + " | ".join(f"{a:g}-{b:g} m" for a, b in zip(edges[:-1], edges[1:])) + " |",
                  "|---|" + "---:|" * (len(edges) - 1)]
        for name, r in rows.items():
            cells = []
            for b in seed_pass_rates(r["obstacles"]["seeds"], kind, edges):
                if b["met"] == 0:
                    cells.append("")
                else:
                    v = pct(dict(mean=b["rate"], ci95=None)) if b["mean"] is None else \
                        pct(dict(mean=b["mean"], ci95=b["ci95"]))
                    cells.append(f"{v} ({b['met']})")
            lines.append(f"| {r['label']} (`{name}`) | " + " | ".join(cells) + " |")
    return lines


def expand_names(names) -> list:
    """Experiment names with shell-style patterns (``'gait_*'``) expanded in the registry's
    order; a pattern that matches nothing stays (and is refused as unknown)."""
    import fnmatch

    out = []
    for n in names:
        hits = [e for e in EXPERIMENTS if fnmatch.fnmatchcase(e, n)] if any(c in n for c in "*?[") else [n]
        out += [h for h in (hits or [n]) if h not in out]
    return out


def main(argv=None):
    import argparse

    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("names", nargs="*", help="experiments, or patterns of them ('gait_*'; default: the Table 1 rows); "
                                             "--list shows them")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--name", default="table1", help="sweep name: its folder under --storage")
    ap.add_argument("--storage", default="experiments/sweeps",
                    help="where trials and the summary go; on a cluster a path every node sees")
    ap.add_argument("--address", default=None, help="join a running Ray cluster ('auto', or host:port); "
                                                    "default: RAY_ADDRESS, else an embedded local cluster")
    ap.add_argument("--cpus-per-trial", type=int, default=2)
    ap.add_argument("--total-steps", type=int, default=None, help="override every experiment's training length")
    ap.add_argument("--eval-episodes", type=int, default=500, help="test courses per terrain per trial (and per level)")
    ap.add_argument("--eval-levels", type=float, nargs="*", default=[],
                    help="also evaluate every trial on its course family at these difficulties (e.g. 0 0.2 ... 1.2)")
    ap.add_argument("--ppo", default="", help="more rl/ppo.py flags for every trial, e.g. '--envs 64'")
    ap.add_argument("--course", default="", help="train and evaluate every trial on this course preset "
                                                 "(default, challenging) instead of its experiment's own")
    ap.add_argument("--extend", default=None, metavar="SWEEP",
                    help="train on from the finished trials of sweep SWEEP (same storage, experiments and seeds; "
                         "their checkpoints on this machine) to --total-steps, then evaluate as usual")
    ap.add_argument("--list", action="store_true")
    ap.add_argument("--summarise", action="store_true",
                    help="train nothing: write the summary of sweep --name as it stands (e.g. while it runs, or after "
                         "it was stopped), its unfinished trials named")
    args = ap.parse_args(argv)
    if args.list:
        for n, (label, fl, *_r) in EXPERIMENTS.items():
            print(f"{n:24s} {label}: {fl}")
        return 0
    if args.summarise:
        try:
            s = read_sweep(args.name, args.storage)
        except ValueError as exc:
            ap.error(str(exc))
        print(markdown(s))
        for name, r in s["rows"].items():
            for u in r["unfinished"]:
                at = "not started" if u["iteration"] is None else f"iteration {u['iteration']}, {u['global_step']} steps"
                print(f"unfinished: {name} seed {u['seed']} ({at})")
        print(f"wrote {Path(args.storage) / args.name / 'summary.md'}", file=sys.stderr)
        return 0
    names = args.names or ["baseline", "exp1_static_vxvy2", "exp2_static_vxvy5", "exp3_static_vxvy4", "exp4_static_vx4",
                           "exp5_drs", "blind_drs"]
    names = expand_names(names)
    import shlex

    try:
        extra = shlex.split(args.ppo)
        if args.course:
            from .courses import course_config

            course_config(args.course)  # a clear error for an unknown preset
            extra += ["--course", args.course]
        bad = [d for d in args.eval_levels if not (math.isfinite(d) and d >= 0)]
        if bad:
            raise ValueError(f"--eval-levels: difficulties must be finite and >= 0, got {bad}")
        s = run_sweep(names, args.seeds, args.name, args.storage, args.cpus_per_trial, args.total_steps,
                      extra, args.eval_episodes, address=args.address, eval_levels=args.eval_levels,
                      extend=args.extend)
    except ValueError as exc:
        ap.error(str(exc))
    print(markdown(s))
    print(f"wrote {Path(args.storage) / args.name / 'summary.md'}", file=sys.stderr)
    return 0
