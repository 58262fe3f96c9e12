import numpy as np
import open3d as o3d
import pytest

from sim3d.raycast import BlockCaster, quad_triangles


def grid_mesh(z: np.ndarray, x0: float = 0.0, y0: float = 0.0):
    """A height grid z (a + 1, b + 1) metres at 1 m spacing from (x0, y0) -> (vertices,
    triangles) of its a x b cells."""
    a, b = z.shape[0] - 1, z.shape[1] - 1
    gx, gy = np.meshgrid(np.arange(a + 1) + x0, np.arange(b + 1) + y0, indexing="ij")
    vertices = np.stack([gx, gy, z], -1).reshape(-1, 3).astype(np.float32)
    idx = np.arange((a + 1) * (b + 1), dtype=np.uint32).reshape(a + 1, b + 1)
    c00, c10 = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel()
    c11, c01 = idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    triangles = np.concatenate([np.stack([c00, c10, c11], -1), np.stack([c00, c11, c01], -1)])
    return vertices, triangles


class Terrain:
    """A random terrain of 4 m x 4 m blocks (edge cells of 1 m), block by block."""

    def __init__(self, nbx: int, nby: int, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.z = self.rng.uniform(0, 6, (4 * nbx + 1, 4 * nby + 1))
        self.nby = nby

    def block(self, b: int):
        bx, by = divmod(b, self.nby)
        return grid_mesh(self.z[4 * bx : 4 * bx + 5, 4 * by : 4 * by + 5], 4 * bx, 4 * by)

    def zrange(self, b: int):
        bx, by = divmod(b, self.nby)
        z = self.z[4 * bx : 4 * bx + 5, 4 * by : 4 * by + 5]
        return z.min(), z.max()

    def one_scene(self, nb: int):
        scene = o3d.t.geometry.RaycastingScene()
        for b in range(nb):
            v, t = self.block(b)
            scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(t))
        return scene


def random_rays(rng, n: int, extent: tuple[float, float]) -> np.ndarray:
    """Rays from above, from the side, straight down and level, some from outside."""
    o = np.column_stack(
        [
            rng.uniform(-3, extent[0] + 3, n),
            rng.uniform(-3, extent[1] + 3, n),
            rng.uniform(1, 12, n),
        ]
    )
    d = rng.normal(0, 1, (n, 3))
    d[:, 2] = -np.abs(d[:, 2])
    d[: n // 8, :2] = 0.0  # straight down
    d[n // 8 : n // 4, 2] = 0.0  # level
    # Grazing, within pad_m of a block boundary row (exactly on a shared edge, either
    # triangle's distance is a right answer: they differ in the last bit).
    d[n // 4 : n // 4 + 50] = [1.0, 0.0, -1e-3]
    o[n // 4 : n // 4 + 50, 1] = 8.0 + 3e-4
    return np.hstack([o, d]).astype(np.float32)


def caster_of(terrain: Terrain, nbx: int, nby: int, **kw) -> BlockCaster:
    caster = BlockCaster(np.arange(nbx + 1) * 4.0, np.arange(nby + 1) * 4.0, terrain.block, **kw)
    ranges = np.array([terrain.zrange(b) for b in range(nbx * nby)])
    caster.set_zrange(np.arange(nbx * nby), ranges[:, 0], ranges[:, 1])
    return caster


@pytest.mark.parametrize(
    "kw", [{}, {"unit": 2}, {"unit": 3, "max_scenes": 3, "max_triangles": 400}]
)
def test_blocks_give_the_hits_of_one_scene(kw):
    nbx, nby = 6, 5
    terrain = Terrain(nbx, nby, seed=1)
    caster = caster_of(terrain, nbx, nby, **kw)
    rng = np.random.default_rng(2)
    rays = random_rays(rng, 4000, (24.0, 20.0))
    want = terrain.one_scene(nbx * nby).cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    np.testing.assert_array_equal(caster.cast(rays), want)
    assert np.isfinite(want).mean() > 0.3 and np.isinf(want).any()
    assert caster.num_scenes <= kw.get("max_scenes", 300)
    # Change some blocks: their new geometry, stale merged units (their old triangles must
    # not be hit), merges, and the same answers as one scene of the new terrain.
    for step in range(4):  # up and down: a merged scene's old triangles may lie higher
        terrain.z[4:13, 8:17] += rng.uniform(0.5, 3.0) * (-1) ** step * (1 + step)
        # Vertices x 4..12, y 8..16 moved: blocks (0..3, 1..4) share them.
        changed = np.array([b for b in range(nbx * nby) if b // nby <= 3 and b % nby >= 1])
        ranges = np.array([terrain.zrange(b) for b in changed])
        caster.set_zrange(changed, ranges[:, 0], ranges[:, 1])
        rays = random_rays(rng, 3000, (24.0, 20.0))
        want = terrain.one_scene(nbx * nby).cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        np.testing.assert_array_equal(caster.cast(rays), want)
        assert caster.num_scenes <= kw.get("max_scenes", 300)
    if "max_triangles" in kw:  # after a cast, the cap holds but for that cast's scenes
        caster.cast(np.array([[2.0, 2.0, 20.0, 0.0, 0.0, -1.0]], np.float32))
        assert caster.num_triangles <= 400 + 9 * 32


@pytest.mark.parametrize("unit", [1, 2])
def test_frames_route_by_pixel_blocks_with_the_same_hits(unit):
    """Pinhole frames (nadir, oblique, at the horizon, from low and from outside the grid,
    non-square) cast with ``frame`` give the hits of one scene, and with large enough
    units some rays of a high nadir frame are routed by their pixel block."""
    from sim3d import raycast_kernels
    from sim3d.camera import Intrinsics, camera_pose
    from sim3d.render import pinhole_rays

    nbx, nby = 12, 10
    terrain = Terrain(nbx, nby, seed=3)
    caster = caster_of(terrain, nbx, nby, unit=unit)
    scene = terrain.one_scene(nbx * nby)
    cam = Intrinsics.from_fov(160, 120, 90.0)
    poses = [
        camera_pose(24, 20, 30),
        camera_pose(10, 12, 9, yaw_deg=30, pitch_deg=20),
        camera_pose(40, 30, 5, yaw_deg=200, pitch_deg=85),
        camera_pose(-8, 20, 6, yaw_deg=-90, pitch_deg=60),
        camera_pose(47.5, 39.5, 2, yaw_deg=45, pitch_deg=45),
    ]
    for pose in poses:
        rays = pinhole_rays(pose[None], cam).reshape(-1, 6)
        want = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
        np.testing.assert_array_equal(caster.cast(rays, frame=(120, 160)), want)
    # The terrain's 0-6 m relief against 4 or 8 m units: from 30 m, 8 x 8 pixel blocks
    # fit one unit only near nadir, and with 8 m units only.
    rays = pinhole_rays(poses[0][None], cam).reshape(-1, 6)
    inside = raycast_kernels.frame_cells(
        rays, 120, 160, 8, caster.ux, caster.uy, caster.uzlo, caster.uzhi, caster.pad_m
    )
    assert 0.05 < (inside >= 0).mean() < 0.5 if unit == 2 else not (inside >= 0).any()


def test_route_lists_the_blocks_a_ray_meets_in_order():
    """Two flat blocks side by side: at z 0.5 (x 0..4, range 0..1) and z 2.5 (x 4..8,
    range 2..3)."""

    def block(b):
        return grid_mesh(np.full((5, 5), 0.5 + 2.0 * b), 4.0 * b, 0.0)

    caster = BlockCaster(np.array([0.0, 4.0, 8.0]), np.array([0.0, 4.0]), block, pad_m=1e-3)
    caster.set_zrange([0, 1], [0.0, 2.0], [1.0, 3.0])
    rays = np.array(
        [
            [1.0, 2.0, 10.0, 0.0, 0.0, -1.0],  # straight down onto block 0
            [6.0, 2.0, 10.0, 0.0, 0.0, -1.0],  # straight down onto block 1
            [-1.0, 2.0, 0.3, 1.0, 0.0, 0.0],  # level at z 0.3: block 0's box only
            [-1.0, 2.0, 2.7, 1.0, 0.0, 0.0],  # level at z 2.7: over block 0, into block 1
            [1.0, 2.0, 10.0, 0.0, 0.0, 1.0],  # up: nothing
        ],
        np.float32,
    )
    start, blocks, entry = caster.route(rays)
    assert [blocks[start[i] : start[i + 1]].tolist() for i in range(5)] == [[0], [1], [0], [1], []]
    np.testing.assert_allclose(entry[:2], [9.0 - 1e-3, 7.0 - 1e-3], atol=1e-6)  # box tops
    np.testing.assert_allclose(entry[3], 5.0 - 1e-3, atol=1e-6)  # enters x = 4 - pad
    t = caster.cast(rays)
    np.testing.assert_allclose(t, [9.5, 7.5, np.inf, np.inf, np.inf], rtol=1e-6)


def test_the_caster_counts_how_often_a_ray_is_cast():
    """Block 0 flat at z 0.5 but given the loose range 0..5 (a box may be larger than its
    triangles), block 1 flat at z 2.5 (range 2..3): a ray passing through block 0's box
    high above its triangles into block 1 is cast twice, first against block 0 (a miss)."""

    def block(b):
        return grid_mesh(np.full((5, 5), 0.5 + 2.0 * b), 4.0 * b, 0.0)

    caster = BlockCaster(np.array([0.0, 4.0, 8.0]), np.array([0.0, 4.0]), block)
    caster.set_zrange([0, 1], [0.0, 2.0], [5.0, 3.0])
    down = [1.0, 2.0, 10.0, 0.0, 0.0, -1.0]  # onto block 0: one cast
    across = [1.0, 2.0, 6.0, 5.0, 0.0, -3.5]  # over block 0 (z 3.9 at x 4), onto block 1
    t = caster.cast(np.array([down, across], np.float32))
    np.testing.assert_allclose(t, [9.5, 1.0], rtol=1e-6)  # across: z 6 - 3.5 t = 2.5
    assert (caster.rays_cast, caster.scene_casts) == (2, 3)


def test_quads_and_bad_grids():
    np.testing.assert_array_equal(quad_triangles(2), [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])
    with pytest.raises(ValueError, match="ascending"):
        BlockCaster(np.array([0.0, 0.0]), np.array([0.0, 1.0]), None)
    with pytest.raises(ValueError, match="max_triangles"):
        BlockCaster(np.array([0.0, 1.0]), np.array([0.0, 1.0]), None, max_triangles=0)
