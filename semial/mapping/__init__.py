"""Semantic voxel mapping: fusion of predictions into a sparse 3D map, visibility of voxels
from candidate poses, rendering of the map (pseudo labels), persistence and pictures."""

from semial.mapping.io import export_pngs, load_map, save_map, topdown_layers
from semial.mapping.surface import MapRender, Surface, Visibility, heightfield_quads
from semial.mapping.voxel_map import FuseStats, MapError, VoxelMap, VoxelMapConfig, backproject

__all__ = [
    "FuseStats",
    "MapError",
    "MapRender",
    "Surface",
    "Visibility",
    "VoxelMap",
    "VoxelMapConfig",
    "backproject",
    "export_pngs",
    "heightfield_quads",
    "load_map",
    "save_map",
    "topdown_layers",
]
