"""Off-screen RGB-D rendering of a scene by ray casting its terrain mesh (Open3D, CPU).

Each pixel's ray is cast against the DSM mesh; the hit point gives the z-depth, and its
planar position looks up the orthomosaic (bilinear, the mesh's UV mapping) and the label
raster (nearest only: labels are never interpolated). No GPU and no display are needed.

Large scenes. The mesh is the one of :func:`sim3d.mesh.terrain_mesh`, cut into square
blocks of ``block_cells`` grid cells, one ray-casting scene each
(:class:`sim3d.raycast.BlockCaster`): a block is meshed and built when a ray first reaches
it, and at most ``max_triangles`` triangles stay built (least recently used blocks are
dropped and rebuilt when needed again). Depths are bit-identical to one scene of the whole
mesh. Measured on the 2-core machine for a 900 m x 900 m town at 0.3 m (18 M triangles):
one scene took 11 s to build before the first frame and held 1.4 GiB; in blocks a frame at
30 m builds the four or fewer blocks it sees (~50 ms each) and memory stays under the cap.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from sim3d.camera import CameraError, Intrinsics
from sim3d.classes import IGNORE
from sim3d.raycast import BlockCaster
from sim3d.scene import Scene

__all__ = ["MAX_SCENES", "Frame", "NoiseConfig", "Renderer", "pinhole_rays"]

MAX_SCENES = 150
"""Ray-casting blocks a renderer holds at most (a process can hold ~1000 Open3D scenes,
see :mod:`sim3d.raycast`); 256-cell blocks of a 900 m scene at 0.3 m are 144."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One rendered image.

    rgb (H, W, 3) uint8; depth (H, W) float32 z-depth in metres, NaN where invalid;
    labels (H, W) uint8 ground-truth class ids, 255 where invalid; valid (H, W) bool, a
    ray hit the scene; pose (4, 4) T_world_cam; intrinsics of the camera.
    """

    rgb: np.ndarray
    depth: np.ndarray
    labels: np.ndarray
    valid: np.ndarray
    pose: np.ndarray
    intrinsics: Intrinsics


@dataclass(frozen=True)
class NoiseConfig:
    """Optional sensor noise; all zero gives exact images."""

    depth_sigma_m: float = 0.0
    """Constant standard deviation of depth noise, metres."""
    depth_sigma_rel2: float = 0.0
    """Depth noise growing with depth squared (stereo-like): sigma = this * depth^2, 1/m."""
    rgb_sigma: float = 0.0
    """Standard deviation of additive colour noise, in 0..255 intensity units."""

    @property
    def enabled(self) -> bool:
        return bool(self.depth_sigma_m or self.depth_sigma_rel2 or self.rgb_sigma)


class Renderer:
    """Renders frames of one scene from any camera pose.

    ``mesh_step`` down-samples the mesh (1 = a vertex at every DSM pixel); ``block_cells``
    is the edge of a ray-casting block in mesh cells; ``max_triangles`` bounds the triangles
    kept built (None: keep every block once built).
    """

    def __init__(
        self,
        scene: Scene,
        mesh_step: int = 1,
        pose_margin_m: float = 0.5,
        block_cells: int = 256,
        max_triangles: int | None = 8_000_000,
    ) -> None:
        if int(mesh_step) != mesh_step or mesh_step < 1:
            raise ValueError(f"mesh_step must be a whole number >= 1, got {mesh_step}")
        if int(block_cells) != block_cells or block_cells < 1:
            raise ValueError(f"block_cells must be a whole number >= 1, got {block_cells}")
        self.scene = scene
        self.pose_margin_m = pose_margin_m
        self._blocks = _TerrainBlocks(scene, int(mesh_step), int(block_cells))
        self.num_triangles = self._blocks.num_triangles
        self.caster = self._blocks.caster(max_triangles)
        """The block ray caster (built blocks, memory held)."""

    def check_pose(self, pose: np.ndarray) -> None:
        """Raise CameraError if a camera pose lies outside the scene or below its surface."""
        pose = np.asarray(pose, float)
        if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
            raise CameraError(f"a pose must be a finite (4, 4) matrix, got shape {pose.shape}")
        x, y, z = pose[:3, 3]
        sx, sy = self.scene.size_m
        if not self.scene.contains(x, y):
            raise CameraError(
                f"camera at ({x:.2f}, {y:.2f}) m lies outside the scene "
                f"(x in [0, {sx:.1f}], y in [0, {sy:.1f}] m)"
            )
        ground = float(self.scene.height_at(x, y))
        if z < ground + self.pose_margin_m:
            raise CameraError(
                f"camera at z = {z:.2f} m is not above the surface ({ground:.2f} m at "
                f"({x:.1f}, {y:.1f})) by the margin of {self.pose_margin_m} m; fly higher"
            )

    def cast(self, poses: np.ndarray, intrinsics: Intrinsics) -> tuple[np.ndarray, np.ndarray]:
        """Ray cast only: poses (P, 4, 4) -> (depth (P, H, W) float32 with inf for misses,
        hit points (P, H, W, 3) float32 scene metres)."""
        rays, depth = self._cast_rays(poses, intrinsics)
        with np.errstate(invalid="ignore"):
            points = rays[..., :3] + depth.reshape(len(depth), -1, 1) * rays[..., 3:]
        return depth, points.reshape(*depth.shape, 3)

    def _cast_rays(
        self, poses: np.ndarray, intrinsics: Intrinsics
    ) -> tuple[np.ndarray, np.ndarray]:
        """(rays (P, H*W, 6) float32 origin + direction, depth (P, H, W) float32 with inf
        for misses)."""
        rays = pinhole_rays(poses, intrinsics)
        depth = self.caster.cast(rays.reshape(-1, 6), (intrinsics.height, intrinsics.width))
        return rays, depth.reshape(len(rays), intrinsics.height, intrinsics.width)

    def render(
        self,
        pose: np.ndarray,
        intrinsics: Intrinsics,
        noise: NoiseConfig | None = None,
        rng: np.random.Generator | None = None,
    ) -> Frame:
        """One frame from ``pose`` (4, 4) T_world_cam."""
        return self.render_many([pose], intrinsics, noise, rng)[0]

    def render_many(
        self,
        poses: list[np.ndarray] | np.ndarray,
        intrinsics: Intrinsics,
        noise: NoiseConfig | None = None,
        rng: np.random.Generator | None = None,
    ) -> list[Frame]:
        """Frames from many poses in one ray cast. Noise needs a seeded ``rng``."""
        poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
        for pose in poses:
            self.check_pose(pose)
        if noise is not None and noise.enabled and rng is None:
            raise ValueError("sensor noise needs a seeded rng: pass rng=np.random.default_rng(s)")
        rays_all, depth_all = self._cast_rays(poses, intrinsics)
        scene = self.scene
        h, sx, sy = scene.shape[0], *scene.size_m
        frames = []
        for pose, rays, depth in zip(poses, rays_all, depth_all, strict=True):
            depth_flat = depth.reshape(-1)
            with np.errstate(invalid="ignore"):  # misses: inf * 0 in a level ray
                x = rays[:, 0] + depth_flat * rays[:, 3]
                y = rays[:, 1] + depth_flat * rays[:, 4]
            valid = np.isfinite(depth_flat) & (x >= 0) & (x <= sx) & (y >= 0) & (y <= sy)
            # Hit position -> continuous pixel coordinates (see Scene.to_pixel); misses are
            # sent to pixel (0, 0) and masked below.
            col = np.where(valid, x / scene.gsd - 0.5, 0).astype(np.float32).reshape(depth.shape)
            row = (
                np.where(valid, h - y / scene.gsd - 0.5, 0).astype(np.float32).reshape(depth.shape)
            )
            valid = valid.reshape(depth.shape)
            rgb = cv2.remap(scene.rgb, col, row, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
            labels = cv2.remap(
                scene.labels, col, row, cv2.INTER_NEAREST, borderMode=cv2.BORDER_REPLICATE
            )
            depth = np.where(valid, depth, np.float32(np.nan))
            if noise is not None and noise.enabled:
                rgb, depth = _add_noise(rgb, depth, noise, rng)
            rgb[~valid] = 0
            labels[~valid] = IGNORE
            frames.append(Frame(rgb, depth, labels, valid, pose.copy(), intrinsics))
        return frames


def _add_noise(
    rgb: np.ndarray, depth: np.ndarray, noise: NoiseConfig, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    if noise.rgb_sigma:
        jitter = rng.normal(0.0, noise.rgb_sigma, rgb.shape)
        rgb = np.clip(rgb + jitter, 0, 255).astype(np.uint8)
    sigma = noise.depth_sigma_m + noise.depth_sigma_rel2 * np.nan_to_num(depth) ** 2
    if np.any(sigma):
        depth = (depth + rng.normal(0.0, 1.0, depth.shape) * sigma).astype(np.float32)
    return rgb, depth


class _TerrainBlocks:
    """The terrain mesh of :func:`sim3d.mesh.terrain_mesh` in square blocks of mesh cells.

    The mesh's vertex grid is ``rows`` x ``cols`` (DSM pixel indices, every ``step``-th and
    the last); block (bx, by) holds the cells of columns ``bx * edge ...`` and of rows
    counted from the north, its y index counting from the south. Vertices and triangles are
    those of the whole mesh (same coordinates, same corner order), so hits are identical.
    """

    def __init__(self, scene: Scene, step: int, edge: int) -> None:
        h, w = scene.shape
        self.scene, self.edge = scene, edge
        self.rows = np.unique(np.r_[np.arange(0, h, step), h - 1])
        self.cols = np.unique(np.r_[np.arange(0, w, step), w - 1])
        nr, nc = len(self.rows), len(self.cols)
        self.num_triangles = 2 * (nr - 1) * (nc - 1)
        self.col_cuts = np.r_[np.arange(0, nc - 1, edge), nc - 1]
        self.row_cuts = np.r_[np.arange(0, nr - 1, edge), nr - 1]  # from the north
        self.nby = len(self.row_cuts) - 1
        x, _ = scene.to_xy(self.cols[self.col_cuts], 0)
        _, y = scene.to_xy(0, self.rows[self.row_cuts])
        self.xb, self.yb = x, y[::-1]  # ascending: south to north
        z = scene.dsm[np.ix_(self.rows, self.cols)]
        nbx = len(self.col_cuts) - 1
        self.zlo = np.empty((nbx, self.nby))
        self.zhi = np.empty((nbx, self.nby))
        for bx in range(nbx):
            for by in range(self.nby):
                rs, cs = self._cells(bx, by)
                block = z[rs, cs]
                self.zlo[bx, by], self.zhi[bx, by] = block.min(), block.max()

    def _cells(self, bx: int, by: int) -> tuple[slice, slice]:
        """Vertex index slices (rows, cols) into the vertex grid of block (bx, by)."""
        k = self.nby - 1 - by
        return (
            slice(self.row_cuts[k], self.row_cuts[k + 1] + 1),
            slice(self.col_cuts[bx], self.col_cuts[bx + 1] + 1),
        )

    def caster(self, max_triangles: int | None) -> BlockCaster:
        caster = BlockCaster(
            self.xb, self.yb, self.load, max_scenes=MAX_SCENES, max_triangles=max_triangles
        )
        caster.set_zrange(np.arange(self.zlo.size), self.zlo.ravel(), self.zhi.ravel())
        return caster

    def load(self, block: int) -> tuple[np.ndarray, np.ndarray]:
        """The vertices (v, 3) float32 and triangles (m, 3) uint32 of ``block``."""
        rs, cs = self._cells(*divmod(block, self.nby))
        scene = self.scene
        cc, rr = np.meshgrid(self.cols[cs], self.rows[rs])
        x, y = scene.to_xy(cc, rr)
        vertices = np.stack([x, y, scene.dsm[rr, cc]], -1).reshape(-1, 3).astype(np.float32)
        nr, nc = cc.shape
        idx = np.arange(nr * nc, dtype=np.uint32).reshape(nr, nc)
        tl, tr = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
        bl, br = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
        # As terrain_mesh: rows grow southwards, (bl, br, tr) runs counter-clockwise.
        triangles = np.concatenate([np.stack([bl, br, tr], -1), np.stack([bl, tr, tl], -1)])
        return vertices, triangles


def pinhole_rays(poses: np.ndarray, intrinsics: Intrinsics) -> np.ndarray:
    """Rays (P, H*W, 6) float32 (origin, direction) of P poses (P, 4, 4) T_world_cam.

    Open3D builds them in C++ through pixel centres with camera-frame z = 1, exactly as
    :func:`sim3d.camera.ray_directions`, so a ray parameter t is the z-depth in metres.
    """
    poses = np.asarray(poses, np.float64).reshape(-1, 4, 4)
    k = o3d.core.Tensor(intrinsics.matrix)
    n = intrinsics.height * intrinsics.width

    def one(pose: np.ndarray) -> np.ndarray:
        rays = o3d.t.geometry.RaycastingScene.create_rays_pinhole(
            k, o3d.core.Tensor(_world_to_camera(pose)), intrinsics.width, intrinsics.height
        )
        return rays.numpy().reshape(n, 6)

    if len(poses) == 1:  # Open3D's own buffer, without a copy
        return one(poses[0])[None]
    rays = np.empty((len(poses), n, 6), np.float32)
    for i, pose in enumerate(poses):
        rays[i] = one(pose)
    return rays


def _world_to_camera(pose: np.ndarray) -> np.ndarray:
    """Inverse of a rigid T_world_cam (4, 4), without a LAPACK call."""
    inv = np.eye(4)
    inv[:3, :3] = pose[:3, :3].T
    inv[:3, 3] = -pose[:3, :3].T @ pose[:3, 3]
    return inv
