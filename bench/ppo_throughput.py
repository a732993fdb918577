"""End-to-end PPO training throughput on TaichiQuad-v0 for both presets and for rsl_rl's PPO,
side by side in one run.

Runs each for a fixed number of iterations at --envs N and reports env samples/s overall, with
collection (env stepping + policy inference) and update (SGD) times separately; the first
iteration (kernel compilation, warm-up) is dropped.  The rsl_rl entry is rsl-rl-lib's
OnPolicyRunner on the same env (``bench/rsl_rl_adapter.py``) with our ``parallel`` preset's
settings: its networks (tanh actor and critic), observation normalisation, 24 steps per env,
its epochs (3) x 4 minibatches, adaptive lr.  It is skipped (with a message) if rsl-rl-lib is not
installed: ``pip install rsl-rl-lib==5.5.1``.

    python bench/ppo_throughput.py [--envs 512] [--iterations 6] [--out bench/results/ppo_throughput.json]
"""
import argparse
import json
import tempfile
from pathlib import Path

import numpy as np

from taichi_quad.provenance import provenance, write_json
from taichi_quad.rl.config import preset_config
from taichi_quad.rl.env import env_kwargs
from taichi_quad.rl.runner import Trainer


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--envs", type=int, default=512)
    ap.add_argument("--iterations", type=int, default=6)
    ap.add_argument("--out", default="bench/results/ppo_throughput.json")
    args = ap.parse_args()
    res = dict(provenance(), envs=args.envs, presets={})
    # the default, with 5 epochs, with the [256, 256] networks and 5 epochs the named
    # experiments train with (docs/decisions.md), the paper's
    for name, preset, kw in (("parallel", "parallel", {}),
                             ("parallel, 5 epochs", "parallel", dict(epochs=5)),
                             ("parallel, [256, 256], 5 epochs (the named experiments' networks)", "parallel",
                              dict(hidden=(256, 256), epochs=5)),
                             ("paper", "paper", {})):
        cfg = preset_config(preset, envs=args.envs, progress=False, checkpoint_every=10**6, **kw)
        cfg.total_steps = cfg.steps_per_env * cfg.envs * args.iterations
        with tempfile.TemporaryDirectory() as d:
            tr = Trainer(cfg)
            tr.train(Path(d) / "run")
            rows = [json.loads(l) for l in (Path(d) / "run" / "metrics.jsonl").read_text().splitlines()][1:]  # skip compile
        per_iter = cfg.steps_per_env * cfg.envs
        c = float(np.mean([r["collect_s"] for r in rows]))
        u = float(np.mean([r["update_s"] for r in rows]))
        res["presets"][name] = dict(hidden=list(cfg.hidden), epochs=cfg.epochs, samples_per_iteration=per_iter, collect_s=c, update_s=u,
                                      samples_per_s=per_iter / (c + u), collect_samples_per_s=per_iter / c,
                                      sgd_steps_per_iteration=cfg.epochs * max(1, per_iter // (cfg.minibatch_size or per_iter // cfg.minibatches)))
        print(name, res["presets"][name], flush=True)
    try:
        import rsl_rl_adapter
    except ImportError as e:
        print(f"rsl_rl: skipped ({e}); pip install rsl-rl-lib==5.5.1", flush=True)
    else:
        import taichi_quad as tq
        from importlib.metadata import version

        cfg = preset_config("parallel", envs=args.envs)
        env = tq.QuadVecEnv(num_envs=args.envs, autoreset_mode="same_step", **env_kwargs(cfg))
        times = rsl_rl_adapter.run_iterations(env, cfg, args.iterations)[1:]
        per_iter = cfg.steps_per_env * cfg.envs
        c = float(np.mean([t[0] for t in times]))
        u = float(np.mean([t[1] for t in times]))
        res["presets"][f"rsl_rl {version('rsl-rl-lib')} (parallel settings)"] = dict(
            hidden=list(cfg.hidden), epochs=cfg.epochs, samples_per_iteration=per_iter, collect_s=c, update_s=u,
            samples_per_s=per_iter / (c + u), collect_samples_per_s=per_iter / c,
            sgd_steps_per_iteration=cfg.epochs * cfg.minibatches)
    write_json(args.out, res)
    print("\n| preset | networks | epochs | samples / iteration | collect s | update s | env samples/s (overall) | "
          "collection samples/s |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for k, r in res["presets"].items():
        print(f"| {k} | {r['hidden']} | {r['epochs']} | {r['samples_per_iteration']} | {r['collect_s']:.2f} | {r['update_s']:.3f} | "
              f"{r['samples_per_s']:,.0f} | {r['collect_samples_per_s']:,.0f} |")


if __name__ == "__main__":
    main()
