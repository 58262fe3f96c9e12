"""Off-screen RGB-D rendering of a scene by ray casting its terrain mesh (Open3D, CPU).

Each pixel's ray is cast against the DSM mesh; the hit point gives the z-depth, and its
planar position looks up the orthomosaic (bilinear, the mesh's UV mapping) and the label
raster (nearest only: labels are never interpolated). No GPU and no display are needed.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import open3d as o3d

from sim3d.camera import CameraError, Intrinsics
from sim3d.classes import IGNORE
from sim3d.mesh import terrain_mesh
from sim3d.scene import Scene

__all__ = ["Frame", "NoiseConfig", "Renderer", "pinhole_rays"]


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

    ``mesh_step`` down-samples the mesh (1 = a vertex at every DSM pixel).
    """

    def __init__(self, scene: Scene, mesh_step: int = 1, pose_margin_m: float = 0.5) -> None:
        self.scene = scene
        self.pose_margin_m = pose_margin_m
        mesh = terrain_mesh(scene, mesh_step)
        self.num_triangles = mesh.num_triangles
        self._raycaster = o3d.t.geometry.RaycastingScene()
        self._raycaster.add_triangles(
            o3d.core.Tensor(mesh.vertices), o3d.core.Tensor(mesh.triangles)
        )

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
        """(rays (P, H*W, 6) float32 origin + direction, depth (P, H, W) float32)."""
        rays = pinhole_rays(poses, intrinsics)
        hits = self._raycaster.cast_rays(o3d.core.Tensor.from_numpy(rays.reshape(-1, 6)))
        depth = hits["t_hit"].numpy().reshape(len(poses), intrinsics.height, intrinsics.width)
        return rays, depth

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
