"""Build custom terrains from Python and hand them to the simulator's kernels.

Env 0 gets a terrain from a list of primitives (a wavy heightfield, a stump and a pit), env 1
one from raw NumPy arrays (a ramp and two boxes).  Both robots stand for 2 s, then we read
the SDF, the LiDAR and the contacts, and draw both scenes.

    python examples/custom_terrain.py [--arch cpu|gpu] [--out examples/custom_terrain.png]
"""
import argparse
from pathlib import Path

import numpy as np

import taichi_quad as tq


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--arch", default="cpu", choices=["cpu", "gpu"])
    ap.add_argument("--out", default="examples/custom_terrain.png")
    args = ap.parse_args()
    tq.init(args.arch)

    # 1) from primitives
    xs = np.arange(-10.0, 60.0, 0.5)
    waves = tq.Heightfield(heights=0.3 * np.sin(xs / 3.0), x0=-10.0, dx=0.5)
    prims = [waves, tq.Box(x0=14.0, x1=16.0, y0=-2.0, y1=1.2), tq.Gap(x0=24.0, x1=27.0, bottom=-8.0)]
    t_prims = tq.Terrain.from_primitives(prims, end_x=50.0)

    # 2) from NumPy arrays: heights on a grid, boxes as (x0, x1, y0, y1), gaps as (x0, x1, bottom)
    t_arrays = tq.Terrain(
        heights=np.clip(0.08 * (np.arange(140) * 0.5 - 15.0), 0.0, None), x0=-10.0, dx=0.5,
        boxes=np.array([[12.0, 13.0, -1.0, 1.5], [20.0, 23.0, -1.0, 2.3]]), gaps=np.zeros((0, 3)), end_x=55.0,
    )

    batch = tq.TerrainBatch.stack([t_prims, t_arrays])
    sim = tq.Simulator(2, terrain=batch)
    q = sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.05, x=4.0, ground=0.3)
    sim.set_state(np.tile(q, (2, 1)))
    sim.set_targets(np.tile(q[3:], (2, 1)))
    for _ in range(50):  # 2 s
        sim.step()
    state, _ = sim.get_state()
    lidar = sim.lidar()

    probe = np.array([[[15.0, 1.7], [25.5, -1.0]], [[21.0, 3.0], [0.0, 1.0]]])
    d, n = sim.sdf(probe)
    for e, name in enumerate(("primitives", "arrays")):
        print(f"env {e} ({name}): body at x={state[e, 0]:.2f} m, y={state[e, 1]:.2f} m, "
              f"feet in contact {sim.foot_contacts[e].astype(int).tolist()}, body contact {bool(sim.body_contacts[e])}")
        print(f"  SDF at {probe[e].tolist()}: {[round(float(v), 3) for v in d[e]]}")
        print(f"  LiDAR (distance / range): {[round(float(v), 2) for v in lidar[e]]}")

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from taichi_quad.draw import draw_scene

    fig, axes = plt.subplots(2, 1, figsize=(10, 6.5), constrained_layout=True)
    for e, (ax, title) in enumerate(zip(axes, ("Terrain.from_primitives: heightfield + stump + gap",
                                               "Terrain from NumPy arrays: ramp + two boxes"))):
        draw_scene(ax, batch[e], sim.model, state[e], lidar[e], sim.lidar_config, x_range=(-6, 34))
        ax.set_title(title)
        ax.set_ylim(-4, 9)
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(args.out, dpi=150)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
