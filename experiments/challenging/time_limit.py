"""The shipped challenging-course policies under a longer time limit, at evaluation only
(trained with 30 s = 750 steps): how many of the time-outs are slow crossings.

    python experiments/challenging/time_limit.py     # writes experiments/challenging/time_limit.json

200 rough + 200 flat validation courses (seed base 2**20 + 1000) per policy and limit.
"""
import dataclasses, json, sys
import taichi_quad as tq
from taichi_quad.rl.evaluate import load_policy, run_episodes
tq.init("cpu")
out = {}
for pol in ("policies/hard_drs.pt", "policies/hard_blind.pt"):
    cfg, model, norm = load_policy(pol)
    for steps in (750, 1125):
        c = dataclasses.replace(cfg, env_kw=(cfg.env_kw + "," if cfg.env_kw else "") + f"max_episode_steps={steps}")
        for k, rough in enumerate((True, False)):
            r = run_episodes(c, model, norm, rough, 200, 2**20 + 1000 + k)
            key = f"{pol} steps={steps} {'rough' if rough else 'flat'}"
            out[key] = r
            print(key, r["success_rate"], r["fall_rate"], r["failures"], flush=True)
json.dump(out, open("experiments/challenging/time_limit.json", "w"), indent=1)
