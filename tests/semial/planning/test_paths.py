import numpy as np
import pytest

from semial.planning.paths import (
    LegPlanner,
    NoPathError,
    PathPlannerConfig,
    PathPlanningError,
    inflate_height_field,
)
from sim3d.flight import FlightConfig
from sim3d.scene import Scene

GSD = 0.5
BOX = (25.0, 35.0, 20.0, 40.0)  # x0, x1, y0, y1 metres


def box_scene(height: float, size=(60.0, 60.0), boxes=None) -> Scene:
    """Flat ground at z = 0 with boxes (x0, x1, y0, y1, top) aligned to the pixel grid."""
    w, h = round(size[0] / GSD), round(size[1] / GSD)
    dsm = np.zeros((h, w), np.float32)
    for x0, x1, y0, y1, top in boxes if boxes is not None else [(*BOX, height)]:
        dsm[h - round(y1 / GSD) : h - round(y0 / GSD), round(x0 / GSD) : round(x1 / GSD)] = top
    return Scene(np.zeros((h, w, 3), np.uint8), dsm, np.zeros((h, w), np.uint8), GSD)


def legs_for(scene: Scene, **flight) -> LegPlanner:
    return PathPlannerConfig().build(scene, FlightConfig(**flight).build())


def box_distance(points: np.ndarray, top: float) -> np.ndarray:
    """Exact 3D distance (N,) from points (N, 3) to the solid box BOX x (-inf, top]."""
    x0, x1, y0, y1 = BOX
    dx = np.maximum.reduce([x0 - points[:, 0], np.zeros(len(points)), points[:, 0] - x1])
    dy = np.maximum.reduce([y0 - points[:, 1], np.zeros(len(points)), points[:, 1] - y1])
    dz = np.maximum(points[:, 2] - top, 0.0)
    return np.sqrt(dx**2 + dy**2 + dz**2)


def dense(points: np.ndarray, step: float = 0.05) -> np.ndarray:
    out = [points[:1]]
    for a, b in zip(points[:-1], points[1:], strict=True):
        n = max(int(np.ceil(np.linalg.norm(b - a) / step)), 1)
        out.append(a + np.linspace(0, 1, n + 1)[1:, None] * (b - a))
    return np.concatenate(out)


# --- inflation -------------------------------------------------------------------------------
@pytest.mark.parametrize("radius, count", [(0.0, 1), (0.9, 1), (1.0, 5), (1.5, 9), (2.0, 13)])
def test_inflate_height_field_is_a_disc(radius, count):
    spike = np.zeros((7, 7))
    spike[3, 3] = 1.0
    out = inflate_height_field(spike, radius)
    i, j = np.mgrid[-3:4, -3:4]
    np.testing.assert_array_equal(out, (i**2 + j**2 <= radius**2).astype(float))
    assert out.sum() == count


def test_inflate_height_field_keeps_the_maximum_and_edges():
    a = np.arange(20.0).reshape(4, 5)
    out = inflate_height_field(a, 1.0)
    # Plus-shaped neighbourhood, borders extended.
    assert out[0, 0] == max(a[0, 0], a[0, 1], a[1, 0])
    assert out[3, 4] == 19.0
    assert out[1, 1] == a[2, 1]
    assert out.dtype == a.dtype


# --- validity --------------------------------------------------------------------------------
def test_floor_on_flat_ground_is_the_minimum_altitude():
    legs = legs_for(box_scene(0.0, boxes=[]))
    # Ground 0 + clearance 5 + margin 0.125 < min altitude 10.
    assert legs.check_step_m == 0.25
    np.testing.assert_array_equal(legs.floor_z([1.0, 30.0, 59.9], [1.0, 30.0, 0.1]), 10.0)
    assert legs.floor_z(-0.1, 30.0) == np.inf
    v = legs.valid(
        np.array(
            [
                [30, 30, 10.0],
                [30, 30, 9.99],
                [30, 30, 60],
                [30, 30, 60.01],
                [60.01, 30, 20],
                [30, -0.01, 20],
            ]
        )
    )
    np.testing.assert_array_equal(v, [True, False, True, False, False, False])


def test_floor_around_a_box():
    legs = legs_for(box_scene(20.0))
    # On the roof: 20 m + clearance 5 m + half a check step 0.125 m.
    assert legs.floor_z(30.0, 30.0) == pytest.approx(25.125)
    # 4 m west of the wall is inside the inflation radius 5 + 0.125 + 0.707 m.
    assert legs.floor_z(21.0, 30.0) == pytest.approx(25.125)
    # 7.1 m west of the wall is outside it (pixel centre 7.25 m away).
    assert legs.floor_z(17.9, 30.0) == 10.0


def test_floor_is_infinite_where_the_roof_is_above_the_maximum_altitude():
    legs = legs_for(box_scene(50.0), max_altitude_m=40.0)
    assert legs.floor_z(30.0, 30.0) == np.inf
    assert "above the maximum altitude" in legs.why_invalid(np.array([30.0, 30.0, 39.0]))


def test_why_invalid_names_the_problem():
    legs = legs_for(box_scene(20.0))
    assert legs.why_invalid(np.array([10.0, 10.0, 20.0])) is None
    assert "outside the scene" in legs.why_invalid(np.array([-1.0, 10.0, 20.0]))
    assert "above the maximum altitude 60.0" in legs.why_invalid(np.array([10.0, 10.0, 61.0]))
    assert "below the minimum altitude 10.0" in legs.why_invalid(np.array([10.0, 10.0, 9.0]))
    msg = legs.why_invalid(np.array([30.0, 30.0, 24.0]))
    assert "closer than the clearance 5.0 m" in msg and "25.12 m" in msg


def test_densify_keeps_vertices_and_bounds_the_step():
    legs = legs_for(box_scene(0.0, boxes=[]))
    pts = legs.densify(np.array([[0, 0, 0], [1, 0, 0], [1, 0, 0.5]]), 0.3)
    # 1 m in ceil(1 / 0.3) = 4 pieces, 0.5 m in 2 pieces: 4 + 2 + 1 samples.
    expected_x = [0, 0.25, 0.5, 0.75, 1, 1, 1]
    expected_z = [0, 0, 0, 0, 0, 0.25, 0.5]
    np.testing.assert_allclose(pts, np.column_stack([expected_x, np.zeros(7), expected_z]))


def test_segments_valid_checks_between_vertices():
    legs = legs_for(box_scene(20.0))
    high = [[10, 30, 30.0], [50, 30, 30.0]]  # 30 m > 25.125 m over the roof
    low = [[10, 30, 20.0], [50, 30, 20.0]]  # both ends valid, the middle crosses the box
    np.testing.assert_array_equal(legs.segments_valid(np.array(high)), [True])
    assert legs.valid(np.array(low)).all()
    np.testing.assert_array_equal(legs.segments_valid(np.array(low)), [False])
    path = np.array([[10, 30, 20.0], [10, 30, 30.0], [50, 30, 30.0], [50, 30, 20.0]])
    np.testing.assert_array_equal(legs.segments_valid(path), [True, True, True])
    assert legs.path_valid(path)
    assert not legs.path_valid(np.array(low))


# --- legs ------------------------------------------------------------------------------------
def test_make_leg_times_stop_at_every_vertex():
    legs = legs_for(box_scene(0.0, boxes=[]))
    leg = legs.make_leg([[0, 0, 20], [10, 0, 20], [10, 1, 20]])
    assert leg.length_m == pytest.approx(11.0)
    assert leg.time_s == pytest.approx(6.0 + 2 * np.sqrt(0.5))
    assert not leg.points.flags.writeable


def test_free_leg_is_straight():
    legs = legs_for(box_scene(0.0, boxes=[]))
    leg = legs.plan(
        np.array([10.0, 10.0, 20.0]), np.array([50.0, 10.0, 20.0]), np.random.default_rng(0)
    )
    np.testing.assert_array_equal(leg.points, [[10, 10, 20], [50, 10, 20]])
    assert leg.points.dtype == np.float64
    assert leg.length_m == 40.0 and leg.time_s == pytest.approx(21.0)


@pytest.mark.parametrize("planner", ["rrtconnect", "rrt"])
def test_leg_around_a_building_taller_than_the_ceiling_clears_it(planner):
    scene = box_scene(50.0)
    legs = PathPlannerConfig(planner=planner).build(
        scene, FlightConfig(max_altitude_m=40.0).build()
    )
    start, goal = np.array([5.0, 30.0, 20.0]), np.array([55.0, 30.0, 20.0])
    leg = legs.plan(start, goal, np.random.default_rng(3))
    assert leg.points.shape[0] >= 3  # had to turn
    np.testing.assert_array_equal(leg.points[0], start)
    np.testing.assert_array_equal(leg.points[-1], goal)
    samples = dense(leg.points, 0.05)
    assert box_distance(samples, 50.0).min() >= 5.0  # clear of the building
    assert samples[:, 2].min() >= 10.0 and samples[:, 2].max() <= 40.0
    assert samples[:, :2].min() >= 0.0 and samples[:, :2].max() <= 60.0
    assert leg.length_m > 50.0
    assert leg.time_s == pytest.approx(legs.flight.path_time(leg.points))


def test_leg_planning_is_deterministic_under_a_seed():
    legs = legs_for(box_scene(50.0), max_altitude_m=40.0)
    start, goal = np.array([5.0, 30.0, 20.0]), np.array([55.0, 30.0, 20.0])
    a = legs.plan(start, goal, np.random.default_rng(11))
    b = legs.plan(start, goal, np.random.default_rng(11))
    np.testing.assert_array_equal(a.points, b.points)
    assert a.time_s == b.time_s


def test_leg_over_a_low_building_climbs_over_or_around_it():
    legs = legs_for(box_scene(20.0))
    leg = legs.plan(
        np.array([5.0, 30.0, 15.0]), np.array([55.0, 30.0, 15.0]), np.random.default_rng(0)
    )
    assert box_distance(dense(leg.points), 20.0).min() >= 5.0


def test_invalid_goal_and_start_are_reported():
    legs = legs_for(box_scene(50.0), max_altitude_m=40.0)
    rng = np.random.default_rng(0)
    with pytest.raises(NoPathError, match="goal is not valid.*closer than the clearance"):
        legs.plan(np.array([5.0, 30.0, 20.0]), np.array([30.0, 30.0, 30.0]), rng)
    with pytest.raises(PathPlanningError, match="start is not valid") as err:
        legs.plan(np.array([5.0, 30.0, 5.0]), np.array([55.0, 30.0, 20.0]), rng)
    assert not isinstance(err.value, NoPathError)
    with pytest.raises(PathPlanningError, match=r"finite \(3,\) point"):
        legs.plan(np.array([5.0, 30.0]), np.array([55.0, 30.0, 20.0]), rng)


def test_goal_inside_a_small_ring_is_invalid():
    walls = [(40, 50, 40, 41, 50), (40, 50, 49, 50, 50), (40, 41, 40, 50, 50), (49, 50, 40, 50, 50)]
    legs = PathPlannerConfig(attempts=2, max_motion_checks=300).build(
        box_scene(0.0, boxes=walls), FlightConfig(max_altitude_m=40.0).build()
    )
    # The inflated walls fill the 8 m wide inside of the ring: the goal itself is invalid.
    with pytest.raises(NoPathError, match="goal is not valid"):
        legs.plan(
            np.array([5.0, 5.0, 20.0]), np.array([45.0, 45.0, 20.0]), np.random.default_rng(0)
        )


def test_enclosed_but_valid_goal_exhausts_the_attempts():
    walls = [(20, 50, 20, 21, 50), (20, 50, 49, 50, 50), (20, 21, 20, 50, 50), (49, 50, 20, 50, 50)]
    legs = PathPlannerConfig(attempts=2, max_motion_checks=200).build(
        box_scene(0.0, boxes=walls), FlightConfig(max_altitude_m=40.0).build()
    )
    goal = np.array([35.0, 35.0, 20.0])
    assert legs.why_invalid(goal) is None
    with pytest.raises(NoPathError, match="after 2 rrtconnect attempts"):
        legs.plan(np.array([5.0, 5.0, 20.0]), goal, np.random.default_rng(0))


def test_unflyable_scene_is_refused():
    with pytest.raises(PathPlanningError, match="no point of scene"):
        legs_for(box_scene(0.0, boxes=[(0, 60, 0, 60, 58.0)]))


@pytest.mark.parametrize(
    "fields, match",
    [
        ({"planner": "prm"}, "unknown OMPL planner 'prm'"),
        ({"check_step_m": 0.0}, "check_step_m"),
        ({"attempts": 0}, "attempts"),
        ({"time_limit_s": -1.0}, "time_limit_s"),
    ],
)
def test_config_refuses_bad_values(fields, match):
    with pytest.raises(PathPlanningError, match=match):
        PathPlannerConfig(**fields)


def column_distance(scene: Scene, points: np.ndarray) -> np.ndarray:
    """Exact 3D distance (N,) from points (N, 3) to the DSM seen as square pixel columns."""
    h, w = scene.shape
    cx, cy = scene.to_xy(*np.meshgrid(np.arange(w), np.arange(h)))
    cx, cy, top = cx.ravel(), cy.ravel(), scene.dsm.ravel().astype(float)
    half = scene.gsd / 2
    dx = np.maximum(np.abs(points[:, :1] - cx) - half, 0.0)
    dy = np.maximum(np.abs(points[:, 1:2] - cy) - half, 0.0)
    dz = np.maximum(points[:, 2:] - top, 0.0)
    return np.sqrt(dx**2 + dy**2 + dz**2).min(axis=1)


@pytest.mark.parametrize("terrain", ["rough", "pillars"])
def test_segments_passing_the_check_clear_every_column(terrain):
    # Rough terrain exercises the fine stage of the check, sparse pillars the coarse one.
    rng = np.random.default_rng(5)
    if terrain == "rough":
        dsm = rng.uniform(0.0, 8.0, (40, 40)).astype(np.float32)
    else:
        dsm = np.zeros((40, 40), np.float32)
        dsm[rng.integers(0, 40, 12), rng.integers(0, 40, 12)] = 9.0
    scene = Scene(np.zeros((40, 40, 3), np.uint8), dsm, np.zeros((40, 40), np.uint8), GSD)
    legs = legs_for(scene, min_altitude_m=1.0, max_altitude_m=20.0, clearance_m=2.0)
    a = rng.uniform([0, 0, 3], [20, 20, 13], (100, 3))
    b = a + rng.uniform([-6, -6, -2], [6, 6, 2], (100, 3))
    pairs = np.empty((200, 3))
    pairs[0::2], pairs[1::2] = a, b
    ok = legs.segments_valid(pairs)[0::2] & legs.valid(a)
    single = [legs.segment_valid(s, e) for s, e in zip(a, b, strict=True)]
    np.testing.assert_array_equal(single, legs.segments_valid(pairs)[0::2])
    assert 10 <= ok.sum() <= 90  # the check accepts some segments and refuses others
    samples = np.concatenate(
        [dense(np.stack([s, e]), 0.02) for s, e in zip(a[ok], b[ok], strict=True)]
    )
    assert column_distance(scene, samples).min() >= 2.0
    # And it refuses every segment that dips under the floor somewhere.
    for s, e in zip(a[~ok], b[~ok], strict=True):
        if legs.valid(np.stack([s, e])).all():
            assert not legs.valid(dense(np.stack([s, e]), 0.02)).all()
