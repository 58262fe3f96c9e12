"""The reference protocol of a comparison: starts per seed, fixed altitude, the coverage
schedules."""

import numpy as np
import pytest

from semial.campaign import campaign_preset, with_overrides
from semial.campaign.protocol import mission_planner, start_position
from semial.planning import MissionSetup, PlanningContext
from semial.planning.coverage import (
    REFERENCE_SPACINGS_M,
    RotatingCoverageConfig,
    coverage_waypoints,
    nearest_corner,
)
from sim3d.camera import Intrinsics
from tests.fixtures import make_scene

STARTS = campaign_preset("study").mission.starts
SIZE = (600.0, 600.0)


def test_each_seed_has_its_own_start_the_same_for_every_planner():
    starts = [start_position(STARTS, seed, SIZE, 30.0) for seed in range(4)]
    assert starts[0] == pytest.approx([30.0, 570.0, 30.0])  # top-left
    assert starts[1] == pytest.approx([570.0, 570.0, 30.0])  # top-right
    assert starts[2] == pytest.approx([30.0, 30.0, 30.0])  # bottom-left
    assert starts[3] == pytest.approx(starts[0])
    assert [nearest_corner(s[:2], SIZE) for s in starts[:3]] == ["nw", "ne", "sw"]


def plan(planner, mission=0, altitude_choice=False, options=None, start=(30.0, 570.0, 30.0)):
    setup = MissionSetup(mission, np.array(start), SIZE, 30.0, altitude_choice)
    return mission_planner(planner, options or {}, setup)


def test_every_planner_flies_at_the_mission_altitude_unless_altitudes_are_a_choice():
    assert plan("frontier").altitudes_m == (30.0,)
    assert plan("sampling").altitudes_m == (30.0,)
    assert plan("local").altitude_m == 30.0
    assert plan("optimisation").fixed_altitude_m == 30.0
    assert plan("coverage").altitude_m == 30.0
    free = plan("frontier", altitude_choice=True)
    assert free.altitudes_m == (20.0, 30.0, 45.0)
    assert plan("optimisation", altitude_choice=True).fixed_altitude_m is None
    # The information objective has no travel-time discount by default.
    assert plan("frontier").travel_time_scale_s is None


def test_reference_coverage_restarts_at_the_start_corner_with_cycling_spacing():
    configs = [plan("coverage", mission=m) for m in range(4)]
    assert [c.spacing_m for c in configs] == [*REFERENCE_SPACINGS_M, REFERENCE_SPACINGS_M[0]]
    assert [c.orientation for c in configs] == ["x", "y", "x", "y"]
    assert {c.start_corner for c in configs} == {"nw"}


def test_rotating_coverage_changes_its_corner_every_mission():
    configs = [plan("coverage_rotating", mission=m) for m in range(4)]
    assert all(type(c) is RotatingCoverageConfig for c in configs)
    assert [c.start_corner for c in configs] == ["sw", "ne", "se", "nw"]
    assert [c.orientation for c in configs] == ["x", "x", "y", "y"]
    assert {c.spacing_m for c in configs} == {None}


def test_options_given_by_the_user_win():
    assert plan("coverage", options={"spacing_m": 40.0}).spacing_m == 40.0
    assert plan("frontier", options={"altitudes_m": [25.0]}).altitudes_m == (25.0,)


def test_coverage_waypoints_start_in_the_corner_at_the_given_spacing():
    scene = make_scene(h=400, w=400, gsd=0.5)  # 200 m
    ctx = PlanningContext.from_scene(scene, intrinsics=Intrinsics.from_fov(100, 100, 90))
    setup = MissionSetup(1, np.array([190.0, 190.0, 30.0]), scene.size_m, 30.0, False)
    config = mission_planner("coverage", {}, setup)
    wps = coverage_waypoints(config, ctx)
    assert wps[0] == pytest.approx([170.0, 170.0, 30.0])  # the ne corner's image, 30 m in
    steps = np.linalg.norm(np.diff(wps[:, :2], axis=0), axis=1)
    assert np.all(np.isclose(steps, 50.0) | (steps > 50.0))  # 50 m apart along lanes


def test_campaign_configs_accept_the_rotating_lawnmower():
    cfg = with_overrides(campaign_preset("smoke"), {"planner": "coverage_rotating"})
    assert cfg.planner == "coverage_rotating"
