"""Terrain SDF primitives, the course generator and the LiDAR against analytic values."""
import math

import numpy as np
import pytest

import taichi_quad as tq
from taichi_quad.lidar import ray_endpoints, ray_origins
from taichi_quad.terrain import height_bounds

pytestmark = pytest.mark.usefixtures("f64")


def _sdf(terrain, pts):
    sim = tq.Simulator(1, tq.ModelConfig(), terrain=terrain)
    d, n = sim.sdf(np.asarray(pts, dtype=float)[None])
    return d[0], n[0]


def test_flat_and_sloped_heightfield_sdf():
    pts = np.array([[0.0, 2.0], [3.0, -0.5], [-50.0, 1.0], [80.0, 0.25]])
    d, n = _sdf(tq.Terrain.flat(0.0), pts)
    assert np.allclose(d, pts[:, 1], atol=1e-12)
    assert np.allclose(n, [[0, 1]] * 4)
    slope = 0.3
    xs = np.linspace(-10, 10, 41)
    t = tq.Terrain(heights=slope * xs, x0=-10, dx=0.5)
    p = np.array([[1.0, 2.0], [-3.0, -4.0]])
    d, n = _sdf(t, p)
    exact = (p[:, 1] - slope * p[:, 0]) / math.sqrt(1 + slope**2)
    assert np.allclose(d, exact, atol=1e-12)
    assert np.allclose(n, np.tile([-slope, 1.0], (2, 1)) / math.sqrt(1 + slope**2))


def test_box_sdf_inside_outside_and_corner():
    t = tq.Terrain.from_primitives([tq.Flat(-10.0), tq.Box(0.0, 2.0, 0.0, 1.0)])
    pts = np.array([[1.0, 1.5], [3.0, 0.5], [3.0, 2.0], [1.0, 0.9], [0.1, 0.5], [-1.0, -1.0]])
    d, n = _sdf(t, pts)
    expected = [0.5, 1.0, math.sqrt(2), -0.1, -0.1, math.sqrt(2)]
    assert np.allclose(d, expected, atol=1e-12)
    assert np.allclose(n[0], [0, 1]) and np.allclose(n[1], [1, 0])
    assert np.allclose(n[2], [1 / math.sqrt(2)] * 2) and np.allclose(n[3], [0, 1]) and np.allclose(n[4], [-1, 0])


def test_gap_sdf_walls_and_floor():
    t = tq.Terrain.from_primitives([tq.Flat(0.0), tq.Gap(0.0, 2.0, -5.0)])
    pts = np.array([[1.0, -1.0], [0.2, -3.0], [1.0, -4.8], [1.0, -6.0], [-1.0, -0.5], [3.0, 1.0]])
    d, n = _sdf(t, pts)
    # inside the pit: distance to the nearest wall or the floor; below the floor: solid
    expected = [1.0, 0.2, 0.2, -1.0, -0.5, 1.0]
    assert np.allclose(d, expected, atol=1e-12)
    assert np.allclose(n[1], [1, 0]) and np.allclose(n[2], [0, 1])


def test_taichi_sdf_matches_numpy_twin_on_random_courses():
    rng = np.random.default_rng(3)
    batch = tq.generate_courses(3, rng, tq.CourseConfig())
    sim = tq.Simulator(3, terrain=batch)
    pts = np.stack([rng.uniform(-5, 100, (3, 400)), rng.uniform(-6, 4, (3, 400))], -1)
    d, _ = sim.sdf(pts)
    for i in range(3):
        ref = tq.sdf_numpy(batch[i], pts[i])[0]
        assert np.allclose(d[i], ref, atol=1e-9)


def test_course_generator_layout():
    cfg = tq.CourseConfig()
    batch = tq.generate_courses(200, np.random.default_rng(0), cfg)
    assert batch.n == 200
    n_obst = batch.n_boxes + batch.n_gaps
    assert np.all(n_obst == 5)
    assert 0.3 < batch.n_gaps.mean() / 5 < 0.7  # both kinds occur
    assert abs(cfg.length - 93.33) < 0.01
    # flat start pad, and rough ground elsewhere
    xs = batch.x0[0] + batch.dx[0] * np.arange(batch.heights.shape[1])
    pad = xs < cfg.start_pad
    assert np.all(batch.heights[:, pad] == 0.0)
    assert batch.heights[:, ~pad].std() > 0.05
    widths = np.concatenate([batch.gaps[i, : batch.n_gaps[i], 1] - batch.gaps[i, : batch.n_gaps[i], 0] for i in range(200)])
    assert widths.min() >= cfg.gap_width[0] and widths.max() <= cfg.gap_width[1]
    flat = tq.generate_courses(4, np.random.default_rng(0), tq.CourseConfig(rough=False))
    assert np.all(flat.heights == 0.0)
    # fresh randomness: two draws differ
    again = tq.generate_courses(200, np.random.default_rng(1), cfg)
    assert not np.allclose(again.heights, batch.heights)


def test_next_obstacles_in_order_padded_and_past_ones_dropped():
    from taichi_quad.terrain import next_obstacles

    a = tq.Terrain.from_primitives([tq.Flat(0.0), tq.Box(20.0, 22.0, -1.0, 2.5), tq.Gap(10.0, 14.0, -6.0)])
    b = tq.Terrain.from_primitives([tq.Flat(0.5), tq.Gap(3.0, 4.0, -6.0)])
    batch = tq.TerrainBatch.stack([a, b])  # capacities of 1 box and 1 gap: fewer slots than asked for
    stump, x0, x1, top = next_obstacles(batch, np.array([5.0, 5.0]), 3)
    assert stump.shape == (2, 3)
    # env 0: the gap first (by its near edge), landing on the ground beyond it; then the box
    assert stump[0].tolist() == [False, True, False]
    assert x0[0, :2].tolist() == [10.0, 20.0] and x1[0, :2].tolist() == [14.0, 22.0]
    assert top[0, :2].tolist() == pytest.approx([0.0, 2.5])
    # env 1: its gap ended before x = 5, so nothing is ahead
    assert np.all(np.isinf(x0[1])) and not stump[1].any()
    # an obstacle that began behind x_from but ends beyond it is still listed
    stump, x0, x1, _top = next_obstacles(batch, np.array([12.0, 3.5]), 1, rows=[0, 1])
    assert (x0[:, 0].tolist(), x1[:, 0].tolist()) == ([10.0, 3.0], [14.0, 4.0])


def test_height_bound_is_an_upper_bound():
    rng = np.random.default_rng(5)
    batch = tq.generate_courses(4, rng, tq.CourseConfig())
    hb = height_bounds(batch.heights, batch.x0, batch.dx, batch.boxes, batch.n_boxes, 10.0)
    for i in range(4):
        t = batch[i]
        xs = t.x0 + t.dx * np.arange(len(t.heights))
        for j in range(0, len(xs), 7):
            probe_x = xs[j] + rng.uniform(-10.0, 10.0, 200)
            ys = np.linspace(-3, 6, 200)
            P = np.stack(np.meshgrid(probe_x, ys), -1).reshape(-1, 2)
            solid = P[t.sdf(P) < 0]
            if len(solid):
                assert solid[:, 1].max() <= hb[i, j] + 1e-9


def _level_robot(sim, y):
    q = np.zeros(11)
    q[1] = y
    q[3::2] = 0.4
    q[4::2] = -0.8
    sim.set_state(np.tile(q, (sim.n_envs, 1)))


def test_lidar_flat_ground_matches_analytic_distance():
    lc = tq.LidarConfig()
    sim = tq.Simulator(1, lidar=lc, terrain=tq.Terrain.flat(0.0))
    h = 7.0
    _level_robot(sim, h)
    d = sim.lidar()[0] * lc.max_range
    oy = h + lc.origin[1]
    exact = np.minimum(oy / np.sin(-lc.angles_rad), lc.max_range)
    assert np.all(np.abs(d - exact) < 1e-3), np.abs(d - exact).max()
    assert np.any(exact == lc.max_range) and np.any(exact < lc.max_range)  # both cases tested
    # the NumPy ray geometry (drawing, rendering) puts every hit on the ground
    q, _ = sim.get_state()
    o, ends = ray_endpoints(q[0], sim.lidar()[0], lc)
    hit = exact < lc.max_range
    assert np.allclose(o, q[0, :2] + np.array(lc.origin)) and np.all(np.abs(ends[hit, 1]) < 1e-3)


def test_lidar_box_face_and_pitch():
    lc = tq.LidarConfig(n_rays=9, angle_min=-40, angle_max=-5)
    ox = lc.origin[0]
    box_x = ox + 3.0
    t = tq.Terrain.from_primitives([tq.Flat(0.0), tq.Box(box_x, box_x + 2.0, -1.0, 6.0)])
    sim = tq.Simulator(1, lidar=lc, terrain=t)
    _level_robot(sim, 5.0)
    d = sim.lidar()[0] * lc.max_range
    oy = 5.0 + lc.origin[1]
    ang = lc.angles_rad
    # each ray hits the box's left face (x = box_x) if it is still above the top there, else
    # the box top (y = 6 is above the origin, so never) or the ground before the box
    t_face = 3.0 / np.cos(ang)
    y_face = oy + t_face * np.sin(ang)
    t_ground = oy / np.sin(-ang)
    exact = np.where(y_face > 0.0, t_face, t_ground)
    exact = np.minimum(exact, lc.max_range)
    assert np.all(np.abs(d - exact) < 1e-3), np.abs(d - exact).max()
    # pitch the body: body-frame rays turn with it
    q, _ = sim.get_state()
    q[0, 2] = -0.2
    sim.set_state(q)
    d2 = sim.lidar()[0] * lc.max_range
    o = np.array([q[0, 0], q[0, 1]]) + np.array([[math.cos(-0.2), -math.sin(-0.2)], [math.sin(-0.2), math.cos(-0.2)]]) @ np.array(lc.origin)
    a = ang - 0.2
    t_face = (box_x - o[0]) / np.cos(a)
    y_face = o[1] + t_face * np.sin(a)
    exact2 = np.minimum(np.where(y_face > 0.0, t_face, o[1] / np.sin(-a)), lc.max_range)
    assert np.all(np.abs(d2 - exact2) < 1e-3)


def test_lidar_sees_a_gap_as_deeper():
    lc = tq.LidarConfig()
    flat = tq.Simulator(1, lidar=lc, terrain=tq.Terrain.flat(0.0))
    ox = lc.origin[0]
    pit = tq.Simulator(1, lidar=lc, terrain=tq.Terrain.from_primitives([tq.Flat(0.0), tq.Gap(ox + 4, ox + 8, -8.0)]))
    for s in (flat, pit):
        _level_robot(s, 5.0)
    a, b = flat.lidar()[0], pit.lidar()[0]
    assert np.all(b >= a - 1e-6) and np.any(b > a + 0.05)


def test_set_terrain_per_env_and_capacity_errors():
    sim = tq.Simulator(3, max_boxes=2, max_gaps=2)
    t = tq.Terrain.from_primitives([tq.Flat(1.0), tq.Box(0.0, 1.0, 0.0, 3.0)])
    sim.set_terrain(t, env_ids=[1])
    d, _ = sim.sdf(np.array([[[0.5, 4.0]]] * 3))
    assert np.allclose(d[:, 0], [4.0, 1.0, 4.0])
    too_many = tq.Terrain.from_primitives([tq.Box(i, i + 0.5, 0, 1) for i in range(3)])
    with pytest.raises(ValueError, match="boxes"):
        sim.set_terrain(too_many, env_ids=[0])
    with pytest.raises(ValueError, match="samples"):
        sim.set_terrain(tq.Terrain(heights=np.zeros(10_000), dx=0.1), env_ids=[0])
    with pytest.raises(ValueError, match="boxes"):
        tq.Terrain(heights=[0, 0], boxes=[[1.0, 0.0, 0.0, 1.0]])


def _unsorted_terrain(rng):
    """A terrain whose boxes and gaps are given out of order, some boxes overlapping."""
    xs = rng.permutation(np.arange(6)) * 7.0 + rng.uniform(0, 2, 6)
    boxes = [tq.Box(x, x + rng.uniform(0.5, 3.0), -2.0, rng.uniform(0.3, 2.0)) for x in xs[:4]]
    boxes.append(tq.Box(xs[0] + 0.2, xs[0] + 5.0, -2.0, 0.6))  # overlaps the first one
    gaps = [tq.Gap(x, x + rng.uniform(1.0, 3.0), -4.0) for x in xs[4:]]
    return tq.Terrain.from_primitives([tq.Flat(0.0)] + boxes + gaps)


def test_sdf_with_unsorted_overlapping_obstacles_matches_numpy_twin():
    """Obstacles in any order, overlapping: the device SDF is the NumPy twin's."""
    rng = np.random.default_rng(5)
    t = _unsorted_terrain(rng)
    pts = np.stack([rng.uniform(-2, 45, 600), rng.uniform(-5, 3, 600)], -1)
    d, _ = _sdf(t, pts)
    assert np.allclose(d, tq.sdf_numpy(t, pts)[0], atol=1e-9)


def _brute_force_hit(terrain, o, u, max_range):
    """The first t where the ray o + t u enters the solid of the NumPy SDF: a fine sampling,
    refined by bisection; None if it does not within ``max_range``."""
    ts = np.linspace(0.0, max_range, 40001)
    inside = np.nonzero(tq.sdf_numpy(terrain, o + ts[:, None] * u)[0] < 0)[0]
    if len(inside) == 0:
        return None
    lo, hi = ts[max(inside[0] - 1, 0)], ts[inside[0]]
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if tq.sdf_numpy(terrain, (o + mid * u)[None])[0][0] > 0 else (lo, mid)
    return lo


def _assert_brute_force(got, q, terrain, lc):
    """Every reading of ``got`` (n, rays) for states q on ``terrain`` is the brute-force hit."""
    origins, angles = ray_origins(q, lc)
    for e in range(len(q)):
        for r, a in enumerate(angles[e]):
            hit = _brute_force_hit(terrain, origins[e], np.array([math.cos(a), math.sin(a)]), lc.max_range)
            if hit is None:
                assert got[e, r] == pytest.approx(1.0, abs=1e-6)
            else:
                assert got[e, r] * lc.max_range == pytest.approx(hit, abs=2e-3), (e, r)


def test_lidar_on_unsorted_obstacles_matches_a_brute_force_ray():
    """Every ray's hit agrees with a fine sampling of the NumPy SDF along the ray, refined by
    bisection (obstacles in any order, overlapping)."""
    rng = np.random.default_rng(7)
    t = _unsorted_terrain(rng)
    lc = tq.LidarConfig()
    n = 4
    sim = tq.Simulator(n, lidar=lc, terrain=t)
    q = np.tile(sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.3, x=0.0), (n, 1))
    q[:, 0] = np.linspace(-1.0, 30.0, n)
    sim.set_state(q)
    _assert_brute_force(sim.lidar(), q, t, lc)


def test_pool_courses_write_the_same_terrain_as_taken_batches():
    """``random_courses(pool)`` uploads tables the pool computed once per batch: the device
    terrain is the same as writing ``pool.take(k)`` (across pool refills too)."""
    a, b = tq.Simulator(8), tq.Simulator(8)
    pa = tq.CoursePool(np.random.default_rng(9), size=5)
    pb = tq.CoursePool(np.random.default_rng(9), size=5)
    rng = np.random.default_rng(10)
    for _ in range(6):
        ids = np.sort(rng.choice(8, size=3, replace=False))
        got = a.random_courses(pa, env_ids=ids)
        want = pb.take(3)
        b.set_terrain(want, ids)
        for f in ("heights", "boxes", "gaps", "n_boxes", "n_gaps", "end_x"):
            assert np.array_equal(getattr(got, f), getattr(want, f)), f
    ta, tb = a.terrain.to_numpy(), b.terrain.to_numpy()
    assert set(ta) == {"h", "hbound", "boxes", "gaps", "n_boxes", "n_gaps", "corners", "n_corners", "x0", "dx", "end_x"}
    for name in ta:
        assert np.array_equal(ta[name], tb[name]), name


def test_exact_lidar_matches_a_brute_force_ray_and_the_march_on_courses():
    """The analytic cast (method="exact") against a fine sampling of the NumPy SDF along each
    ray (obstacles in any order, overlapping) and against the march on random courses."""
    rng = np.random.default_rng(7)
    t = _unsorted_terrain(rng)
    lc = tq.LidarConfig(method="exact")
    n = 4
    sim = tq.Simulator(n, lidar=lc, terrain=t)
    q = np.tile(sim.model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.3, x=0.0), (n, 1))
    q[:, 0] = np.linspace(-1.0, 30.0, n)
    q[:, 2] = np.linspace(-0.3, 0.3, n)  # pitched both ways: rays at many angles
    sim.set_state(q)
    _assert_brute_force(sim.lidar(), q, t, lc)
    # on random challenging courses both methods agree within the march's step, except where
    # the march ran out of steps (a steep ray down a gap's wall reads "nothing hit"): there the
    # exact cast is the brute-force answer
    courses = tq.generate_courses(8, np.random.default_rng(3), tq.courses.course_config("challenging"))
    sims = {m: tq.Simulator(8, lidar=tq.LidarConfig(method=m), terrain=courses) for m in ("march", "exact")}
    q = np.tile(sims["march"].model.stance_q(*tq.config.DEFAULT_STANCE, height_above=0.5, x=0.0), (8, 1))
    n_rays, odd = 0, []
    for k in range(12):
        q[:, 0] = 10.0 + 7.0 * k + rng.uniform(0, 3, 8)
        q[:, 2] = rng.uniform(-0.3, 0.3, 8)
        for s in sims.values():
            s.set_state(q)
        march, exact = sims["march"].lidar(), sims["exact"].lidar()
        n_rays += march.size
        for e, r in np.argwhere(np.abs(march - exact) * lc.max_range >= lc.min_step):
            assert march[e, r] == 1.0, (march[e, r], exact[e, r])  # only a march out of steps differs
            odd.append((q[e].copy(), r, exact[e, r], e))
    assert len(odd) <= 0.02 * n_rays
    for qe, r, got_r, e in odd:
        o, ang = ray_origins(qe, lc)
        hit = _brute_force_hit(courses[int(e)], o, np.array([math.cos(ang[r]), math.sin(ang[r])]), lc.max_range)
        assert got_r * lc.max_range == pytest.approx(hit, abs=2e-3)


def test_exact_lidar_sees_a_thin_wall_the_old_march_steps_over():
    lc = tq.LidarConfig(n_rays=1, angle_min=-10.0, angle_max=-10.0)
    ox = lc.origin[0]
    # a 5 cm thin, 5.5 m tall wall 6 m ahead of the front face
    t = tq.Terrain.from_primitives([tq.Flat(0.0), tq.Box(ox + 6.0, ox + 6.05, -1.0, 4.5)])
    out = {}
    for name, cfg in (("exact", tq.LidarConfig(n_rays=1, angle_min=-10.0, angle_max=-10.0, method="exact")),
                      ("old march", tq.LidarConfig(n_rays=1, angle_min=-10.0, angle_max=-10.0, safe_steps=False,
                                                   min_step=0.5))):
        sim = tq.Simulator(1, lidar=cfg, terrain=t)
        _level_robot(sim, 5.0)
        out[name] = sim.lidar()[0, 0] * cfg.max_range
    oy = 5.0 + lc.origin[1]
    a = math.radians(-10.0)
    want = 6.0 / math.cos(a)
    assert 0.0 < oy + want * math.sin(a) < 4.5  # the ray meets the wall, above the ground
    assert out["exact"] == pytest.approx(want, abs=1e-3)
    assert out["old march"] > want + 0.5, out  # stepped over it
    with pytest.raises(ValueError, match="method"):
        tq.LidarConfig(method="raytrace")
