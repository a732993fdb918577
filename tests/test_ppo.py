"""PPO pieces: GAE worked example, KL adaptation, value clamp, a tiny env PPO must solve,
checkpoints (exact resume, bad files), and subprocess runs of rl/ppo.py and rl/evaluate.py."""
import copy
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import taichi_quad as tq
import taichi_quad.rl as ppo

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.usefixtures("f32")


def test_gae_worked_example_with_termination_and_truncation():
    # one env, 4 steps: step 1 terminates, step 3 is truncated (bootstrap from V(final_obs) = 5)
    g, lam = 0.9, 0.5
    r = torch.tensor([[1.0], [2.0], [0.5], [1.0]])
    v = torch.tensor([[0.5], [1.0], [2.0], [3.0]])
    nv = torch.tensor([[1.0], [9.0], [3.0], [5.0]])  # V of the state after each step
    term = torch.tensor([[0.0], [1.0], [0.0], [0.0]])
    trunc = torch.tensor([[0.0], [0.0], [0.0], [1.0]])
    adv, ret = ppo.gae(r, v, nv, term, trunc, g, lam)
    d3 = 1.0 + 0.9 * 5.0 - 3.0  # truncated: bootstrap, no recursion past it
    d2 = 0.5 + 0.9 * 3.0 - 2.0
    d1 = 2.0 - 1.0  # terminated: no bootstrap
    d0 = 1.0 + 0.9 * 1.0 - 0.5
    expected = [d0 + g * lam * d1, d1, d2 + g * lam * d3, d3]
    assert torch.allclose(adv[:, 0], torch.tensor(expected))
    assert torch.allclose(ret, adv + v)


def test_kl_coeff_and_lr_adaptation():
    assert ppo.adapt_kl_coeff(1.0, 0.03, 0.01) == 1.5
    assert ppo.adapt_kl_coeff(1.0, 0.004, 0.01) == 0.5
    assert ppo.adapt_kl_coeff(1.0, 0.01, 0.01) == 1.0
    assert ppo.adapt_lr(1e-3, 0.05, 0.01) == pytest.approx(1e-3 / 1.5)
    assert ppo.adapt_lr(1e-3, 0.001, 0.01) == pytest.approx(1.5e-3)
    assert ppo.adapt_lr(1e-5, 1.0, 0.01) == 1e-5  # floor


def test_value_loss_clamp_zeroes_gradient_beyond_clip():
    v = torch.tensor([0.0, 0.0], requires_grad=True)
    target = torch.tensor([1.0, 10.0])  # squared errors 1 and 100
    loss = ppo.value_loss(v, target, vf_clip=10.0)
    assert loss.item() == pytest.approx((1.0 + 10.0) / 2)
    loss.backward()
    assert v.grad[0].item() == pytest.approx(-1.0) and v.grad[1].item() == 0.0
    assert ppo.value_loss(v.detach(), target, 0.0).item() == pytest.approx(50.5)


def test_gaussian_kl_is_zero_for_equal_and_positive_otherwise():
    mu, ls = torch.zeros(3, 2), torch.zeros(3, 2)
    assert torch.allclose(ppo.gaussian_kl(mu, ls, mu, ls), torch.zeros(3))
    assert (ppo.gaussian_kl(mu, ls, mu + 0.5, ls - 0.2) > 0).all()


class TinyTarget(gym.Env):
    """Observe a target t in [-1, 1]; the action should equal it; one step per episode."""

    observation_space = gym.spaces.Box(-1, 1, (1,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = self.np_random.uniform(-1, 1, 1).astype(np.float32)
        return self.t.copy(), {}

    def step(self, a):
        r = -float((np.clip(a[0], -2, 2) - self.t[0]) ** 2)
        obs, _ = self.reset()
        return obs, r, True, False, {}


gym.register("TinyTarget-v0", entry_point=TinyTarget)


def test_ppo_solves_a_tiny_env_quickly(tmp_path):
    cfg = ppo.PPOConfig(env_id="TinyTarget-v0", envs=16, rollout_steps=16, total_steps=40_000, lr=3e-3,
                        lr_schedule="fixed", ent_coef=0.0, progress=False, out_dir=str(tmp_path), run_name="tiny",
                        hidden=(32, 32), checkpoint_every=1000)
    # "within a minute" is the 40k-step budget (~6 s alone on the 2-core box); wall-clock is
    # not asserted because these machines are shared
    tr = ppo.Trainer(cfg)
    tr.train(tmp_path / "tiny")
    # deterministic policy: squared error far below a random policy's (~0.67 for uniform a)
    obs = np.linspace(-1, 1, 41, dtype=np.float32)[:, None]
    with torch.no_grad():
        a, *_ = tr.model.act(torch.as_tensor(tr.norm(obs)), deterministic=True)
    mse = float(((a.numpy() - obs) ** 2).mean())
    assert mse < 0.02, mse
    lines = (tmp_path / "tiny" / "metrics.jsonl").read_text().splitlines()
    assert json.loads(lines[-1])["episode_return"] > -0.05


class Countdown(gym.Env):
    """obs = [steps left, a random number]; episodes of 1-4 steps end by termination (odd
    lengths) or truncation (even), so a rollout has both kinds of boundaries."""

    observation_space = gym.spaces.Box(-10, 10, (2,), np.float32)
    action_space = gym.spaces.Box(-1, 1, (1,), np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.left = int(self.np_random.integers(1, 5))
        self.odd = self.left % 2 == 1
        return self._obs(), {}

    def _obs(self):
        return np.array([self.left, self.np_random.normal()], np.float32)

    def step(self, a):
        self.left -= 1
        end = self.left == 0
        return self._obs(), float(a[0]), end and self.odd, end and not self.odd, {}


gym.register("Countdown-v0", entry_point=Countdown)


def _record_steps(tr):
    """Make ``tr.env.step`` append what it returns to a list; returns (that list, the original step)."""
    seen = []
    step = tr.env.step

    def recording_step(a):
        out = step(a)
        seen.append(out)
        return out

    tr.env.step = recording_step
    return seen, step


def test_collect_next_values_are_values_of_the_true_next_states(tmp_path):
    """The rollout reuses step t + 1's value as V of the state after step t; where an episode
    ended it must be V(final_obs) instead.  Checked against V recomputed from what the env
    returned at each step."""
    cfg = ppo.PPOConfig(env_id="Countdown-v0", envs=6, rollout_steps=10, total_steps=60, progress=False,
                        out_dir=str(tmp_path), run_name="cd", hidden=(16, 16), obs_norm=True)
    tr = ppo.Trainer(cfg)
    tr.norm.update(np.random.default_rng(0).normal(size=(50, 2)))  # a non-trivial normaliser
    seen, _step = _record_steps(tr)
    norm = copy.deepcopy(tr.norm)  # collect() updates the normaliser after the rollout
    buf, _ = tr.collect()
    ends = 0
    with torch.no_grad():
        for t, (nobs, _r, term, trunc, info) in enumerate(seen):
            nxt = nobs.copy()
            done = term | trunc
            ends += int(done.sum())
            if done.any():
                nxt[info["_final_obs"]] = np.stack(info["final_obs"][info["_final_obs"]])
            expected = tr.model.value(torch.as_tensor(norm(nxt)))
            assert torch.allclose(buf["next_val"][t], expected, atol=1e-6), t
            if t + 1 < len(seen):  # and the value stored for step t + 1 is V of the obs it saw
                assert torch.allclose(buf["val"][t + 1], tr.model.value(torch.as_tensor(norm(nobs))), atol=1e-6)
    assert ends > 5 and bool(buf["term"].any()) and bool(buf["trunc"].any())


def test_rollout_and_update_run_on_their_own_torch_thread_counts(tmp_path):
    """collect() steps the env with ``collect_threads`` torch threads and restores the update's
    count (``torch_threads``) afterwards; 0 means min(2, CPUs)."""
    cfg = ppo.PPOConfig(env_id="Countdown-v0", envs=4, rollout_steps=3, total_steps=12, progress=False,
                        out_dir=str(tmp_path), run_name="th", hidden=(8, 8), collect_threads=1, torch_threads=2)
    tr = ppo.Trainer(cfg)
    assert torch.get_num_threads() == 2
    during = []
    step = tr.env.step

    def counting_step(a):
        during.append(torch.get_num_threads())
        return step(a)

    tr.env.step = counting_step
    tr.update(tr.collect()[0])
    assert during == [1, 1, 1] and torch.get_num_threads() == 2
    tr.collect_threads = 2
    tr.collect()
    assert during[3:] == [2, 2, 2]
    with pytest.raises(ValueError, match="collect_threads"):
        ppo.PPOConfig(env_id="Countdown-v0", collect_threads=-1).validate()


def _quad_cfg(tmp_path, name, total, **kw):
    base = dict(env_id="TaichiQuad-v0", envs=8, rollout_steps=8, total_steps=total, progress=False,
                out_dir=str(tmp_path), run_name=name, checkpoint_every=2, hidden=(32, 32))
    base.update(kw)
    return ppo.PPOConfig(**base)


def _params(model):
    return torch.cat([p.detach().flatten() for p in model.parameters()])


TIMING = ("wall_s", "collect_s", "update_s", "steps_per_s", "cpu_steal")


def _same_rows(a, b):
    return {k: v for k, v in a.items() if k not in TIMING} == {k: v for k, v in b.items() if k not in TIMING}


def test_sigkill_then_resume_continues_exactly(tmp_path):
    """A run killed with SIGKILL at a random moment resumes from its newest complete checkpoint
    (a half-written one and a torn metrics line are ignored), and the resumed run's parameters
    and metrics rows equal those of a run that was never interrupted."""
    argv = ["--envs", "8", "--rollout-steps", "8", "--hidden", "32", "32", "--checkpoint-every", "2",
            "--progress", "false", "--out-dir", str(tmp_path)]
    per_iter = 64
    p = subprocess.Popen([sys.executable, str(ROOT / "rl" / "ppo.py"), *argv, "--total-steps", "10000000",
                          "--run-name", "killed"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=ROOT)
    run = tmp_path / "killed"
    metrics = run / "metrics.jsonl"
    t0 = time.time()
    while time.time() - t0 < 300 and not (metrics.exists() and metrics.read_text().count("\n") >= 3):
        time.sleep(0.05)
    time.sleep(np.random.default_rng().uniform(0.0, 0.3))  # a random moment after a checkpoint
    p.kill()
    p.wait(timeout=60)
    assert p.returncode == -signal.SIGKILL
    k = ppo.load_checkpoint(ppo.find_resumable(run))["iteration"]
    assert k >= 2 and k % 2 == 0
    # a crash in the middle of writing: a torn metrics line, a half-written newer checkpoint
    with open(metrics, "a") as f:
        f.write('{"iteration": 9999, "global_st')
    (run / "checkpoints" / f"iter_{k + 2:05d}.pt").write_bytes(b"PK\x03\x04 half")
    (run / "checkpoints" / f".last.pt.{p.pid}.tmp").write_bytes(b"PK\x03\x04 half")
    assert ppo.find_resumable(run).name in ("last.pt", f"iter_{k:05d}.pt")
    total = (k + 3) * per_iter
    r = subprocess.run([sys.executable, str(ROOT / "rl" / "ppo.py"), *argv, "--total-steps", str(total),
                        "--resume", str(run)], capture_output=True, text=True, timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    resumed = ppo.load_checkpoint(run / "checkpoints" / "last.pt")
    assert resumed["iteration"] == k + 3
    rows = [json.loads(l) for l in metrics.read_text().splitlines()]
    assert [m["iteration"] for m in rows] == list(range(1, k + 4))  # no torn, lost or duplicated rows
    # the same run, never interrupted (in this process: same seed, same numbers)
    full = ppo.Trainer(ppo.parse_config([*argv, "--total-steps", str(total), "--run-name", "full"]))
    full.train(tmp_path / "full")
    assert full.iteration == k + 3
    ref = {k2: v for k2, v in full.model.state_dict().items()}
    assert all(torch.equal(resumed["model"][n], ref[n]) for n in ref)
    assert np.array_equal(resumed["obs_norm"]["mean"], full.norm.mean)
    full_rows = [json.loads(l) for l in (tmp_path / "full" / "metrics.jsonl").read_text().splitlines()]
    assert len(full_rows) == len(rows) and all(_same_rows(a, b) for a, b in zip(rows, full_rows))
    # TensorBoard: the resumed writer purged the steps after the checkpoint (no duplicate step)
    assert len(list(run.glob("events.out.tfevents.*"))) == 2


def test_reconcile_metrics_keeps_one_row_per_iteration(tmp_path):
    f = tmp_path / "metrics.jsonl"
    f.write_text("".join(json.dumps(dict(iteration=i, x=i)) + "\n" for i in (1, 2, 3, 2, 3, 4)) + '{"iterat')
    assert ppo.reconcile_metrics(f, 3) == 4
    assert [json.loads(l)["iteration"] for l in f.read_text().splitlines()] == [1, 2, 3]
    assert ppo.reconcile_metrics(f, 3) == 0


def test_bad_checkpoints_give_clear_errors(tmp_path):
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint at all")
    with pytest.raises(SystemExit, match="not a readable checkpoint"):
        ppo.load_checkpoint(bad)
    with pytest.raises(SystemExit, match="does not exist"):
        ppo.load_checkpoint(tmp_path / "missing.pt")
    tr = ppo.Trainer(_quad_cfg(tmp_path, "a", 64))
    tr.train(tmp_path / "a")
    ck = tmp_path / "a" / "checkpoints" / "last.pt"
    other = _quad_cfg(tmp_path, "a", 128, lr=0.1234)
    with pytest.raises(SystemExit, match="different config.*lr"):
        ppo.load_checkpoint(ck, other)
    # an exported policy loads for inference, is small, and is refused for training
    pol = ppo.export_policy(ck, tmp_path / "pol.pt", note="x")
    d = ppo.load_checkpoint(pol, policy_ok=True)
    assert d["kind"] == "policy" and d["meta"] == {"note": "x"} and "optimizer" not in d
    assert pol.stat().st_size < ck.stat().st_size / 3
    full = ppo.load_checkpoint(ck)
    assert all(torch.equal(full["model"][k], d["model"][k]) for k in full["model"])
    with pytest.raises(SystemExit, match="exported policy"):
        ppo.load_checkpoint(pol)


def test_reward_and_env_overrides_reach_the_env():
    cfg = ppo.PPOConfig(reward="static", target="vxvy", reward_kw="v_target=2,velocity_shape=quadratic,velocity_floor=none",
                        env_kw="max_episode_steps=100,init_force=0", gains="paper")
    cfg.validate()
    ec = cfg.env_config()
    r = ec.reward
    assert (r.mode, r.target, r.v_target, r.velocity_shape, r.velocity_floor) == ("static", "vxvy", 2.0, "quadratic", None)
    assert ec.max_episode_steps == 100 and ec.init_force == 0.0 and ec.model.kp == tq_paper_kp()
    for bad in (dict(reward_kw="nope=1"), dict(reward_kw="v_target"), dict(env_kw="reward=1"), dict(gains="soft"),
                dict(reward_kw="velocity_shape=cubic"), dict(env_kw="course.nope=1"), dict(env_kw="model.kp=5"),
                dict(env_kw="model.friction=-1")):
        with pytest.raises(ValueError):
            ppo.PPOConfig(**bad).validate()
    with pytest.raises(ValueError, match="known: .*course.gap_depth"):
        ppo.PPOConfig(env_kw="course.gap_dept=6").validate()
    # dotted keys reach the nested configs; the rest keep their defaults
    ec = ppo.PPOConfig(env_kw="course.gap_depth=6,course.rough=false,model.friction=1.5,lidar.max_range=25").env_config()
    assert ec.course.gap_depth == 6.0 and not ec.course.rough and ec.model.friction == 1.5
    assert ec.lidar.max_range == 25.0 and ec.model.kp == tq.ModelConfig().kp and ec.course.n_obstacles == 5

def test_train_env_kw_changes_the_training_env_only():
    from taichi_quad.rl.env import env_kwargs
    from taichi_quad.rl.evaluate import eval_env_config

    cfg = ppo.PPOConfig(env_kw="model.friction=1.5,course.gap_depth=6", train_env_kw="model.substeps=6, model.friction=1.2")
    cfg.validate()
    train = env_kwargs(cfg, training=True)["config"]
    assert (train.model.substeps, train.model.friction, train.course.gap_depth) == (6, 1.2, 6.0)
    default_substeps = tq.ModelConfig().substeps
    assert default_substeps != 6
    for ec in (cfg.env_config(), env_kwargs(cfg)["config"], eval_env_config(cfg, True)):  # selection, evaluation
        assert (ec.model.substeps, ec.model.friction, ec.course.gap_depth, ec.course.n_obstacles) == \
            (default_substeps, 1.5, 6.0, 5)
    with pytest.raises(ValueError, match="train_env_kw: env_kw: unknown key 'model.substep'"):
        ppo.PPOConfig(train_env_kw="model.substep=6").validate()
    with pytest.raises(ValueError, match="train_env_kw: .*substeps"):
        ppo.PPOConfig(train_env_kw="model.substeps=0").validate()
    # checked on top of env_kw: a reward term that needs an env_kw key (the gait prior) passes
    both = ppo.PPOConfig(reward="baseline", reward_kw="phase_weight=0.5", env_kw="gait_prior=transverse_gallop",
                         train_env_kw="model.substeps=6")
    both.validate()
    assert env_kwargs(both, training=True)["config"].gait_prior == "transverse_gallop"


def tq_paper_kp():
    return tq.ModelConfig.paper().kp


def test_cli_smoke_run_writes_logs_checkpoints_and_evaluates(tmp_path):
    env = dict(os.environ)
    r = subprocess.run([sys.executable, str(ROOT / "rl" / "ppo.py"), "--envs", "8", "--rollout-steps", "8",
                        "--total-steps", "128", "--hidden", "32", "32", "--out-dir", str(tmp_path), "--run-name",
                        "smoke", "--checkpoint-every", "1"], capture_output=True, text=True, timeout=600, cwd=ROOT, env=env)
    assert r.returncode == 0, r.stdout + r.stderr
    run = tmp_path / "smoke"
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["config"]["envs"] == 8 and len(cfg["git_commit"]) >= 7
    rows = [json.loads(l) for l in (run / "metrics.jsonl").read_text().splitlines()]
    assert len(rows) == 2
    for key in ("reward_velocity", "reward_torque", "reward_joint_acc", "entropy", "kl", "kl_coeff", "policy_loss",
                "value_loss", "collect_s", "update_s", "success_rate", "fall_rate"):
        assert key in rows[-1]
    assert list(run.glob("events.out.tfevents.*"))
    assert (run / "checkpoints" / "last.pt").is_file() and (run / "checkpoints" / "iter_00001.pt").is_file()
    # the same command again: an error that names --resume, before any training; the run is untouched
    before = (run / "metrics.jsonl").read_text()
    again = subprocess.run([sys.executable, str(ROOT / "rl" / "ppo.py"), "--envs", "8", "--rollout-steps", "8",
                            "--total-steps", "128", "--hidden", "32", "32", "--out-dir", str(tmp_path), "--run-name",
                            "smoke"], capture_output=True, text=True, timeout=600, cwd=ROOT, env=env)
    assert again.returncode != 0 and "already holds a training run" in again.stderr and "--resume" in again.stderr
    assert (run / "metrics.jsonl").read_text() == before
    out = tmp_path / "eval.json"
    r = subprocess.run([sys.executable, str(ROOT / "rl" / "evaluate.py"), str(run / "checkpoints" / "last.pt"),
                        "--episodes", "3", "--out", str(out), "--per-episode"], capture_output=True, text=True,
                       timeout=600, cwd=ROOT)
    assert r.returncode == 0, r.stdout + r.stderr
    res = json.loads(out.read_text())
    assert res["commit"] and res["machine"] and res["command"].startswith("python rl/evaluate.py ")  # provenance
    for terrain in ("rough", "flat"):
        assert set(res[terrain]) >= {"success_rate", "fall_rate", "mean_speed", "mean_progress", "obstacles", "gait"}
        assert res[terrain]["episodes"] == 3 and len(res[terrain]["gait_episodes"]) == 3
        assert res[terrain]["gait"]["episodes"] == sum(e is not None for e in res[terrain]["gait_episodes"])
    # the points of a success-against-difficulty curve in one call: each as its own evaluation gives it
    ck = str(run / "checkpoints" / "last.pt")
    curve, one = tmp_path / "curve.json", tmp_path / "one.json"
    for argv, dest in ((["--levels", "0", "1"], curve), (["--course-kw", "difficulty=1"], one)):
        r = subprocess.run([sys.executable, str(ROOT / "rl" / "evaluate.py"), ck, "--episodes", "2", "--course", "vision",
                            "--out", str(dest)] + argv, capture_output=True, text=True, timeout=600, cwd=ROOT)
        assert r.returncode == 0, r.stdout + r.stderr
    levels, single = json.loads(curve.read_text())["levels"], json.loads(one.read_text())
    assert set(levels) == {"0", "1"}
    for terrain in ("rough", "flat"):
        for key in ("success_rate", "fall_rate", "mean_progress"):
            assert levels["1"][terrain][key] == single[terrain][key], (terrain, key)
    bad = subprocess.run([sys.executable, str(ROOT / "rl" / "evaluate.py"), ck, "--levels", "-1"], capture_output=True,
                         text=True, timeout=600, cwd=ROOT)
    assert bad.returncode != 0 and "--levels" in bad.stderr


def test_ctrl_c_writes_a_checkpoint(tmp_path):
    p = subprocess.Popen([sys.executable, str(ROOT / "rl" / "ppo.py"), "--envs", "8", "--rollout-steps", "8",
                          "--total-steps", "10000000", "--hidden", "32", "32", "--out-dir", str(tmp_path), "--run-name",
                          "sig", "--progress", "false"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         cwd=ROOT)
    metrics = tmp_path / "sig" / "metrics.jsonl"
    t0 = time.time()
    while time.time() - t0 < 300 and not (metrics.exists() and metrics.read_text().count("\n") >= 2):
        time.sleep(0.5)
    p.send_signal(signal.SIGINT)
    out, _ = p.communicate(timeout=120)
    assert p.returncode == 0, out
    assert "interrupted" in out
    d = ppo.load_checkpoint(tmp_path / "sig" / "checkpoints" / "last.pt")
    assert d["iteration"] >= 2

def test_selection_keeps_the_best_a_tie_going_to_the_newer(monkeypatch):
    """The selector's bookkeeping, with scripted evaluation results: the score is the worse of
    rough and flat success, a tie goes to the newer checkpoint, the state round-trips."""
    from taichi_quad.rl import evaluate, selection

    script = iter([0.5, 0.6, 0.8, 0.7, 0.9, 0.6, 0.7, 0.75, 0.7, 0.7, 0.2, 0.3])
    seeds = []

    def fake_run(cfg, model, norm, episodes, seed_base, course="", envs=None, **kw):
        seeds.append((seed_base, episodes, id(envs)))
        envs.setdefault("env", len(seeds))  # run_terrains keeps what it builds in envs
        gait = dict(episodes=7, stride_cv_median=0.3, duty_mean_median=0.4, froude_median=0.5,
                    cost_of_transport_median=1.2, at_limit_max_median=0.2, dominant_share=0.6)
        return {t: dict(success_rate=next(script), fall_rate=0.1, gait=gait) for t in ("rough", "flat")}

    monkeypatch.setattr(evaluate, "run_terrains", fake_run)
    cfg = ppo.PPOConfig(select_every=1, select_episodes=7)
    sel = selection.Selector(cfg)
    model = ppo.ActorCritic(4, 2, (8,))
    rows = [sel.evaluate(model, None, it) for it in range(1, 7)]
    best = [r["best_iteration"] for r in rows]
    assert best == [1, 2, 2, 4, 5, 5]  # scores 0.5, 0.7, 0.6, 0.7, 0.7, 0.2
    # the gait on the rough selection courses is logged with each selection
    assert rows[0]["select_gait_froude"] == 0.5 and rows[0]["select_gait_dominant_share"] == 0.6
    assert sel.best == dict(iteration=5, score=0.7, rough_success_rate=0.7, rough_fall_rate=0.1, flat_success_rate=0.7,
                            flat_fall_rate=0.1)
    # the same selection courses every time (rough 2**21, flat 2**21 + 1: run_terrains), disjoint
    # from the validation and test seeds, and one kept env (built at the first call, then reused)
    assert {s[:2] for s in seeds} == {(2**21, 7)} and len(seeds) == 6
    assert {s[2] for s in seeds} == {id(sel._envs)} and sel._envs == {"env": 1}
    other = selection.Selector(cfg)
    other.load_state_dict(sel.state_dict())
    assert other.best == sel.best
    for bad in (dict(select_every=-1), dict(select_every=5, select_episodes=0)):
        with pytest.raises(ValueError, match="select_"):
            ppo.PPOConfig(**bad).validate()
    with pytest.raises(ValueError, match="taichi_quad env"):
        ppo.PPOConfig(env_id="Countdown-v0", select_every=5).validate()


def test_select_every_writes_best_pt_and_leaves_training_unchanged(tmp_path):
    """With --select-every the run logs the selection results, keeps best.pt (and an iter_
    checkpoint of that iteration) and resumes the record; the training itself (every logged
    number) is that of the same run without selection."""
    kw = dict(env_kw="max_episode_steps=16", checkpoint_every=100)
    sel = ppo.Trainer(_quad_cfg(tmp_path, "sel", 8 * 8 * 4, select_every=2, select_episodes=2, **kw))
    sel.train(tmp_path / "sel")
    plain = ppo.Trainer(_quad_cfg(tmp_path, "plain", 8 * 8 * 4, **kw))
    plain.train(tmp_path / "plain")
    rows = [json.loads(l) for l in (tmp_path / "sel" / "metrics.jsonl").read_text().splitlines()]
    ref = [json.loads(l) for l in (tmp_path / "plain" / "metrics.jsonl").read_text().splitlines()]
    assert [("select_score" in r) for r in rows] == [False, True, False, True]
    strip = lambda r: {k: v for k, v in r.items() if not k.startswith(("select_", "best_", "new_best"))}
    assert len(rows) == len(ref) and all(_same_rows(strip(a), b) for a, b in zip(rows, ref))
    b = sel.selector.best
    assert b["iteration"] == rows[-1]["best_iteration"] and b["score"] == max(rows[1]["select_score"], rows[3]["select_score"])
    ck = tmp_path / "sel" / "checkpoints"
    assert ppo.load_checkpoint(ck / "best.pt")["iteration"] == b["iteration"]
    assert (ck / f"iter_{b['iteration']:05d}.pt").is_file()
    resumed = ppo.Trainer(_quad_cfg(tmp_path, "sel", 8 * 8 * 5, select_every=2, select_episodes=2, resume=str(ck / "last.pt"), **kw))
    assert resumed.selector.best == b
    # a run without selection (e.g. from before it was the default) resumes with it, from no best
    later = ppo.Trainer(_quad_cfg(tmp_path, "plain", 8 * 8 * 5, select_every=2, select_episodes=2,
                                  resume=str(tmp_path / "plain" / "checkpoints" / "last.pt"), **kw))
    assert later.selector.best is None and later.iteration == 4


def test_default_command_selects_checkpoints_and_experiments_do_not():
    from taichi_quad.experiments import flags

    assert ppo.parse_config([]).select_every == 50  # python rl/ppo.py --envs 512
    assert ppo.parse_config(["--course", "challenging"]).select_every == 50
    assert ppo.parse_config(["--select-every", "0"]).select_every == 0
    assert ppo.parse_config(["--env-id", "Countdown-v0"]).select_every == 0  # no courses to select on
    assert ppo.parse_config(["--preset", "paper"]).select_every == 0
    for name in ("exp5_drs", "drs_long", "exp5_paper_preset"):  # their trials evaluate the final policy, as before
        assert ppo.parse_config(flags(name)).select_every == 0
    # ... and train with the networks and epochs the committed tables were made with
    assert ppo.parse_config([]).epochs == 3 and ppo.parse_config(flags("exp5_drs")).epochs == 5
    assert ppo.parse_config(flags("exp5_drs")).hidden == (256, 256)
    assert ppo.parse_config(flags("exp5_paper_preset")).epochs == 20
    # ... which is the named preset 'tables'
    assert ppo.parse_config(flags("exp5_drs")).preset == "tables" and ppo.parse_config(["--preset", "tables"]).epochs == 5


def test_default_command_trains_in_6_substeps_and_evaluates_in_10_experiments_train_in_10():
    from taichi_quad.experiments import flags
    from taichi_quad.rl.env import env_kwargs
    from taichi_quad.rl.evaluate import eval_env_config

    default = tq.ModelConfig().substeps
    assert default == 10
    cfg = ppo.parse_config([])  # python rl/ppo.py --envs 512
    assert cfg.train_env_kw == "model.substeps=6"
    assert env_kwargs(cfg, training=True)["config"].model.substeps == 6
    assert env_kwargs(cfg)["config"].model.substeps == eval_env_config(cfg, True).model.substeps == default
    assert ppo.parse_config(["--train-env-kw", ""]).env_config(training=True).model.substeps == default
    assert ppo.parse_config(["--env-id", "Countdown-v0"]).train_env_kw == ""  # a taichi_quad option
    assert ppo.parse_config(["--preset", "paper"]).train_env_kw == ""
    for name in ("exp5_drs", "drs_long", "exp5_paper_preset", "hard_drs"):  # as the committed tables were trained
        assert ppo.parse_config(flags(name)).env_config(training=True).model.substeps == default


def test_default_command_trains_drs_at_6_m_s_the_paper_preset_and_experiments_at_4():
    from taichi_quad.experiments import EXPERIMENTS, flags

    def reward(argv, training=True):
        return ppo.parse_config(argv).env_config(training=training).reward

    r = reward([])  # python rl/ppo.py --envs 512
    assert (r.mode, r.v_target) == ("drs", 6.0)
    assert reward([], training=False).v_target == 6.0  # the selection courses score the same reward
    assert (reward(["--reward", "drs"]).mode, reward(["--reward", "drs"]).v_target) == ("drs", 4.0)  # the paper's
    assert reward(["--reward-kw", "acc_scale=0.01"]).v_target == 6.0  # reward_kw overrides keys, not the preset
    assert reward(["--reward-kw", "v_target=4"]).v_target == 4.0
    assert reward(["--preset", "paper"]).v_target == 4.0
    for name in EXPERIMENTS:  # every committed row trained the reward it names (DRS: 4 m/s)
        assert "--reward" in flags(name)
    assert reward(flags("exp5_drs")).v_target == reward(flags("hard_drs")).v_target == 4.0
    assert reward(flags("hard_drs_v6")).v_target == 6.0

def test_resume_from_the_command_line_takes_the_checkpoints_config(tmp_path):
    cfg = ppo.PPOConfig(env_id="Countdown-v0", envs=5, rollout_steps=12, total_steps=120, progress=False, epochs=2,
                        out_dir=str(tmp_path), run_name="old", hidden=(8, 8), checkpoint_every=1, seed=3)
    ppo.Trainer(cfg).train(tmp_path / "old")
    resumed = ppo.parse_config(["--resume", str(tmp_path / "old"), "--total-steps", "180"])
    assert (resumed.epochs, resumed.hidden, resumed.env_id, resumed.seed, resumed.envs) == (2, (8, 8), "Countdown-v0", 3, 5)
    assert resumed.total_steps == 180 and resumed.progress is True  # flags given win; progress is not inherited
    tr = ppo.Trainer(resumed)
    assert tr.iteration == 2
    with pytest.raises(SystemExit, match="epochs"):  # an explicit change the checkpoint cannot take
        ppo.Trainer(ppo.parse_config(["--resume", str(tmp_path / "old"), "--epochs", "4"]))
    # a new run into the old one's folder would append to its log and overwrite its checkpoints
    before = (tmp_path / "old" / "metrics.jsonl").read_text()
    with pytest.raises(FileExistsError, match="--resume"):
        ppo.Trainer(cfg).train(tmp_path / "old")
    assert (tmp_path / "old" / "metrics.jsonl").read_text() == before


def test_options_measured_and_removed_are_refused_in_a_checkpoint_that_used_them():
    from taichi_quad.rl.config import REMOVED

    old = {"env_id": "Countdown-v0", "reward_norm": False, "policy_avg": 0.0, "activation": "tanh", "bound_soft": 1.1,
           "train_course_kw": "", "grad_clip": "global"}  # what a shipped policy's config holds
    assert ppo.PPOConfig.from_dict(old).env_id == "Countdown-v0"
    for key, used in (("activation", "elu"), ("policy_avg", 0.95), ("reward_norm", True), ("train_course_kw", "n_obstacles=7"),
                      ("grad_clip", "per_network"), ("bound_coef", 0.01), ("std_final", 0.1), ("desired_kl_final", 0.002)):
        assert key in REMOVED and not hasattr(ppo.PPOConfig(), key)
        with pytest.raises(ValueError, match=f"trained with {key}="):
            ppo.PPOConfig.from_dict(dict(old, **{key: used}))
