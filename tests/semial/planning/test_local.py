import numpy as np
import pytest

from semial.config_io import ConfigError
from semial.planning import PlanningContext, StartError, planner_config
from semial.planning.local import (
    DIRECTIONS,
    LocalConfig,
    border_intrinsics,
    clip_to_footprint_inside,
)
from semial.planning.paths import PathPlanningError
from sim3d.camera import Intrinsics
from tests.semial.planning.map_fixtures import (
    box_scene,
    east_uncertain,
    fly,
    fuse_leg_end,
    mapped_context,
)

HOUSE = (10, 25, 10, 20, 20.0)


@pytest.fixture(scope="module")
def scene():
    """Overrides conftest's scene: a low house instead of the tower."""
    return box_scene((HOUSE,))


def test_border_intrinsics_span_the_top_strip():
    k = Intrinsics.from_fov(400, 400, 90)
    strip = border_intrinsics(k, 32, 0.25)
    assert (strip.width, strip.height) == (32, 8)
    # same horizontal field of view; the strip's rays cover the top quarter of the image
    assert strip.fov_deg[0] == pytest.approx(90.0)
    top = (0 - strip.cy) / strip.fy
    bottom = (strip.height - strip.cy) / strip.fy
    assert top == pytest.approx((0 - k.cy) / k.fy)
    assert bottom == pytest.approx((100 - k.cy) / k.fy)


@pytest.mark.parametrize("uncertain_east", [True, False])
def test_moves_towards_the_border_of_higher_uncertainty(scene, renderer, uncertain_east):
    landscape = east_uncertain if uncertain_east else (lambda x, y: east_uncertain(120 - x, y))
    ctx = mapped_context(scene, renderer, landscape)
    planner = LocalConfig().build(ctx)
    start = np.array([60.0, 45.0, 30.0])
    leg = planner.next_leg(ctx, start, 500.0, np.random.default_rng(0))
    best = int(np.argmax(planner.last_scores))
    assert DIRECTIONS[best].tolist() == ([1.0, 0.0] if uncertain_east else [-1.0, 0.0])
    # 50 m towards the uncertain side, clipped so that the 60 m footprint stays inside the
    # 120 m wide scene (x in [30, 90]), same height
    expected = start + [30.0 if uncertain_east else -30.0, 0.0, 0.0]
    np.testing.assert_allclose(leg.end, expected)
    north, west, south, east = planner.last_scores
    assert north == pytest.approx(south, rel=1e-6)  # symmetric landscape along y


def test_defaults_are_the_references_local_image_planner():
    # 50 m steps and 10 px edges of a 400 px image with a 60 m footprint at 30 m
    cfg = LocalConfig()
    assert cfg.step * 60.0 == pytest.approx(50.0)
    assert cfg.border * 400 == pytest.approx(10.0)
    strip = border_intrinsics(Intrinsics.from_fov(200, 200, 90), 32, cfg.border)
    assert (strip.width, strip.height) == (32, 2)


def test_step_length_follows_the_step_share(scene, renderer):
    ctx = mapped_context(scene, renderer, east_uncertain)
    planner = LocalConfig(step=0.25).build(ctx)
    start = np.array([45.0, 45.0, 30.0])
    leg = planner.next_leg(ctx, start, 500.0, np.random.default_rng(0))
    np.testing.assert_allclose(leg.end, start + [15.0, 0.0, 0.0])  # a quarter of 60 m east


def test_clip_to_footprint_inside():
    xy = np.array([[-5.0, 10.0], [100.0, 45.0], [60.0, 89.0]])
    out = clip_to_footprint_inside(xy, (120.0, 90.0), (60.0, 40.0))
    np.testing.assert_allclose(out, [[30.0, 20.0], [90.0, 45.0], [60.0, 70.0]])
    # a side shorter than the footprint: its centre
    np.testing.assert_allclose(
        clip_to_footprint_inside(xy[:1], (50.0, 90.0), (60.0, 40.0)), [[25.0, 20.0]]
    )


def test_at_the_edge_it_takes_the_next_best_border(scene, renderer):
    # uncertainty rising eastwards, but the vehicle already stands where its footprint
    # touches the east edge: it turns north or south (higher mean than the west strip)
    ctx = mapped_context(scene, renderer, lambda x, y: (x / 150.0).astype(np.float32))
    planner = LocalConfig().build(ctx)
    start = np.array([90.0, 45.0, 30.0])
    leg = planner.next_leg(ctx, start, 500.0, np.random.default_rng(0))
    assert int(np.argmax(planner.last_scores)) == 3  # east scores best
    north, west, south, _ = planner.last_scores
    assert north > west and south > west
    np.testing.assert_allclose(leg.end[0], 90.0)
    assert leg.end[1] in (pytest.approx(30.0), pytest.approx(60.0))  # 50 m, clipped


def test_whole_mission_within_budget_then_none(scene, renderer):
    ctx = mapped_context(scene, renderer)
    planner = LocalConfig().build(ctx)
    legs, budget = fly(
        planner,
        ctx,
        [60.0, 45.0, 30.0],
        150.0,
        fuse=fuse_leg_end(renderer),
    )
    assert 0 < budget.spent_s <= 150.0 and len(legs) >= 3
    assert planner.next_leg(ctx, legs[-1].end, budget.remaining_s, np.random.default_rng(0)) is None
    # it does not shuttle between two places
    ends = np.round([leg.end for leg in legs], 3)
    assert len(np.unique(ends, axis=0)) >= len(ends) // 2


def test_bad_input(scene, renderer):
    ctx = mapped_context(scene, renderer)
    rng = np.random.default_rng(0)
    planner = planner_config("local").build(ctx)
    with pytest.raises(PathPlanningError, match="budget_left_s must be a finite number"):
        planner.next_leg(ctx, np.array([60.0, 45.0, 30.0]), -5.0, rng)
    with pytest.raises(StartError, match="closer than the clearance"):
        planner.next_leg(ctx, np.array([15.0, 15.0, 21.0]), 100.0, rng)  # inside the house
    with pytest.raises(PathPlanningError, match="ctx.map is None"):
        planner.next_leg(PlanningContext.from_scene(scene), np.array([5.0, 5.0, 30.0]), 9.0, rng)
    with pytest.raises(PathPlanningError, match="outside the altitude limits"):
        LocalConfig(altitude_m=80.0).build(ctx)
    with pytest.raises(PathPlanningError, match="step must lie"):
        LocalConfig(step=0.0)
    with pytest.raises(ConfigError, match="unknown planner 'blum'"):
        planner_config("blum")
