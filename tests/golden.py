"""A short recorded trajectory of the default robot (float64) that the physics must keep
reproducing: 4 robots dropped onto random courses, 25 policy steps of random joint targets.

    python tests/golden.py        # rewrite tests/data/golden_f64.npz (only after an intended physics change)

``tests/test_physics.py::test_golden_trajectory_is_reproduced`` compares a fresh run with the
file.  25 steps are short enough that round-off from another CPU's maths library stays far below
the tolerance, and long enough that any change to an equation shows.
"""
from pathlib import Path

import numpy as np

PATH = Path(__file__).resolve().parent / "data" / "golden_f64.npz"


def record(tq) -> dict:
    sim = tq.Simulator(4)
    sim.random_courses(np.random.default_rng(123))
    q0 = np.tile(sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.3, x=5.0), (4, 1))
    q0[:, 0] += np.arange(4) * 7.0  # different ground under each robot
    sim.set_state(q0)
    rng = np.random.default_rng(7)
    lo, hi = np.array(sim.config.joint_lower), np.array(sim.config.joint_upper)
    qs, lidar, contacts = [], [], []
    for _ in range(25):
        sim.step(rng.uniform(lo, hi, (4, tq.N_JOINTS)))
        q, qd = sim.get_state()
        qs.append(np.concatenate([q, qd], 1))
        lidar.append(sim.lidar())
        contacts.append(sim.foot_contacts)
    return dict(state=np.array(qs), lidar=np.array(lidar), foot_contacts=np.array(contacts))


if __name__ == "__main__":
    import taichi_quad as tq

    tq.init("cpu", fp64=True)
    PATH.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(PATH, **record(tq))
    print(f"wrote {PATH}")
