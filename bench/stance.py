"""Stance study: how far the standing robot sags under the paper's PD gains and ours.

For each gain set and each candidate stance (feet under the hips: knee = -2 * hip), the robot
starts in that pose with its feet on flat ground, holds it as its PD target for 8 s, and we
measure the body's sag (height lost), the joint errors and the sway over the last 3 s.

    python bench/stance.py [--arch cpu] [--out bench/results/stance.json]
"""
import numpy as np

import taichi_quad as tq
from taichi_quad.provenance import bench_parser, bench_start, write_json


def main():
    ap = bench_parser(__doc__, "bench/results/stance.json")
    ap.add_argument("--seconds", type=float, default=8.0)
    args = ap.parse_args()
    head = bench_start(args)
    gains = {
        "paper (Kp 100, Kd 2/1)": tq.ModelConfig.paper(),
        "ours (Kp 400, Kd 8/4)": tq.ModelConfig(),
    }
    hips = [0.2, 0.3, 0.4, 0.5, 0.6]
    rows = []
    for gname, cfg in gains.items():
        sim = tq.Simulator(len(hips), cfg)
        qs = np.stack([sim.model.stance_q(h, -2 * h, height_above=0.0) for h in hips])
        sim.set_state(qs)
        sim.set_targets(qs[:, 3:])
        steps = int(args.seconds / cfg.step_dt)
        tail = int(3.0 / cfg.step_dt)
        ys, xs, errs, touched = [], [], [], np.zeros(len(hips), bool)
        for i in range(steps):
            sim.step()
            q, _ = sim.get_state()
            touched |= sim.body_contacts
            if i >= steps - tail:
                ys.append(q[:, 1])
                xs.append(q[:, 0])
                errs.append(np.abs(q[:, 3:] - qs[:, 3:]))
        ys, xs, errs = np.array(ys), np.array(xs), np.array(errs)
        q, _ = sim.get_state()
        for j, h in enumerate(hips):
            rows.append(dict(
                gains=gname, hip=h, knee=-2 * h, start_height=float(qs[j, 1]),
                mean_height=float(ys[:, j].mean()), sag=float(qs[j, 1] - ys[:, j].mean()),
                max_joint_error=float(errs[:, j].max()), mean_joint_error=float(errs[:, j].mean()),
                sway_x=float(xs[:, j].max() - xs[:, j].min()), final_pitch=float(q[j, 2]),
                body_touched=bool(touched[j]), final_q=[round(float(v), 3) for v in q[j, 3:7]],
            ))
    write_json(args.out, dict(head, seconds=args.seconds, rows=rows))
    print("| gains | stance (hip, knee) rad | start height m | sag m | max joint error rad | sway (last 3 s) m | body touched |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['gains']} | ({r['hip']:.1f}, {r['knee']:.1f}) | {r['start_height']:.2f} | {r['sag']:.2f} | "
              f"{r['max_joint_error']:.2f} | {r['sway_x']:.2f} | {'yes' if r['body_touched'] else 'no'} |")


if __name__ == "__main__":
    main()
