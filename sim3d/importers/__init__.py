"""Scene importers: real data sets -> :class:`sim3d.scene.Scene`.

* :class:`PotsdamConfig`: ISPRS Potsdam tiles (RGB, colour-coded labels, DSM or nDSM);
* :class:`RastersConfig`: an orthophoto + DSM (+ labels), e.g. OpenDroneMap's outputs;
* :class:`PointCloudConfig`: classified LAS/LAZ point clouds, rasterised.

Each config's ``build()`` returns a Scene whose ``meta`` records the provenance, the
height shift (``height_shift_m``) and the source CRS origin (``origin_crs_m``); see
:mod:`sim3d.importers.rasters`.
"""

from sim3d.importers.geotiff import (
    GeoGrid,
    Raster,
    SceneImportError,
    SceneImportWarning,
    read_raster,
)
from sim3d.importers.pointcloud import DEFAULT_ASPRS, PointCloudConfig, read_clouds
from sim3d.importers.potsdam import PotsdamConfig, parse_tiles
from sim3d.importers.rasters import RastersConfig

__all__ = [
    "DEFAULT_ASPRS",
    "GeoGrid",
    "PointCloudConfig",
    "PotsdamConfig",
    "Raster",
    "RastersConfig",
    "SceneImportError",
    "SceneImportWarning",
    "parse_tiles",
    "read_clouds",
    "read_raster",
]
