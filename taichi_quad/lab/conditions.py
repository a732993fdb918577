"""Policies on the same validation courses under changed conditions at evaluation only: the
LiDAR zeroed (what a blind robot's network is fed), a longer time limit, or both.

    python experiments/challenging/conditions.py policies/hard_baseline.pt policies/hard_drs.pt \\
        --condition "as trained" --condition blinded --out experiments/challenging/blinded.json
    python experiments/challenging/conditions.py policies/hard_drs.pt policies/hard_blind.pt \\
        --condition steps=750 --condition steps=1125 --out experiments/challenging/time_limit.json

A condition is "as trained", or comma-separated changes: ``blinded`` (LiDAR zeroed) and
``steps=N`` (time limit in policy steps, 25 per second; the policies were trained with 750).
``blinded.py`` and ``time_limit.py`` beside this file are the two commands above.
Default: 200 rough + 200 flat validation courses (seed base 2**20 + 1000) per policy and
condition, never the test courses.
"""
import argparse
import dataclasses
import json
from pathlib import Path


def parse_condition(text: str) -> dict:
    """``"blinded,steps=1125"`` -> ``{"blind": True, "max_episode_steps": 1125}``; "as trained" -> {}."""
    if text.strip() == "as trained":
        return {}
    out = {}
    for part in (p.strip() for p in text.split(",")):
        if part == "blinded":
            out["blind"] = True
        elif part.startswith("steps="):
            try:
                n = int(part[len("steps="):])
            except ValueError:
                n = 0
            if n <= 0:
                raise ValueError(f"condition {text!r}: steps=N needs a positive whole number, got {part!r}")
            out["max_episode_steps"] = n
        else:
            raise ValueError(f"condition {text!r}: unknown part {part!r} (known: 'as trained', blinded, steps=N)")
    return out


def apply(cfg, changes: dict):
    """The training config ``cfg`` with a condition's changes."""
    if "blind" in changes:
        cfg = dataclasses.replace(cfg, blind=changes["blind"])
    if "max_episode_steps" in changes:
        kw = (cfg.env_kw + "," if cfg.env_kw else "") + f"max_episode_steps={changes['max_episode_steps']}"
        cfg = dataclasses.replace(cfg, env_kw=kw)
    return cfg


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--condition", action="append", default=None,
                    help='repeatable: "as trained", blinded, steps=N, or e.g. "blinded,steps=1125"')
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed-base", type=int, default=2**20 + 1000)
    ap.add_argument("--out", required=True)
    args = ap.parse_args(argv)
    conditions = args.condition or ["as trained", "blinded"]
    try:
        changes = {c: parse_condition(c) for c in conditions}
    except ValueError as e:
        ap.error(str(e))
    for p in args.policies:
        if not Path(p).is_file():
            ap.error(f"policy file {p} does not exist")
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    import taichi_quad as tq
    from taichi_quad.rl.evaluate import load_policy, run_terrains

    tq.init("cpu")
    out = {}
    for p in args.policies:
        cfg, model, norm = load_policy(p)
        for cond, ch in changes.items():
            c = apply(cfg, ch)
            for terrain, r in run_terrains(c, model, norm, args.episodes, args.seed_base).items():
                key = f"{p} {cond} {terrain}"
                out[key] = r
                print(f"{key}: success {100 * r['success_rate']:.1f} %, falls {100 * r['fall_rate']:.1f} %, "
                      f"{r['mean_speed']:.2f} m/s, failures {r['failures']}", flush=True)
    Path(args.out).write_text(json.dumps(dict(episodes=args.episodes, seed_base=args.seed_base,
                                              conditions=conditions, results=out), indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
