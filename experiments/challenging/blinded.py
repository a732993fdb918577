"""Does a seeing policy use what it sees?  Each policy on the same validation courses twice: as
trained, and with its LiDAR zeroed at evaluation (what a blind robot's network is fed).

    python experiments/challenging/blinded.py policies/hard_baseline.pt policies/hard_drs.pt \\
        --out experiments/challenging/blinded.json

200 rough + 200 flat validation courses (seed base 2**20 + 1000) per policy and condition.
"""
import argparse
import dataclasses
import json
from pathlib import Path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("policies", nargs="+")
    ap.add_argument("--episodes", type=int, default=200)
    ap.add_argument("--seed-base", type=int, default=2**20 + 1000)
    ap.add_argument("--out", default="experiments/challenging/blinded.json")
    args = ap.parse_args(argv)
    for p in args.policies:
        if not Path(p).is_file():
            ap.error(f"policy file {p} does not exist")
    import taichi_quad as tq
    from taichi_quad.rl.evaluate import load_policy, run_episodes

    tq.init("cpu")
    out = {}
    for p in args.policies:
        cfg, model, norm = load_policy(p)
        for blind in (False, True):
            c = dataclasses.replace(cfg, blind=blind)
            for k, rough in enumerate((True, False)):
                r = run_episodes(c, model, norm, rough, args.episodes, args.seed_base + k)
                key = f"{p} {'blinded' if blind else 'as trained'} {'rough' if rough else 'flat'}"
                out[key] = r
                print(f"{key}: success {100 * r['success_rate']:.1f} %, falls {100 * r['fall_rate']:.1f} %, "
                      f"{r['mean_speed']:.2f} m/s", flush=True)
    Path(args.out).write_text(json.dumps(dict(episodes=args.episodes, seed_base=args.seed_base, results=out), indent=1))
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
