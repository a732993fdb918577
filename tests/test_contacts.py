"""Contacts that cannot miss (docs/physics.md, "Segment contacts and the body outline"):

* a thin spike under the body, between its contact points, is a body contact (a fall);
* a shin swept into a stump's edge is stopped: the corner never crosses the leg;
* a LiDAR ray finds a 0.05 m thin wall even when its minimum march step is ten times that.

Each robot test runs the same scene with the new contacts off too, where the old point
contacts miss: so the tests show what the new contacts change, and can fail.
"""
import numpy as np
import pytest

import taichi_quad as tq
from taichi_quad.terrain import Box, Flat, Terrain, TerrainBatch, terrain_corners_of

CORNER = np.array([4.3, 1.6])  # top-left corner of the stump the shin is swept into


def _scenes():
    """Env 0: the body lowered onto a 0.1 m spike between two bottom contact points.
    Env 1: leg 0's lower leg, knee ahead of the foot, swung forward into a stump's corner
    that lies between its shin point and its foot (fixed base, so only the leg moves)."""
    spike = Terrain.from_primitives([Flat(-50.0), Box(1.1, 1.2, -60.0, 0.0)])
    stump = Terrain.from_primitives([Flat(-3.0), Box(CORNER[0], 8.0, -3.0, CORNER[1])])
    q = np.zeros((2, 11))
    q[0, 1] = 0.3  # body bottom at -0.2: the spike's top (y = 0) is 0.2 m inside the body
    q[0, 3:] = [1.0, -0.1] * 4  # legs up and forward, clear of the spike
    q[1, 1] = 5.0
    q[1, 3:] = [0.5, -1.6] + [0.0, -0.1] * 3
    targets = q[:, 3:].copy()
    targets[1, 0] = 1.1  # swing leg 0's hip forward, into the corner
    return TerrainBatch.stack([spike, stump]), q, targets


def _run(on: bool):
    cfg = tq.ModelConfig(fixed_base=True, segment_contacts=on, body_outline=on)
    terrain, q, targets = _scenes()
    sim = tq.Simulator(2, cfg, terrain=terrain)
    sim.set_state(q)
    body, sides, seg_force = [], [], []
    for _ in range(40):
        sim.step(targets)
        body.append(sim.body_contacts[0])
        fk = sim.model.forward_kinematics(sim.get_state()[0][1:2])
        knee, foot = fk["knee"][0, 0], fk["foot"][0, 0]
        u = foot - knee
        sides.append(np.sign(u[0] * (CORNER[1] - knee[1]) - u[1] * (CORNER[0] - knee[0])))
        seg_force.append(np.linalg.norm(sim.segment_forces[1, 1]))
    return dict(body=np.array(body), sides=np.array(sides), hip=sim.get_state()[0][1, 3],
                seg_force=np.array(seg_force))


pytestmark = pytest.mark.usefixtures("f64")


@pytest.fixture(scope="module")
def runs(f64):
    return {on: _run(on) for on in (True, False)}


def test_spike_between_body_points_is_a_fall(runs):
    assert runs[True]["body"].all()
    assert not runs[False]["body"].any()  # the 5 + 5 body points straddle the spike


def test_shin_swept_into_a_stump_edge_is_stopped(runs):
    new, old = runs[True], runs[False]
    assert (new["sides"] == new["sides"][0]).all()  # the corner stays on the side it started
    assert new["seg_force"][-1] > 10.0  # the corner holds the leg against the PD's push
    assert (old["sides"] != old["sides"][0]).any()  # point contacts: the corner passes through the shin
    assert new["hip"] < old["hip"] - 0.1


def test_lidar_finds_a_thin_wall():
    wall = Terrain.from_primitives([Flat(0.0), Box(15.0, 15.05, 0.0, 3.0)])
    lc = tq.LidarConfig(n_rays=1, angle_min=-12.0, angle_max=-12.0, min_step=0.5)
    sim = tq.Simulator(1, lidar=lc, terrain=wall)
    q = sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.01, x=0.0)
    sim.set_state(q[None])
    o, ang = tq.lidar.ray_origins(q, lc)
    x_hit = o[0] + sim.lidar()[0, 0] * lc.max_range * np.cos(ang[0])
    y_wall = o[1] + (15.0 - o[0]) * np.tan(ang[0])
    assert 0.0 < y_wall < 3.0  # the ray meets the wall's face
    assert x_hit == pytest.approx(15.0, abs=1e-3)


def test_terrain_corners_are_box_corners_and_gap_edges():
    t = Terrain(heights=[0.0, 0.0, 1.0, 1.0], x0=0.0, dx=1.0, boxes=[[0.2, 0.4, -1.0, 0.5]], gaps=[[1.5, 2.5, -5.0]])
    c, n = terrain_corners_of(TerrainBatch.stack([t, Terrain.flat()]))
    assert n.tolist() == [6, 0]
    got = {tuple(np.round(p, 6)) for p in c[0, :6]}
    assert got == {(0.2, -1.0), (0.4, -1.0), (0.2, 0.5), (0.4, 0.5), (1.5, 0.5), (2.5, 1.0)}
