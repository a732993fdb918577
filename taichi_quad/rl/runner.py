"""The training loop (rsl_rl's runner): collect a rollout, update, log, checkpoint; and the
``python rl/ppo.py`` entry point.

A run folder ``runs/<name>/`` gets ``config.json`` (full config and git commit),
``metrics.jsonl`` (one line per iteration), TensorBoard event files and ``checkpoints/``
(every ``--checkpoint-every`` iterations, at the end and on Ctrl-C; with ``--select-every``,
``best.pt``: the best on the selection courses, :mod:`~taichi_quad.rl.selection`).  Observation
normalisation uses running statistics (saved in checkpoints); truncated episodes are
bootstrapped from V(final_obs).
"""
import dataclasses
import json
import math
import os
import random
import signal
import time
from pathlib import Path

import numpy as np
import torch

from ..provenance import cpu_times, git_commit, steal_fraction
from .algorithm import PPO
from .checkpoint import find_resumable, load_checkpoint, save_checkpoint
from .cli import parse_config
from .config import PPOConfig
from .env import make_env
from .networks import ActorCritic, RunningNorm
from .storage import RolloutStorage
from .threads import default_threads, torch_threads


def process_start_time() -> float:
    """Wall-clock time (s since the epoch) at which this process started (Linux: from /proc,
    so interpreter start-up and imports count); elsewhere the first call's time."""
    global _T_FALLBACK
    try:
        ticks = int(Path("/proc/self/stat").read_text().rsplit(")", 1)[1].split()[19])
        btime = next(int(line.split()[1]) for line in Path("/proc/stat").read_text().splitlines()
                     if line.startswith("btime"))
        return btime + ticks / os.sysconf("SC_CLK_TCK")
    except Exception:
        return _T_FALLBACK


_T_FALLBACK = time.time()
_T_PROCESS = process_start_time()  # wall-clock origin of this process (metrics' wall_s counts from here)


class Trainer:
    """PPO on the env ``cfg`` names: :meth:`collect` a rollout, :meth:`update`, :meth:`train`."""

    def __init__(self, cfg: PPOConfig):
        self.cfg = cfg
        self.resumed = None
        if cfg.resume:
            cfg.resume = str(find_resumable(cfg.resume))
            self.resumed = load_checkpoint(cfg.resume, cfg)
        random.seed(cfg.seed)
        np.random.seed(cfg.seed)
        torch.manual_seed(cfg.seed)
        # the update's matmuls use torch_threads; the rollout's small forward passes between
        # Taichi kernels use collect_threads (1 by default: docs/throughput.md, "Torch threads")
        self.update_threads = cfg.torch_threads or default_threads()
        self.collect_threads = cfg.collect_threads or default_threads()
        torch.set_num_threads(self.update_threads)
        self.env = make_env(cfg)
        self.obs_dim = int(np.prod(self.env.single_observation_space.shape))
        self.act_dim = int(np.prod(self.env.single_action_space.shape))
        self.model = ActorCritic(self.obs_dim, self.act_dim, cfg.hidden, cfg.state_dependent_std, cfg.init_log_std)
        self.alg = PPO(self.model, cfg)
        self.norm = RunningNorm(self.obs_dim, cfg.obs_clip) if cfg.obs_norm else None
        self.iteration = 0
        self.global_step = 0
        self.wall_offset = 0.0  # wall-clock seconds of the runs this one resumes
        self.ep_window = dict(returns=[], lengths=[], success=[], fell=[])
        self.selector = None
        if cfg.select_every > 0:
            from .selection import Selector

            self.selector = Selector(cfg)
        self.obs, _ = self.env.reset(seed=cfg.seed)
        if self.resumed is not None:
            self._restore(self.resumed)

    @property
    def policy_model(self) -> ActorCritic:
        """The networks that act when this run's policy is evaluated or exported."""
        return self.model

    @property
    def lr(self) -> float:
        return self.alg.lr

    @property
    def kl_coeff(self) -> float:
        return self.alg.kl_coeff

    @property
    def progress(self) -> float:
        """How far the run is, 0 .. 1 of ``total_steps`` (the schedules' clock)."""
        return min(1.0, self.global_step / self.cfg.total_steps)

    def _restore(self, d):
        self.model.load_state_dict(d["model"])
        self.alg.load_state_dict(d)
        if self.norm is not None:
            self.norm.load_state_dict(d["obs_norm"])
        self.iteration, self.global_step = d["iteration"], d["global_step"]
        self.wall_offset = d.get("wall_s", 0.0)
        torch.set_rng_state(d["rng"]["torch"])
        np.random.set_state(d["rng"]["numpy"])
        random.setstate(d["rng"]["python"])
        if d["env_state"] is not None and hasattr(self.env, "set_state_dict"):
            self.env.set_state_dict(d["env_state"])
            self.obs = d["obs"]
        self.ep_window = d["episode_stats"]
        if self.selector is not None:
            self.selector.load_state_dict(d.get("selection"))

    def wall_s(self) -> float:
        """Wall-clock seconds of training so far: from this process's start (imports, Taichi
        compilation included) plus those of the runs it resumes."""
        return self.wall_offset + time.time() - _T_PROCESS

    # ------------------------------------------------------------------
    def _norm_obs(self, obs):
        return self.norm(obs) if self.norm is not None else obs.astype(np.float32)

    def collect(self):
        """One rollout of ``steps_per_env`` steps of every env; returns (storage, mean reward terms).
        Runs with ``collect_threads`` torch threads.

        V of the state after step t is V of step t + 1's observation (the normaliser and the
        networks do not change within a rollout), so it is not computed twice: one value pass
        per step, plus one for the states where an episode ended (``final_obs``) and one after
        the last step."""
        with torch_threads(self.collect_threads):
            return self._collect()

    def _collect(self):
        cfg = self.cfg
        T, N = cfg.steps_per_env, cfg.envs
        buf = RolloutStorage(T, N, self.obs_dim, self.act_dim)
        raw_obs = []
        raw_rew = []  # mean raw reward per step, for the log
        terms = {}
        o = torch.as_tensor(self._norm_obs(self.obs))
        with torch.no_grad():
            v = self.model.value(o)
        final = []  # (t, done rows, V(final_obs) of those rows)
        for t in range(T):
            raw_obs.append(self.obs)
            with torch.no_grad():
                a, logp, mu, log_std = self.model.act(o)
            nobs, r, term, trunc, info = self.env.step(a.numpy())
            done = term | trunc
            if done.any():
                if "final_obs" in info:
                    fo = info["final_obs"]
                    mask = info["_final_obs"]
                    rows = np.nonzero(mask)[0]
                    fin = np.stack(fo[mask]) if fo.dtype == object else fo[mask]
                    with torch.no_grad():
                        final.append((t, torch.as_tensor(rows), self.model.value(torch.as_tensor(self._norm_obs(fin)))))
                self._record_episodes(info, done)
            o_next = torch.as_tensor(self._norm_obs(nobs))
            with torch.no_grad():
                v_next = self.model.value(o_next)
            raw_rew.append(float(np.mean(r)))
            r = np.asarray(r, np.float64)
            buf.insert(t, obs=o, act=a, logp=logp, val=v, rew=torch.as_tensor(r, dtype=torch.float32), next_val=v_next,
                       term=torch.as_tensor(term, dtype=torch.float32), trunc=torch.as_tensor(trunc, dtype=torch.float32),
                       mu=mu, log_std=log_std)
            for k, val in info.items():
                if k.startswith(("reward_", "curriculum_")):
                    terms.setdefault(k, []).append(float(np.mean(val)))
            self.obs = nobs
            o, v = o_next, v_next
        for t, rows, vf in final:  # where an episode ended, V(final_obs), not V(the reset's obs)
            buf["next_val"][t, rows] = vf
        if self.norm is not None:
            self.norm.update(np.concatenate(raw_obs))
        self.global_step += T * N
        terms = {k: float(np.mean(v)) for k, v in terms.items()}
        terms["reward_per_step"] = float(np.mean(raw_rew))
        return buf, terms

    def _record_episodes(self, info, mask):
        fi = info.get("final_info", {})
        w = self.ep_window
        if "episode_return" in fi:
            w["returns"] += list(np.asarray(fi["episode_return"])[mask])
            w["lengths"] += list(np.asarray(fi["episode_length"])[mask])
            w["success"] += list(np.asarray(fi["success"])[mask].astype(float))
            w["fell"] += list(np.asarray(fi["fell"])[mask].astype(float))
        elif "episode" in info:
            ep, m = info["episode"], info["_episode"]
            w["returns"] += list(np.asarray(ep["r"])[m])
            w["lengths"] += list(np.asarray(ep["l"])[m])
        for k in w:
            w[k] = w[k][-200:]

    def update(self, buf: RolloutStorage) -> dict:
        return self.alg.update(buf.flat(self.cfg.gamma, self.cfg.lam), self.iteration)

    # ------------------------------------------------------------------
    def train(self, run_dir: Path, callback=None):
        """Train to ``cfg.total_steps`` writing ``run_dir``; returns the last checkpoint's path.
        ``callback(trainer, metrics, checkpoint)``, if given, runs after every iteration with
        that iteration's metrics row and the checkpoint just written (None if none was): the
        hook a sweep uses to report progress."""
        cfg = self.cfg
        from torch.utils.tensorboard import SummaryWriter

        if self.resumed is None:
            check_fresh_run_dir(run_dir)
        run_dir.mkdir(parents=True, exist_ok=True)
        (run_dir / "config.json").write_text(json.dumps(dict(config=dataclasses.asdict(cfg),
                                                             git_commit=git_commit(short=False),
                                                             started=time.strftime("%Y-%m-%d %H:%M:%S")), indent=1))
        # a resumed run continues the log of its checkpoint: rows past the checkpoint's iteration
        # (written before a crash) and a torn last line are dropped, TensorBoard events too
        if self.resumed is not None:
            reconcile_metrics(run_dir / "metrics.jsonl", self.iteration)
            writer = SummaryWriter(str(run_dir), purge_step=self.global_step + 1)
        else:
            writer = SummaryWriter(str(run_dir))
        metrics_f = open(run_dir / "metrics.jsonl", "a")
        ckpt_dir = run_dir / "checkpoints"
        per_iter = cfg.steps_per_env * cfg.envs
        n_iter = math.ceil(cfg.total_steps / per_iter)
        bar = None
        if cfg.progress:
            from tqdm import tqdm

            bar = tqdm(total=n_iter, initial=self.iteration, unit="it", dynamic_ncols=True)
        interrupted = {"flag": False}

        def on_sigint(signum, frame):
            interrupted["flag"] = True

        import threading

        main_thread = threading.current_thread() is threading.main_thread()  # not so in a Ray Tune trial
        old = signal.signal(signal.SIGINT, on_sigint) if main_thread else None
        t_start = time.time()
        try:
            while self.iteration < n_iter and not interrupted["flag"]:
                t0 = time.perf_counter()
                c0 = cpu_times()
                buf, terms = self.collect()
                t1 = time.perf_counter()
                st = self.update(buf)
                t2 = time.perf_counter()
                self.iteration += 1
                sel = {}
                if self.selector is not None and self.iteration % cfg.select_every == 0:
                    # before this iteration's row and checkpoints, so that both include the result
                    # (and its time: wall_s below is when this iteration's best was known)
                    sel = self.selector.evaluate(self.policy_model, self.norm, self.iteration, threads=self.collect_threads)
                w = self.ep_window
                m = dict(iteration=self.iteration, global_step=self.global_step, wall_s=self.wall_s(),
                         collect_s=t1 - t0, update_s=t2 - t1, steps_per_s=per_iter / (t2 - t0),
                         cpu_steal=steal_fraction(c0),
                         lr=self.lr, kl_coeff=self.kl_coeff,
                         episode_return=float(np.mean(w["returns"])) if w["returns"] else None,
                         episode_length=float(np.mean(w["lengths"])) if w["lengths"] else None,
                         success_rate=float(np.mean(w["success"])) if w["success"] else None,
                         fall_rate=float(np.mean(w["fell"])) if w["fell"] else None, **st, **terms, **sel)
                metrics_f.write(json.dumps(m) + "\n")
                metrics_f.flush()
                os.fsync(metrics_f.fileno())
                for k, v in m.items():
                    if isinstance(v, (int, float)) and v is not None and k != "iteration":
                        writer.add_scalar(k, v, self.global_step)
                if bar is not None:
                    bar.update(1)
                    ret, succ = m["episode_return"], m["success_rate"]  # None until an episode has ended
                    bar.set_postfix(sps=f"{m['steps_per_s']:.0f}", ret="-" if ret is None else f"{ret:.1f}",
                                    succ="-" if succ is None else f"{succ:.2f}")
                ck = None
                new_best = sel.get("new_best", False)
                if self.iteration % cfg.checkpoint_every == 0 or new_best:  # a best always has its iter_ file
                    save_checkpoint(ckpt_dir / f"iter_{self.iteration:05d}.pt", self)
                    ck = save_checkpoint(ckpt_dir / "last.pt", self)
                if new_best:
                    save_checkpoint(ckpt_dir / "best.pt", self)
                if callback is not None:
                    callback(self, m, ck)
        finally:
            if main_thread:
                signal.signal(signal.SIGINT, old)
            save_checkpoint(ckpt_dir / "last.pt", self)
            metrics_f.close()
            writer.close()
            if bar is not None:
                bar.close()
        msg = "interrupted: " if interrupted["flag"] else ""
        print(f"{msg}{self.iteration} iterations, {self.global_step} env steps in {time.time() - t_start:.0f} s; "
              f"checkpoint {ckpt_dir / 'last.pt'}")
        if self.selector is not None and self.selector.best is not None:
            b = self.selector.best
            print(f"best on the selection courses: iteration {b['iteration']} ({100 * b['rough_success_rate']:.1f} % "
                  f"rough, {100 * b['flat_success_rate']:.1f} % flat of {self.selector.episodes} each): "
                  f"{ckpt_dir / 'best.pt'}")
        return ckpt_dir / "last.pt"


def reconcile_metrics(path: Path, iteration: int) -> int:
    """Make ``metrics.jsonl`` end at ``iteration`` (the checkpoint a run resumes from): keep
    the complete rows with iteration <= it, one per iteration (the last one written), in order;
    drop a torn last line and rows a killed run wrote after its checkpoint.  Rewritten
    atomically.  Returns the number of lines dropped."""
    if not path.is_file():
        return 0
    rows, dropped = {}, 0
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
            it = int(r["iteration"])
        except (ValueError, KeyError, TypeError):
            dropped += 1
            continue
        if it > iteration:
            dropped += 1
            continue
        dropped += it in rows
        rows[it] = line
    if dropped:
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text("".join(rows[k] + "\n" for k in sorted(rows)))
        os.replace(tmp, path)
        print(f"resume: {path} now ends at iteration {iteration} ({dropped} line(s) after the checkpoint or torn "
              "dropped)")
    return dropped


def check_fresh_run_dir(run_dir: Path) -> None:
    """Raise FileExistsError if ``run_dir`` already holds a training run (its ``metrics.jsonl``
    or checkpoints): a new run there would append to that log and overwrite those checkpoints."""
    run_dir = Path(run_dir)
    held = ["metrics.jsonl"] if (run_dir / "metrics.jsonl").is_file() else []
    held += sorted(p.name for p in (run_dir / "checkpoints").glob("*.pt"))[:3]
    if held:
        raise FileExistsError(f"{run_dir} already holds a training run ({', '.join(held)}, ...); continue it with "
                              f"--resume {run_dir}, or start a new one under another --run-name or --out-dir")


def run_dir_for(cfg: PPOConfig) -> Path:
    """``runs/<name>/``: the resumed checkpoint's run, or a new one named by the config and time."""
    if cfg.resume:
        return find_resumable(cfg.resume).resolve().parent.parent
    name = cfg.run_name or f"{cfg.env_id.replace('/', '_')}_{cfg.preset}_{time.strftime('%Y%m%d-%H%M%S')}"
    return Path(cfg.out_dir) / name


def main(argv=None, description: str = ""):
    cfg = parse_config(argv, description)
    if cfg.is_taichi_quad:
        from ..runtime import init

        init(cfg.arch)  # the entry point owns ti.init (--arch cpu|gpu)
    run_dir = run_dir_for(cfg)
    if not cfg.resume:
        try:
            check_fresh_run_dir(run_dir)  # before the env is built and its kernels compile
        except FileExistsError as exc:
            raise SystemExit(f"error: {exc}") from None
    trainer = Trainer(cfg)
    trainer.train(run_dir)
