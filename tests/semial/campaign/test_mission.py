"""One mission: images along a polyline, MC-dropout perception, and the mission loop flown
with a scripted planner and a fake perception over a tiny hand-made scene."""

from types import SimpleNamespace

import numpy as np
import pytest

from semial.campaign.mission import FlightPlan, Perception, Sensor, fly_mission, stream_points
from semial.mapping import VoxelMapConfig
from semial.planning import Leg, PlanningContext, StartError
from semial.storage.frames import FrameStore
from sim3d.camera import Intrinsics, camera_pose
from sim3d.render import Renderer
from tests.fixtures import make_scene

K = 6  # the class table of make_scene (Potsdam's)


# --- stream_points ------------------------------------------------------------------------
def test_stream_points_every_spacing_along_the_polyline():
    corner = np.array([[0.0, 0, 0], [10, 0, 0], [10, 5, 0]])  # 15 m long
    np.testing.assert_allclose(stream_points(corner, 4.0), [[4, 0, 0], [8, 0, 0], [10, 2, 0]])
    # a point falling on the vertex, and none at the end (that is a waypoint)
    np.testing.assert_allclose(stream_points(corner, 5.0), [[5, 0, 0], [10, 0, 0]])
    line = np.array([[0.0, 0, 30], [12, 0, 30]])
    np.testing.assert_allclose(stream_points(line, 4.0), [[4, 0, 30], [8, 0, 30]])
    # 3D and a repeated vertex (zero-length segment)
    np.testing.assert_allclose(
        stream_points(np.array([[0.0, 0, 0], [0, 0, 0], [0, 3, 4]]), 2.0),
        [[0, 1.2, 1.6], [0, 2.4, 3.2]],
    )


def test_stream_points_none_when_the_leg_is_short_or_spacing_off():
    line = np.array([[0.0, 0, 0], [4, 0, 0]])
    for spacing in (4.0, 10.0, 0.0, -1.0):
        assert stream_points(line, spacing).shape == (0, 3)


# --- Perception ---------------------------------------------------------------------------
class FakePredictor:
    def __init__(self):
        self.seeds = []

    def __call__(self, rgb, seed):
        self.seeds.append(seed)
        n, h, w, _ = rgb.shape
        probs = np.full((n, h, w, 2), 0.5, np.float32)
        return SimpleNamespace(
            probs=probs, mutual_info=np.full((n, h, w), 0.1), entropy=np.full((n, h, w), 0.7)
        )


def test_perception_seeds_every_call_and_picks_its_uncertainty():
    predictor = FakePredictor()
    perceive = Perception(predictor, seed=3)
    rgb = np.zeros((2, 4, 5, 3), np.uint8)
    probs, unc = perceive(rgb)
    perceive(rgb)
    assert predictor.seeds == [300_009, 300_010]  # seed * 100003 + call number
    assert probs.shape == (2, 4, 5, 2) and np.all(unc == 0.1)  # mutual information
    _, unc = Perception(FakePredictor(), uncertainty="entropy")(rgb)
    assert np.all(unc == 0.7)
    with pytest.raises(ValueError, match="'mutual_info' or 'entropy', got 'variance'"):
        Perception(predictor, uncertainty="variance")


# --- fly_mission --------------------------------------------------------------------------
class Scripted:
    """Flies straight to each goal in turn (time = length / 2 s), then ends the mission."""

    def __init__(self, goals):
        self.goals = [np.asarray(g, float) for g in goals]

    def next_leg(self, ctx, position, budget_left_s, rng):
        if not self.goals:
            return None
        points = np.array([position, self.goals.pop(0)])
        length = float(np.linalg.norm(points[1] - points[0]))
        return Leg(points, length, length / 2)


class FakePerception:
    """Every pixel class 2 with certainty, uncertainty 0.25; remembers its batch sizes."""

    def __init__(self):
        self.batches = []

    def __call__(self, rgb):
        n, h, w, _ = rgb.shape
        self.batches.append(n)
        probs = np.zeros((n, h, w, K), np.float32)
        probs[..., 2] = 1.0
        return probs, np.full((n, h, w), 0.25, np.float32)


@pytest.fixture(scope="module")
def world():
    scene = make_scene(h=80, w=80, gsd=0.5)  # 40 x 40 m, a 12 m block in the north-west
    intrinsics = Intrinsics.from_fov(24, 24, 60.0)
    ctx = PlanningContext.from_scene(scene, intrinsics=intrinsics)
    return scene, Renderer(scene), intrinsics, ctx


def empty_map():
    return VoxelMapConfig(resolution_xy=0.5, resolution_z=0.5).build(
        np.array([0.0, 0.0, -2.0]), np.array([40.0, 40.0, 40.0]), K
    )


START = (10.0, 10.0, 25.0)
GOALS = [(30.0, 10.0, 25.0), (30.0, 30.0, 25.0)]


def fly(world, tmp_path, goals=GOALS, **kwargs):
    scene, renderer, intrinsics, ctx = world
    vmap, store, perceive = empty_map(), FrameStore(tmp_path / "frames"), FakePerception()
    seen = []
    log = fly_mission(
        FlightPlan(3, np.array(START), 100.0, **kwargs),
        ctx,
        Scripted(goals),
        Sensor(renderer, intrinsics, perceive),
        vmap,
        store,
        np.random.default_rng(0),
        on_waypoint=lambda lg: seen.append((len(lg.waypoints), lg.flight_time_s)),
    )
    return log, vmap, store, perceive, seen


def test_a_mission_captures_waypoints_and_images_between(world, tmp_path):
    # 4 s at the 2 m/s top speed: an image every 8 m of the two 20 m legs
    log, vmap, store, perceive, seen = fly(world, tmp_path, stream_interval_s=4.0)
    np.testing.assert_allclose(log.waypoints, [START, *GOALS])
    assert [p.shape for p in log.path] == [(2, 3), (2, 3)]
    assert log.path_array().shape == (4, 3)
    assert log.flight_time_s == 20.0  # two legs of 20 m at the scripted 2 m/s
    assert seen == [(2, 10.0), (3, 20.0)]  # the callback after every leg
    assert perceive.batches == [1, 3, 3]  # the start; two images between and a waypoint, twice
    assert log.frame_keys == [f"mission_03/{i:04d}" for i in range(7)] == store.keys()
    assert log.num_images == 7
    frames = [store.load(k) for k in log.frame_keys]
    assert [f.kind for f in frames] == ["waypoint", "stream", "stream"] * 2 + ["waypoint"]
    positions = [START, (18, 10, 25), (26, 10, 25), GOALS[0], (30, 18, 25), (30, 26, 25), GOALS[1]]
    for f, p in zip(frames, positions, strict=True):
        np.testing.assert_allclose(f.pose, camera_pose(*p), atol=1e-9)
        # the stored prediction is the argmax, 255 where the ray missed the scene
        np.testing.assert_array_equal(f.pred, np.where(np.isfinite(f.depth), 2, 255))
    assert np.isnan(frames[0].depth).any()  # the first view reaches past the scene's edge
    # every frame went into the map: fused voxels believe class 2 with uncertainty 0.25
    ids = np.arange(vmap.num_voxels)
    assert vmap.num_voxels > 0 and np.all(vmap.probs_of(ids).argmax(1) == 2)
    np.testing.assert_allclose(vmap.uncertainty_of(ids), 0.25)


def test_without_streaming_only_waypoints_and_the_cap_holds(world, tmp_path):
    log, _, store, perceive, seen = fly(world, tmp_path, max_waypoints=1)
    np.testing.assert_allclose(log.waypoints, [START, GOALS[0]])
    assert perceive.batches == [1, 1] and store.keys() == ["mission_03/0000", "mission_03/0001"]
    assert seen == [(2, 10.0)] and log.flight_time_s == 10.0


def test_a_mission_that_ends_at_once_keeps_its_start_image(world, tmp_path):
    log, _, store, _, seen = fly(world, tmp_path, goals=[])
    assert store.keys() == ["mission_03/0000"] and log.path_array().shape == (0, 3)
    assert seen == [] and log.flight_time_s == 0.0


def test_a_bad_start_is_refused_before_any_image(world, tmp_path):
    scene, renderer, intrinsics, ctx = world
    store = FrameStore(tmp_path / "frames")
    with pytest.raises(StartError, match="the start position is not valid"):
        fly_mission(
            FlightPlan(0, np.array([10.0, 10.0, 2.0]), 100.0),  # below the 10 m altitude limit
            ctx,
            Scripted(GOALS),
            Sensor(renderer, intrinsics, FakePerception()),
            empty_map(),
            store,
            np.random.default_rng(0),
        )
    assert store.keys() == []
