"""Terrain meshes: a DSM as a regular triangle grid with UVs into the orthomosaic.

Vertices sit at DSM pixel centres (optionally every ``step``-th pixel), two triangles per
grid cell. Because the orthomosaic is a vertical projection, a vertex's texture coordinate
is its planar position, so renderers may look colours up by hit position directly.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sim3d.scene import Scene

__all__ = ["TerrainMesh", "terrain_mesh"]

EXPORT_FORMATS = (".ply", ".obj", ".glb")


@dataclass(frozen=True, eq=False)
class TerrainMesh:
    """vertices (N, 3) float32 scene metres, triangles (M, 3) uint32 (counter-clockwise seen
    from above, normals up), uvs (N, 2) float32 in [0, 1] (u east, v north), texture the
    orthomosaic (H, W, 3) uint8."""

    vertices: np.ndarray
    triangles: np.ndarray
    uvs: np.ndarray
    texture: np.ndarray

    @property
    def num_triangles(self) -> int:
        return len(self.triangles)

    def to_trimesh(self):
        """A textured ``trimesh.Trimesh`` (imports trimesh and PIL on first use)."""
        import trimesh
        from PIL import Image

        visual = trimesh.visual.TextureVisuals(uv=self.uvs, image=Image.fromarray(self.texture))
        return trimesh.Trimesh(self.vertices, self.triangles, visual=visual, process=False)

    def export(self, path: str | os.PathLike) -> Path:
        """Write the mesh as PLY, OBJ (with its texture next to it) or GLB."""
        path = Path(path)
        if path.suffix.lower() not in EXPORT_FORMATS:
            raise ValueError(
                f"cannot export a mesh as {path.suffix!r}; use one of {', '.join(EXPORT_FORMATS)}"
            )
        path.parent.mkdir(parents=True, exist_ok=True)
        self.to_trimesh().export(path)
        return path


def terrain_mesh(scene: Scene, step: int = 1) -> TerrainMesh:
    """Triangulate ``scene``'s DSM using every ``step``-th pixel (step >= 1)."""
    if int(step) != step or step < 1:
        raise ValueError(f"step must be a whole number >= 1, got {step}")
    h, w = scene.shape
    rows = np.unique(np.r_[np.arange(0, h, step), h - 1])
    cols = np.unique(np.r_[np.arange(0, w, step), w - 1])
    cc, rr = np.meshgrid(cols, rows)
    x, y = scene.to_xy(cc, rr)
    z = scene.dsm[rr, cc]
    vertices = np.stack([x, y, z], -1).reshape(-1, 3).astype(np.float32)
    sx, sy = scene.size_m
    uvs = np.stack([x / sx, y / sy], -1).reshape(-1, 2).astype(np.float32)

    nr, nc = len(rows), len(cols)
    idx = np.arange(nr * nc, dtype=np.uint32).reshape(nr, nc)
    tl, tr = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel()
    bl, br = idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    # Rows grow southwards, so (bl, br, tr) runs counter-clockwise seen from above.
    triangles = np.concatenate([np.stack([bl, br, tr], -1), np.stack([bl, tr, tl], -1)])
    return TerrainMesh(vertices, triangles, uvs, scene.rgb)
