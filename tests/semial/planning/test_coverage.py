import numpy as np
import pytest

from semial.planning.base import PlanningContext
from semial.planning.coverage import (
    CoverageConfig,
    CoveragePlanner,
    coverage_waypoints,
    lane_positions,
    lawnmower,
)
from semial.planning.paths import PathPlanningError
from sim3d.flight import FlightConfig
from sim3d.scene import Scene

GSD = 1.0


def scene_with(boxes=(), size=(100, 60)) -> Scene:
    """Flat ground at z = 0 of size (x, y) metres with boxes (x0, x1, y0, y1, top)."""
    w, h = round(size[0] / GSD), round(size[1] / GSD)
    dsm = np.zeros((h, w), np.float32)
    for x0, x1, y0, y1, top in boxes:
        dsm[h - round(y1 / GSD) : h - round(y0 / GSD), round(x0 / GSD) : round(x1 / GSD)] = top
    return Scene(np.zeros((h, w, 3), np.uint8), dsm, np.zeros((h, w), np.uint8), GSD)


@pytest.fixture
def flat() -> PlanningContext:
    return PlanningContext.from_scene(scene_with())


def test_lane_positions_spread_evenly_and_touch_the_edges():
    # 30 m images over 100 m at most 24 m apart: centres span 15..85 m, 70 / 24 -> 3 gaps.
    np.testing.assert_allclose(lane_positions(0, 100, 30, 24), [15, 115 / 3, 185 / 3, 85])
    np.testing.assert_allclose(lane_positions(10, 40, 30, 24), [25])  # exactly one image
    np.testing.assert_allclose(lane_positions(0, 20, 30, 24), [10])  # narrower than one
    np.testing.assert_allclose(lane_positions(0, 78, 30, 24), [15, 39, 63])  # exact fit
    with pytest.raises(PathPlanningError, match="hi > lo"):
        lane_positions(5, 5, 30, 24)


def test_lawnmower_orders():
    xs, ys = [1.0, 2.0], [10.0, 20.0]
    np.testing.assert_array_equal(
        lawnmower(xs, ys, "x", "sw"), [[1, 10], [2, 10], [2, 20], [1, 20]]
    )
    np.testing.assert_array_equal(
        lawnmower(xs, ys, "x", "ne"), [[2, 20], [1, 20], [1, 10], [2, 10]]
    )
    np.testing.assert_array_equal(
        lawnmower(xs, ys, "y", "sw"), [[1, 10], [1, 20], [2, 20], [2, 10]]
    )
    np.testing.assert_array_equal(
        lawnmower(xs, ys, "y", "se"), [[2, 10], [2, 20], [1, 20], [1, 10]]
    )
    with pytest.raises(PathPlanningError, match="corner"):
        lawnmower(xs, ys, "x", "north")


def test_waypoints_from_the_footprint_and_overlap(flat):
    wp = coverage_waypoints(CoverageConfig(altitude_m=15.0, overlap=0.2), flat)
    # 90 degree camera at 15 m: 30 m footprint, spacing 24 m; x lanes 15..85 m (4 images),
    # y 15..45 m (30 / 24 -> 2 gaps, 3 lanes).
    xs = [15, 115 / 3, 185 / 3, 85]
    assert wp.shape == (12, 3)
    np.testing.assert_allclose(wp[:4], np.column_stack([xs, [15] * 4, [15] * 4]))
    np.testing.assert_allclose(wp[4:8, 0], xs[::-1])
    np.testing.assert_allclose(wp[4:8, 1], 30.0)
    np.testing.assert_allclose(wp[8:, 1], 45.0)
    np.testing.assert_allclose(wp[:, 2], 15.0)


def test_waypoints_with_margin_and_corner(flat):
    wp = coverage_waypoints(
        CoverageConfig(
            altitude_m=15.0, overlap=0.5, margin_m=5.0, start_corner="ne", orientation="y"
        ),
        flat,
    )
    # Area 5..95 x 5..55 m; spacing 15 m: x centres 20..80 (60 / 15 = 4 gaps), y 20..40.
    np.testing.assert_allclose(wp[0], [80, 40, 15])
    np.testing.assert_allclose(wp[:3, 1], [40, 30, 20])  # first lane runs south
    np.testing.assert_allclose(wp[3:6, 1], [20, 30, 40])
    np.testing.assert_allclose(np.unique(wp[:, 0]), [20, 35, 50, 65, 80])
    assert len(wp) == 15


def test_waypoints_over_a_tall_roof_are_lifted():
    ctx = PlanningContext.from_scene(scene_with([(5, 25, 5, 22, 28.0)]))
    wp = coverage_waypoints(CoverageConfig(altitude_m=15.0), ctx)
    # The first waypoint (15, 15) is over the 28 m roof: 28 + 5 m clearance + 0.25 m margin.
    np.testing.assert_allclose(wp[0], [15, 15, 33.25])
    np.testing.assert_allclose(wp[1:, 2], 15.0)


def test_waypoints_over_an_unflyable_roof_are_dropped():
    ctx = PlanningContext.from_scene(
        scene_with([(5, 25, 5, 22, 50.0)]), flight=FlightConfig(max_altitude_m=40.0)
    )
    wp = coverage_waypoints(CoverageConfig(altitude_m=15.0), ctx)
    assert len(wp) == 11
    assert not np.any(np.all(np.isclose(wp[:, :2], [15, 15]), axis=1))


def test_planner_flies_the_pattern_in_order_then_stops(flat):
    planner = CoverageConfig(altitude_m=15.0).build(flat)
    assert isinstance(planner, CoveragePlanner)
    rng = np.random.default_rng(0)
    position = np.array([0.5, 0.5, 15.0])
    legs = []
    while (leg := planner.next_leg(flat, position, 1e6, rng)) is not None:
        legs.append(leg)
        position = leg.end
    assert len(legs) == 12
    np.testing.assert_array_equal(legs[0].start, [0.5, 0.5, 15.0])  # the first leg is charged
    for leg, wp in zip(legs, planner.waypoints, strict=True):
        np.testing.assert_array_equal(leg.end, wp)
        assert leg.points.shape == (2, 3)  # flat ground: straight legs
    # Along a lane: 70 / 3 m legs, 70 / 6 + 1 s each.
    assert legs[1].time_s == pytest.approx(70 / 6 + 1)
    assert planner.next_leg(flat, position, 1e6, rng) is None


def test_planner_stops_when_the_next_leg_does_not_fit(flat):
    planner = CoverageConfig(altitude_m=15.0).build(flat)
    rng = np.random.default_rng(0)
    start = np.array([15.0, 5.0, 15.0])
    # First leg 10 m straight north: 10 / 2 + 1 = 6 s.
    assert planner.next_leg(flat, start, 5.9, rng) is None
    assert planner.next_leg(flat, start, 1e6, rng) is None  # the mission is over


def test_planner_skips_a_waypoint_it_is_already_at(flat):
    planner = CoverageConfig(altitude_m=15.0).build(flat)
    leg = planner.next_leg(flat, planner.waypoints[0].copy(), 1e6, np.random.default_rng(0))
    np.testing.assert_array_equal(leg.end, planner.waypoints[1])


@pytest.mark.parametrize(
    "fields, match",
    [
        ({"start_corner": "n"}, "start_corner"),
        ({"orientation": "z"}, "orientation"),
        ({"overlap": 1.0}, "overlap"),
        ({"margin_m": -1.0}, "margin_m"),
    ],
)
def test_config_refuses_bad_values(fields, match):
    with pytest.raises(PathPlanningError, match=match):
        CoverageConfig(**fields)


def test_build_refuses_an_altitude_outside_the_limits(flat):
    with pytest.raises(PathPlanningError, match=r"outside the flight's altitude limits \[10.0"):
        CoverageConfig(altitude_m=80.0).build(flat)
    with pytest.raises(PathPlanningError, match="leaves nothing"):
        CoverageConfig(margin_m=30.0).build(flat)
