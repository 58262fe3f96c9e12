import numpy as np
import pytest

from semial.planning import PlanningContext, StartError
from semial.planning.information import (
    InformationConfig,
    MissionMemory,
    footprint_overlap,
    nadir_poses,
    sequence_information,
)
from semial.planning.map_based import check_request, lift_to_floor
from semial.planning.paths import PathPlanningError
from sim3d.camera import camera_pose
from tests.semial.planning.map_fixtures import empty_map


def test_nadir_poses_match_camera_pose():
    xyz = np.array([[1.0, 2.0, 30.0], [5.0, -3.0, 12.0]])
    poses = nadir_poses(xyz, [0.0, 90.0])
    np.testing.assert_allclose(poses[0], camera_pose(1, 2, 30))
    np.testing.assert_allclose(poses[1], camera_pose(5, -3, 12, yaw_deg=90), atol=1e-12)


def test_single_pose_by_hand():
    ids = np.array([[[0, 1, -1, -1]]])
    u, n = np.array([0.5, 0.3]), np.array([1.0, 0.0])
    ratio = sequence_information(ids, np.array([[1.0]]), u, n, c_u=0.2)
    # (0.5 + 0.3 + 0.2 * 1 unknown ray) / (1 + 0 + 1) / 4 rays
    np.testing.assert_allclose(ratio, [[0.125]])
    disc = sequence_information(ids, np.array([[1.0]]), u, n, c_u=0.2, form="discounted")
    np.testing.assert_allclose(disc, [[(0.5 / 2 + 0.3 / 1 + 0.2) / 4]])


def test_voxel_counting_counts_a_voxel_once_per_pose():
    ids = np.array([[[0, 0, 1, -1]]])
    u, n = np.array([0.5, 0.3]), np.zeros(2)
    per_ray = sequence_information(ids, np.zeros((1, 1)), u, n, 0.0)
    per_voxel = sequence_information(ids, np.zeros((1, 1)), u, n, 0.0, count="voxel")
    np.testing.assert_allclose(per_ray, [[(0.5 + 0.5 + 0.3) / 4]])
    np.testing.assert_allclose(per_voxel, [[(0.5 + 0.3) / 4]])


def test_forward_simulated_counts_along_a_path():
    # waypoint 0 sees voxel 0 twice, waypoint 1 sees voxels 0 and 1
    ids = np.array([[[0, 0], [0, 1]]])
    u, n = np.ones(2), np.zeros(2)
    ray = sequence_information(ids, np.zeros((1, 2)), u, n, 0.0)
    # wp 1: voxel 0 got 2 simulated counts (two rays of wp 0): 2 / (2 + 1) / 2
    np.testing.assert_allclose(ray, [[1.0, 1.0 / 3.0]])
    vox = sequence_information(ids, np.zeros((1, 2)), u, n, 0.0, count="voxel")
    # wp 0: {0}: 1 / 1 / 2; wp 1: {0, 1}, voxel 0 seen by one earlier waypoint: 2 / 2 / 2
    np.testing.assert_allclose(vox, [[0.5, 0.5]])
    # paths are independent: a second path's counts do not leak into the first
    two = sequence_information(np.concatenate([ids, ids]), np.zeros((2, 2)), u, n, 0.0)
    np.testing.assert_allclose(two, [[1.0, 1.0 / 3.0]] * 2)


def test_footprint_overlap():
    half = 0.5  # 90 degree camera: half width = height
    a = np.array([10.0, 10.0, 10.0])
    assert footprint_overlap(a, a, half * 2, 0.0) == pytest.approx(1.0)
    # footprint 20 m wide; shifted by 10 m -> half covered
    b = a + [10.0, 0.0, 0.0]
    assert footprint_overlap(a, b, 1.0, 0.0) == pytest.approx(0.5)
    assert footprint_overlap(a, a + [25.0, 0.0, 0.0], 1.0, 0.0) == 0.0


def test_empty_map_scores_the_exploration_bonus(scene):
    ctx = PlanningContext.from_scene(scene, map=empty_map(scene))
    model = InformationConfig(unknown_bonus=2.0).build(ctx)
    model.refresh(ctx.map)
    assert model.c_u == 2.0  # nothing observed: c_u = unknown_bonus * 1
    views = model.views(ctx.map, np.array([[30.0, 45.0, 30.0]]))
    assert views.unknown[0] == model.rays  # every ray ends on the prior surface
    np.testing.assert_allclose(model.score(views), [2.0])


def test_uncertain_region_scores_higher_and_c_u_is_the_mean(ctx):
    model = InformationConfig().build(ctx)
    model.refresh(ctx.map)
    u = ctx.map.uncertainties()
    assert model.c_u == pytest.approx(u.mean())
    assert 0.1 < model.c_u < 0.8
    views = model.views(ctx.map, np.array([[20.0, 45.0, 20.0], [100.0, 45.0, 20.0]]))
    assert views.unknown.sum() == 0
    west, east = model.score(views)
    assert west == pytest.approx(0.1, rel=1e-3) and east == pytest.approx(0.8, rel=1e-3)


def test_altitude_is_left_to_the_criterion(ctx):
    # uniform content scores alike at every height (same pixels, coarser ground)
    model = InformationConfig().build(ctx)
    model.refresh(ctx.map)
    views = model.views(ctx.map, np.array([[90.0, 45.0, 15.0], [90.0, 45.0, 30.0]]))
    low, high = model.score(views)
    assert low == pytest.approx(0.8, rel=1e-3)
    # from 30 m the footprint reaches west of x = 60 m, where the model is confident
    assert high < low


def test_training_counts_lower_the_score(ctx):
    model = InformationConfig().build(ctx)
    at = np.array([[100.0, 45.0, 20.0]])
    model.refresh(ctx.map)
    before = model.score(model.views(ctx.map, at))[0]
    ids = model.views(ctx.map, at).voxel_ids[0]
    ctx.map.add_train_counts(np.unique(ids[ids >= 0]), 1.0)
    model.refresh(ctx.map)
    after = model.score(model.views(ctx.map, at))[0]
    rays = model.rays
    # sum n = rays (one count per ray's voxel): the ratio drops by 1 / (rays + 1)
    assert after == pytest.approx(before / (rays + 1), rel=1e-3)


def test_mission_memory_discounts_images_taken(ctx):
    model = InformationConfig().build(ctx)
    memory = MissionMemory()
    at = np.array([[100.0, 45.0, 20.0]])
    model.refresh(ctx.map, memory)
    fresh = model.score(model.views(ctx.map, at), memory)[0]
    memory.record(model.views(ctx.map, at), 1.0, per_voxel=False)
    model.refresh(ctx.map, memory)
    again = model.score(model.views(ctx.map, at), memory)[0]
    assert again < fresh / 10


@pytest.mark.parametrize("count", ["ray", "voxel"])
def test_pose_table_equals_path_scoring(ctx, count):
    rng = np.random.default_rng(0)
    model = InformationConfig(count=count).build(ctx)
    positions = np.column_stack(
        [rng.uniform(0, 120, 30), rng.uniform(0, 90, 30), rng.uniform(46, 55, 30)]
    )
    memory = MissionMemory()
    memory.record(model.views(ctx.map, positions[:1]), 1.0, count == "voxel")
    ctx.map.add_train_counts(np.arange(0, ctx.map.num_voxels, 5), 2.0)
    model.refresh(ctx.map, memory)
    views = model.views(ctx.map, positions)
    paths = rng.integers(0, 30, (12, 3))
    table = model.pose_table(views, memory).path_values(paths)
    direct = model.score_paths(views.take(paths.reshape(-1)), (12, 3), memory)
    np.testing.assert_allclose(table, direct, rtol=1e-9)
    assert np.all(direct[:, 0] > 0)


def test_lift_to_floor_raises_and_drops(ctx):
    lifted = lift_to_floor(ctx, np.array([[60.0, 45.0, 20.0], [5.0, 5.0, 5.0], [-5, 5, 20]]))
    assert lifted.shape == (2, 3)
    assert lifted[0, 2] >= 45.0 + ctx.flight.config.clearance_m  # over the tower
    assert lifted[1, 2] == ctx.altitude_limits[0]


def test_config_and_request_errors(ctx, scene):
    with pytest.raises(PathPlanningError, match="form must be"):
        InformationConfig(form="sum")
    with pytest.raises(PathPlanningError, match="unknown_bonus must be > 0"):
        InformationConfig(unknown_bonus=0.0)
    with pytest.raises(PathPlanningError, match="budget_left_s must be a finite number"):
        check_request(ctx, np.array([5.0, 5.0, 30.0]), -1.0, "local")
    with pytest.raises(StartError, match="closer than the clearance"):
        check_request(ctx, np.array([60.0, 45.0, 40.0]), 10.0, "local")
    with pytest.raises(PathPlanningError, match="ctx.map is None"):
        check_request(PlanningContext.from_scene(scene), np.array([5.0, 5.0, 30.0]), 1.0, "x")
