import dataclasses

import numpy as np
import open3d as o3d
import pytest

from semial.mapping import VoxelMap, VoxelMapConfig, heightfield_quads
from sim3d.camera import Intrinsics, camera_pose
from sim3d.raycast import quad_triangles
from sim3d.render import pinhole_rays
from tests.semial.mapping.scenes import one_hot


def fused_map(renderer, camera, poses):
    vmap = VoxelMapConfig().build([0, 0, -1], [72, 72, 20], 6)
    for pose in poses:
        f = renderer.render(pose, camera)
        unc = np.full(f.depth.shape, 0.5, np.float32)
        vmap.fuse(f.depth, f.pose, camera, one_hot(f.labels), unc)
    return vmap


@pytest.fixture(scope="module")
def full_map(renderer, camera):
    poses = [camera_pose(x, y, 30) for x in (12, 36, 60) for y in (12, 36, 60)]
    return fused_map(renderer, camera, poses)


def cast_down(quads, xy):
    scene = o3d.t.geometry.RaycastingScene()
    n = len(quads)
    tris = (
        np.arange(n, dtype=np.uint32)[:, None, None] * 4
        + np.array([[0, 1, 2], [0, 2, 3]], np.uint32)
    ).reshape(-1, 3)
    scene.add_triangles(o3d.core.Tensor(quads.reshape(-1, 3)), o3d.core.Tensor(tris))
    rays = np.zeros((len(xy), 6), np.float32)
    rays[:, :2], rays[:, 2], rays[:, 5] = xy, 100.0, -1.0
    return 100.0 - scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()


def test_heightfield_quads_hand_case():
    h = np.array([[0.0, 0.0, 0.0], [0.0, 5.0, 5.0], [2.0, 2.0, 2.0]], np.float32)
    quads = heightfield_quads(h, west=None, south=None, corner=(10.0, 20.0), res=1.0)
    tops = quads[
        np.all(quads[:, :, 2] == quads[:, :1, 2], axis=1)
        & (np.ptp(quads[:, :, 0], axis=1) > 0)
        & (np.ptp(quads[:, :, 1], axis=1) > 0)
    ]
    area = np.ptp(tops[:, :, 0], axis=1) * np.ptp(tops[:, :, 1], axis=1)
    assert area.sum() == pytest.approx(9.0)
    # Rays straight down through every column centre meet its height.
    cx, cy = np.meshgrid(np.arange(3) + 10.5, np.arange(3) + 20.5, indexing="ij")
    z = cast_down(quads, np.stack([cx.ravel(), cy.ravel()], -1))
    np.testing.assert_allclose(z, h.ravel(), atol=1e-4)
    # Walls: a flat tile with a higher western neighbour gets one wall of 3 m x 4 m.
    flat = heightfield_quads(np.zeros((3, 3), np.float32), np.full(3, 4.0), None, (0, 0), 1.0)
    assert len(flat) == 2
    wall = flat[1]
    assert np.all(wall[:, 0] == 0) and np.ptp(wall[:, 1]) == 3 and np.ptp(wall[:, 2]) == 4


def test_heightfield_tops_are_rectangles():
    """A 3 x 4 roof on flat ground: runs of equal height in consecutive rows are one quad,
    so the tops are 5 rectangles (ground west, roof, ground east, ground south and north of
    it), not one quad per row and run (14)."""
    h = np.zeros((6, 6), np.float32)
    h[1:4, 1:5] = 5.0
    quads = heightfield_quads(h, west=None, south=None, corner=(0.0, 0.0), res=1.0)
    flat = np.all(quads[:, :, 2] == quads[:, :1, 2], axis=1)
    tops = quads[flat & (np.ptp(quads[:, :, 0], axis=1) > 0) & (np.ptp(quads[:, :, 1], axis=1) > 0)]
    assert len(tops) == 5
    sizes = sorted((float(np.ptp(q[:, 0])), float(np.ptp(q[:, 1])), float(q[0, 2])) for q in tops)
    assert sizes == [(1, 4, 0), (2, 4, 0), (3, 4, 5), (6, 1, 0), (6, 1, 0)]
    cx, cy = np.meshgrid(np.arange(6) + 0.5, np.arange(6) + 0.5, indexing="ij")
    z = cast_down(quads, np.stack([cx.ravel(), cy.ravel()], -1))
    np.testing.assert_allclose(z, h.ravel(), atol=1e-4)


def test_render_same_pose_gives_true_labels(renderer, camera):
    pose = camera_pose(36, 36, 30)
    vmap = fused_map(renderer, camera, [pose])
    frame = renderer.render(pose, camera)
    out = vmap.render(pose, camera)
    assert out.labels.shape == (400, 400) and out.probs.shape == (400, 400, 6)
    obs = out.observed & frame.valid
    assert obs.mean() > 0.97
    assert np.mean(out.labels[obs] == frame.labels[obs]) >= 0.98
    np.testing.assert_allclose(out.probs[out.observed].sum(-1), 1.0, rtol=1e-5)
    assert np.all(out.labels[~out.observed] == 255) and np.all(out.probs[~out.observed] == 0)
    np.testing.assert_allclose(out.uncertainty[out.observed], 0.5)
    # Map depth agrees with the rendered depth to within a voxel on most pixels.
    err = np.abs(out.depth - frame.depth)[obs]
    assert np.median(err) < 0.3


def test_render_shifted_pose_overlap_matches(renderer, camera):
    vmap = fused_map(renderer, camera, [camera_pose(36, 36, 30)])
    pose = camera_pose(44, 30, 26, yaw_deg=25, pitch_deg=10)
    frame = renderer.render(pose, camera)
    out = vmap.render(pose, camera)
    obs = out.observed & frame.valid
    assert 0.5 < obs.mean() < 0.99
    assert np.mean(out.labels[obs] == frame.labels[obs]) >= 0.98


def test_hidden_voxel_behind_building_is_not_visible(full_map):
    # Building 2 spans x 37.5..49.5 m, y 33..42 m, 15 m tall; look east at it from 8 m.
    pose = camera_pose(20, 37.5, 8, yaw_deg=-90, pitch_deg=70)
    assert pose[0, 2] > 0.9  # optical axis points east
    vis = full_map.visible(pose[None], Intrinsics.from_fov(200, 200, 90))
    ids = vis.unique_ids(0)
    c = full_map.voxel_centres(ids)
    lane = (np.abs(c[:, 1] - 37.5) < 3.5) & (c[:, 2] < 1)
    assert np.any(lane & (c[:, 0] > 25) & (c[:, 0] < 37))  # ground in front is seen
    assert not np.any(lane & (c[:, 0] > 37.5))  # ground behind it is not
    assert np.any(c[:, 2] > 5)  # its western wall is seen (observed at frame edges)
    roof = (c[:, 2] > 14) & (c[:, 0] > 38)
    assert not np.any(roof)  # the roof is above the camera
    behind = full_map.index.find([full_map._keys(np.array([[55.0, 37.5, 0.0]]))[0][0]])
    assert behind[0] >= 0 and behind[0] not in ids


def test_unknown_space_is_reported(renderer):
    cam = Intrinsics.from_fov(200, 200, 90)
    vmap = fused_map(renderer, cam, [camera_pose(18, 18, 15)])  # observes x, y in 3..33
    small = cam.scaled(0.25)
    poses = np.stack([camera_pose(18, 18, 15), camera_pose(56, 56, 15), camera_pose(33, 18, 15)])
    vis = vmap.visible(poses, small)
    assert vis.voxel_ids.shape == (3, 50 * 50) and vis.voxel_ids.dtype == np.int64
    assert vis.unknown[0] < 0.02 * 2500 and vis.missed[0] == 0
    assert vis.unknown[1] == 2500 and np.all(vis.voxel_ids[1] == -1)
    assert 0.4 * 2500 < vis.unknown[2] < 0.6 * 2500
    np.testing.assert_array_equal(vis.unknown, ((vis.voxel_ids < 0).sum(1) - vis.missed))
    # Looking at the horizon from the map's corner: rays leave the map and miss.
    out = vmap.visible(camera_pose(1, 1, 15, yaw_deg=135, pitch_deg=90)[None], small)
    assert out.missed[0] > 1000


def one_scene_cast(surface, rays):
    """The reference: one RaycastingScene of every tile's mesh, as before the split."""
    meshes = [
        surface.mesh_tile(b)[0] for b in range(surface.tiles_shape[0] * surface.tiles_shape[1])
    ]
    vertices = np.concatenate(meshes)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(vertices), o3d.core.Tensor(quad_triangles(len(vertices) // 4))
    )
    return scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()


def test_split_surface_equals_one_scene(full_map, camera):
    """Hits, voxel ids and rendered labels of the tiled surface are those of one scene of all
    tiles, bit for bit, on views from above, oblique views, views along walls and at the
    horizon, with tiles small enough (16 columns, 4.8 m) that rays cross many of them."""
    cfg = dataclasses.replace(full_map.config, tile_columns=16)
    lo, _ = full_map.bounds
    vmap = VoxelMap.from_state(cfg, lo, full_map._requested_max, 6, full_map.state())
    rng = np.random.default_rng(3)
    poses = [camera_pose(36, 36, 30), camera_pose(20, 37.5, 8, yaw_deg=-90, pitch_deg=70)]
    poses += [camera_pose(1, 1, 15, yaw_deg=135, pitch_deg=90)]
    for _ in range(13):
        x, y = rng.uniform(2, 70, 2)
        poses.append(camera_pose(x, y, rng.uniform(3, 40), rng.uniform(0, 360), rng.uniform(0, 95)))
    poses = np.stack(poses)
    small = Intrinsics.from_fov(60, 60, 90)
    ids, unknown, t = vmap.surface.cast(poses, small)
    assert vmap.surface.caster.shape == (15, 15)
    rays = pinhole_rays(poses, small).reshape(-1, 6)
    t_ref = one_scene_cast(vmap.surface, rays)
    np.testing.assert_array_equal(t.reshape(-1), t_ref)
    np.testing.assert_array_equal(ids.reshape(-1), vmap.surface._hits_to_ids(rays, t_ref))
    assert np.isfinite(t_ref).mean() > 0.4 and np.isinf(t_ref).any()  # hits and misses
    # Rendered labels and depth from the reference hits.
    pose = poses[0]
    out = vmap.render(pose, camera)
    rays = pinhole_rays(pose[None], camera).reshape(-1, 6)
    t_ref = one_scene_cast(vmap.surface, rays)
    ref_ids = vmap.surface._hits_to_ids(rays, t_ref)
    np.testing.assert_array_equal(out.voxel_ids.reshape(-1), ref_ids)
    np.testing.assert_array_equal(out.depth.reshape(-1), np.where(np.isinf(t_ref), np.nan, t_ref))
    want = np.where(ref_ids >= 0, vmap._labels[np.maximum(ref_ids, 0)], 255)
    np.testing.assert_array_equal(out.labels.reshape(-1), want)


def test_surface_updates_only_changed_tiles(renderer, camera):
    vmap = fused_map(renderer, camera, [camera_pose(18, 18, 30)])
    pose = camera_pose(54, 54, 30)
    surface = vmap.surface
    first = vmap.render(pose, camera)
    vmap.visible(camera_pose(18, 54, 30)[None], camera.scaled(0.25))
    caster = surface.caster
    assert caster.num_scenes == 1  # the map's 4 x 4 tiles are one unit, cast merged
    merged, builds = dict(caster._scenes), caster.builds
    vmap.render(pose, camera)
    assert caster.builds == builds and surface.update() == 0  # nothing changed
    f = renderer.render(pose, camera)
    vmap.fuse(f.depth, f.pose, camera, one_hot(f.labels), np.zeros(f.depth.shape, np.float32))
    changed = surface.update()
    assert 0 < changed < 16 and caster.stale.sum() == changed  # the tiles under the frame
    second = vmap.render(pose, camera)
    assert second.observed.mean() > first.observed.mean() + 0.3
    # Rays meeting changed tiles use tile scenes; the others still use the merged one.
    assert all(caster._scenes[h] is scene for h, scene in merged.items())
    assert caster.builds - builds <= 16
    # The updated surface equals one built from scratch.
    lo, _ = vmap.bounds
    fresh = VoxelMap.from_state(vmap.config, lo, vmap._requested_max, 6, vmap.state())
    for p in (pose, camera_pose(18, 18, 30), camera_pose(36, 36, 40, pitch_deg=30)):
        again, now = fresh.render(p, camera), vmap.render(p, camera)
        np.testing.assert_array_equal(again.voxel_ids, now.voxel_ids)
        np.testing.assert_array_equal(again.depth, now.depth)


def test_bad_poses_are_rejected(full_map, camera):
    with pytest.raises(ValueError, match=r"\(P, 4, 4\)"):
        full_map.visible(np.eye(3)[None], camera)


def test_ray_hits_become_top_voxels_wall_voxels_or_unknown():
    """A hand-made map, 4 x 1 columns of 1 m voxels: ground (z 0..1) in columns 0 and 1, a
    5 m block in column 2 whose western wall is observed at z 2..3 only, column 3 never
    observed (prior ground at z = 0)."""
    nz = 6
    coords = {"ground 0": (0, 0), "ground 1": (1, 0), "roof": (2, 4), "wall": (2, 2)}
    keys = np.array([ix * nz + iz for ix, iz in coords.values()], np.int64)
    state = {
        "keys": keys,
        "log_probs": np.full((4, 2), np.log(0.5), np.float32),
        "uncertainty": np.zeros(4, np.float32),
        "hits": np.ones(4, np.uint32),
        "train_counts": np.zeros(4, np.float32),
    }
    cfg = VoxelMapConfig(resolution_xy=1.0, resolution_z=1.0, tile_columns=4)
    vmap = VoxelMap.from_state(cfg, [0, 0, 0], [4, 1, nz], 2, state)
    ids = dict(zip(coords, range(4), strict=True))
    down, east, up = (0, 0, -1), (1, 0, 0), (0, 0, 1)
    cases = [  # (ray origin, direction, expected voxel id; -1 = unknown or a miss)
        ((0.5, 0.5, 3.0), down, ids["ground 0"]),
        ((2.5, 0.5, 9.0), down, ids["roof"]),
        ((0.5, 0.5, 2.5), east, ids["wall"]),  # the observed wall voxel
        ((0.5, 0.5, 3.5), east, -1),  # the wall above it: never observed, unknown
        ((0.5, 0.5, 1.5), east, -1),  # below the column's lowest observed voxel: unknown
        ((3.5, 0.5, 3.0), down, -1),  # the unobserved column: unknown
        ((0.5, 0.5, 3.0), up, -1),  # leaves the map: a miss
    ]
    rays = np.array([o + d for o, d, _ in cases], np.float32)
    vmap.surface.update()
    t = vmap.surface.caster.cast(rays)
    got = vmap.surface._hits_to_ids(rays, t)
    np.testing.assert_array_equal(got, [want for _, _, want in cases])
    assert np.isfinite(t[:-1]).all() and np.isinf(t[-1])  # unknown hits, then the one miss
