import dataclasses

import numpy as np
import pytest

from semial.config_io import ConfigError
from semial.planning import PLANNERS, planner_config
from semial.planning.base import PlanningContext, StartError, check_start
from semial.planning.conformance import PlannerConformanceError, check_planner
from semial.planning.coverage import CoverageConfig, coverage_waypoints
from sim3d.render import Renderer
from sim3d.scene import Scene
from tests.semial.planning.map_fixtures import east_uncertain, empty_map, fuse_at, fuse_leg_end

GSD = 1.0
TOWER = (50, 70, 35, 55, 45.0)  # taller than the coverage altitude
HOUSE = (10, 25, 10, 20, 20.0)
START = np.array([5.0, 5.0, 30.0])


def town(boxes=(TOWER, HOUSE), size=(120, 90)) -> Scene:
    w, h = round(size[0] / GSD), round(size[1] / GSD)
    dsm = np.zeros((h, w), np.float32)
    for x0, x1, y0, y1, top in boxes:
        dsm[h - round(y1 / GSD) : h - round(y0 / GSD), round(x0 / GSD) : round(x1 / GSD)] = top
    return Scene(np.zeros((h, w, 3), np.uint8), dsm, np.zeros((h, w), np.uint8), GSD)


@pytest.fixture(scope="module")
def ctx() -> PlanningContext:
    return PlanningContext.from_scene(town())


# --- every registered planner ----------------------------------------------------------------
MAP_BUDGET_CAP_S = 250.0
"""Map-based planners replan at every leg; their long mission is capped to keep tests fast."""


@pytest.fixture(scope="module")
def renderer() -> Renderer:
    return Renderer(town())


def mapped_context(renderer: Renderer) -> PlanningContext:
    """A fresh context whose map holds one coverage pass over ``town()`` (uncertain east)."""
    scene = renderer.scene
    ctx = PlanningContext.from_scene(scene, map=empty_map(scene))
    fuse_at(ctx.map, renderer, coverage_waypoints(CoverageConfig(), ctx), east_uncertain)
    return ctx


@pytest.mark.parametrize("budget_s", [0.5, 100.0, 1e4])
@pytest.mark.parametrize("name", sorted(PLANNERS))
def test_registered_planner_conforms(name, budget_s, renderer):
    config = planner_config(name)
    scene = town()
    if config.uses_map:
        budget_s = min(budget_s, MAP_BUDGET_CAP_S)
        report = check_planner(
            config,
            lambda: mapped_context(renderer),
            START,
            budget_s,
            seed=1,
            on_leg=fuse_leg_end(renderer),
        )
    else:
        report = check_planner(
            config, lambda: PlanningContext.from_scene(scene), START, budget_s, seed=1
        )
    assert report.spent_s <= budget_s
    assert report.budget_s == budget_s
    if budget_s == 0.5:
        assert report.legs == 0
    else:
        assert report.legs >= 1 and report.points_checked > report.legs
    if config.uses_map and budget_s > 0.5:
        # an adaptive planner flies until the budget is nearly spent (coverage ends earlier)
        assert report.spent_s > 0.8 * budget_s


def test_coverage_report_counts_the_whole_pattern(ctx):
    report = check_planner(CoverageConfig(), ctx, START, 1e4, seed=0)
    # 60 m footprint over 120 x 90 m at 20 % overlap: 3 x 2 waypoints.
    assert report.legs == 6
    assert 0 < report.spent_s < 1e4


# --- the check catches broken planners ------------------------------------------------------
class Scripted:
    """A planner that flies to fixed goals with ctx.legs (conforming) unless told to cheat."""

    def __init__(self, goals, cheat=None):
        self.goals, self.cheat, self.k = [np.asarray(g, float) for g in goals], cheat, 0

    def next_leg(self, ctx, position, budget_left_s, rng):
        if self.cheat == "resurrect" and self.k == 1:
            self.k += 1
            return None
        if self.k >= len(self.goals):
            return None
        goal = self.goals[self.k]
        self.k += 1
        if self.cheat == "unseeded":
            goal = goal + np.random.default_rng().uniform(0, 1, 3)
        if self.cheat in ("straight", "outside"):
            leg = ctx.legs.make_leg([position, goal])
        else:
            leg = ctx.legs.plan(position, goal, rng)
        if self.cheat == "lie":
            leg = dataclasses.replace(leg, time_s=leg.time_s / 2)
        if self.cheat == "elsewhere":
            leg = ctx.legs.make_leg(np.vstack([position + [1, 0, 0], leg.points[1:]]))
        if self.cheat != "greedy" and leg.time_s > budget_left_s:
            self.k = len(self.goals)
            return None
        return leg


GOALS = [(30, 10, 30), (100, 80, 30), (20, 80, 30)]


def test_scripted_planner_conforms(ctx):
    report = check_planner(lambda c: Scripted(GOALS), ctx, START, 1e4)
    assert report.legs == 3


@pytest.mark.parametrize(
    "cheat, goals, budget, match",
    [
        ("greedy", GOALS, 30.0, "only .* s of budget are left"),
        ("outside", [(30, 10, 30), (130, 10, 30)], 1e4, "leaves the scene"),
        ("straight", [(100, 45, 30)], 1e4, "does not clear the surface"),
        ("unseeded", GOALS, 1e4, "differ at leg 0"),
        ("resurrect", GOALS, 1e4, "returned None after 1 legs, then a leg"),
        ("lie", GOALS, 1e4, "reports .* s of flight"),
        ("elsewhere", GOALS, 1e4, "not at the vehicle's position"),
    ],
)
def test_check_catches(ctx, cheat, goals, budget, match):
    with pytest.raises(PlannerConformanceError, match=match):
        check_planner(lambda c: Scripted(goals, cheat), ctx, START, budget)


def test_check_catches_a_mission_that_never_ends(ctx):
    class Dither:
        def next_leg(self, ctx, position, budget_left_s, rng):
            return ctx.legs.plan(position, position + [0.0, 0.0, 0.01], rng)

    with pytest.raises(PlannerConformanceError, match="did not end within 20 legs"):
        check_planner(lambda c: Dither(), ctx, START, 1e4, max_steps=20)


def test_check_catches_a_leg_under_a_zero_budget(ctx):
    class FreeFirstLeg(Scripted):
        def next_leg(self, ctx, position, budget_left_s, rng):
            return super().next_leg(ctx, position, max(budget_left_s, 1e4), rng)

    with pytest.raises(PlannerConformanceError, match="zero budget"):
        check_planner(lambda c: FreeFirstLeg(GOALS[:1]), ctx, START, 1e4)


def test_on_leg_sees_every_leg_with_a_fresh_context_per_run():
    seen = []
    scene = town()
    check_planner(
        lambda c: Scripted(GOALS),
        lambda: PlanningContext.from_scene(scene, map=[]),
        START,
        1e4,
        on_leg=lambda c, leg: (c.map.append(leg), seen.append(leg)),
    )
    assert len(seen) == 6  # two runs of three legs


# --- context, start check and registry -------------------------------------------------------
def test_context_from_scene(ctx):
    assert ctx.size_m == (120.0, 90.0)
    assert ctx.altitude_limits == (10.0, 60.0)
    assert ctx.ground_z_m == 0.0
    assert ctx.intrinsics.width == 400 and ctx.map is None


@pytest.mark.parametrize(
    "position, match",
    [
        ((60.0, 45.0, 40.0), "closer than the clearance"),  # inside the tower
        ((45.0, 45.0, 30.0), "closer than the clearance"),  # 5 m from its wall
        ((5.0, 5.0, 5.0), "below the minimum altitude"),
        ((-1.0, 5.0, 30.0), "outside the scene"),
        ((5.0, 5.0), r"\(3,\) point"),
    ],
)
def test_check_start_refuses_bad_starts(ctx, position, match):
    with pytest.raises(StartError, match=match):
        check_start(ctx, position)


def test_check_start_accepts_free_air(ctx):
    np.testing.assert_array_equal(check_start(ctx, [5, 5, 30]), START)


def test_check_planner_refuses_a_bad_start(ctx):
    with pytest.raises(StartError):
        check_planner(CoverageConfig(), ctx, np.array([60.0, 45.0, 40.0]), 100.0)


def test_planner_config_by_name():
    assert PLANNERS.get("coverage") is CoverageConfig
    assert planner_config("coverage") == CoverageConfig()
    assert planner_config("coverage", altitude_m=20.0).altitude_m == 20.0
    assert CoverageConfig.uses_map is False and CoverageConfig.name == "coverage"
    for name, cls in PLANNERS.items():
        assert cls.name == name


def test_planner_config_errors_list_what_is_known():
    with pytest.raises(ConfigError, match=r"unknown planner 'mcts'; choose one of coverage"):
        planner_config("mcts")
    with pytest.raises(ConfigError, match=r"key\(s\) height in planner_options.*altitude_m"):
        planner_config("coverage", height=3)
    with pytest.raises(ConfigError, match=r"planner_options.altitudes_m: input should be a valid"):
        planner_config("frontier", altitudes_m="abc")
    with pytest.raises(ConfigError, match=r"planner_options: spacing_m must be > 0, got -1"):
        planner_config("frontier", spacing_m=-1.0)
    assert planner_config("frontier", altitudes_m=[20, 30]).altitudes_m == (20.0, 30.0)
