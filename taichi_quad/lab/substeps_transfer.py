"""Does a policy trained at one physics substep still work at another? One policy evaluated on
the same validation courses with ``ModelConfig.substeps`` set to each value in turn.

A policy that keeps its success rate and fall rate when the substeps change suggests the
coarser step does not change the dynamics the policy relies on. It is a necessary check before
training at fewer substeps, not a substitute for training there (experiments/time_to_success.py
with ``--ppo "--env-kw model.substeps=6"``).

    python experiments/substeps_transfer.py [--policy policies/drs.pt] [--substeps 10 8 6] [--episodes 500]

Validation courses (rough from seed 2**20 + 1000, flat from 2**20 + 1001), deterministic
policy. Writes bench/results/substeps_transfer.json and .md.
"""
import dataclasses
import time

from taichi_quad.provenance import bench_parser, bench_start, write_report
from taichi_quad.rl.evaluate import VALIDATION_SEED_BASE as VALIDATION, load_policy, run_terrains


def with_substeps(cfg, substeps: int):
    """``cfg`` (a PPOConfig) with ``model.substeps`` overridden in its env_kw."""
    kw = ",".join(x for x in (cfg.env_kw, f"model.substeps={substeps}") if x)
    out = dataclasses.replace(cfg, env_kw=kw)
    out.env_config()  # a clear error for a value ModelConfig refuses
    return out


def markdown(res) -> str:
    lines = [f"`python experiments/substeps_transfer.py --policy {res['policy']} --episodes {res['episodes']}`; "
             f"{res['machine']}, commit {res['commit']}, {res['arch']}; {res['episodes']} + {res['episodes']} "
             f"validation courses", "",
             "| substeps per 10 ms tick (dt) | rough success / falls | flat success / falls | rough speed, m/s |",
             "|---:|---|---|---:|"]
    for r in res["rows"]:
        ro, fl = r["rough"], r["flat"]
        lines.append(f"| {r['substeps']} ({10 / r['substeps']:.2f} ms) | {100 * ro['success_rate']:.1f} / "
                     f"{100 * ro['fall_rate']:.1f} % | {100 * fl['success_rate']:.1f} / {100 * fl['fall_rate']:.1f} % | "
                     f"{ro['mean_speed']:.2f} |")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = bench_parser(__doc__, "bench/results/substeps_transfer.json")
    ap.add_argument("--policy", default="policies/drs.pt")
    ap.add_argument("--substeps", type=int, nargs="+", default=[10, 8, 6])
    ap.add_argument("--episodes", type=int, default=500, help="validation courses per terrain and setting")
    args = ap.parse_args(argv)
    if args.episodes < 1:
        ap.error("--episodes must be >= 1")
    res = bench_start(args)
    cfg, model, norm = load_policy(args.policy)
    try:
        cfgs = [with_substeps(cfg, s) for s in args.substeps]
    except ValueError as exc:
        ap.error(f"--substeps: {exc}")
    res.update(policy=args.policy, episodes=args.episodes, seed_base=VALIDATION, rows=[])
    for s, c in zip(args.substeps, cfgs):
        t0 = time.perf_counter()
        r = run_terrains(c, model, norm, args.episodes, VALIDATION)
        res["rows"].append(dict(substeps=s, seconds=time.perf_counter() - t0, **r))
        print(f"substeps {s}: rough {r['rough']['success_rate']:.3f} (falls {r['rough']['fall_rate']:.3f}), "
              f"flat {r['flat']['success_rate']:.3f} (falls {r['flat']['fall_rate']:.3f})", flush=True)
    write_report(args.out, res, markdown(res))


if __name__ == "__main__":
    main()
