"""meshcat views of campaigns: a live viewer that follows a campaign while it runs (served
by that process, gone when it ends), and the static HTML of a run: one self-contained file
with the scene, every mission's flown path, the final map and, for strategy ``clicks``,
each mission's answered segments coloured by the class answered; it needs no server.

sim3d draws from plain arrays; this module turns semial's maps and run folders into them.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from semial.campaign.config import CampaignConfig, flown_area
from semial.campaign.mission import MissionLog
from semial.config_io import ConfigError
from semial.mapping import VoxelMap, load_map
from sim3d.classes import ClassTable
from sim3d.viz import SceneViewer, colour_map

__all__ = ["LiveMission", "MAP_MODES", "answered_points", "export_run_html", "map_points"]

MAP_MODES = ("class", "uncertainty", "counts")

MAX_POINTS = 200_000
"""Most voxels drawn; the top voxel of every observed column, sub-sampled evenly beyond."""

MISSION_COLOURS = ((255, 60, 200), (255, 200, 0), (0, 220, 255), (120, 255, 80), (255, 120, 40))


def map_points(
    vmap: VoxelMap, classes: ClassTable, mode: str = "class", max_points: int = MAX_POINTS
) -> tuple[np.ndarray, np.ndarray]:
    """The map's surface voxels as (centres (N, 3) metres, colours (N, 3) uint8), coloured by
    class belief (class colours), model uncertainty or training counts (viridis)."""
    if mode not in MAP_MODES:
        raise ConfigError(f"map mode must be one of {', '.join(MAP_MODES)}, got {mode!r}")
    ids = vmap.top_ids().ravel()
    ids = ids[ids >= 0]
    if len(ids) > max_points:
        ids = ids[np.linspace(0, len(ids) - 1, max_points).astype(np.int64)]
    centres = vmap.voxel_centres(ids)
    if mode == "class":
        labels = np.argmax(vmap.probs_of(ids), axis=1).astype(np.uint8)
        colours = classes.colourise(labels[None])[0]
    elif mode == "uncertainty":
        colours = colour_map(vmap.uncertainty_of(ids))
    else:
        colours = colour_map(np.log1p(vmap.train_count_of(ids)), vmin=0.0)
    return centres, colours


def answered_points(
    vmap: VoxelMap, voxel_ids: np.ndarray, answers: np.ndarray, classes: ClassTable
) -> tuple[np.ndarray, np.ndarray]:
    """Answered voxels ``voxel_ids`` (n,) of ``vmap`` with their answered classes ``answers``
    (n,) -> (centres (n, 3) metres, colours (n, 3) uint8 class colours); the centres are
    raised by half a voxel so that they show above the map's own points."""
    centres = vmap.voxel_centres(voxel_ids)
    centres[:, 2] += 0.5 * vmap.resolution[2]
    return centres, classes.colourise(np.asarray(answers, np.uint8)[None])[0]


class LiveMission:
    """Streams a campaign to a live meshcat viewer on localhost (:attr:`url`), served by this
    process: it is there while the process runs, and gone when it ends."""

    def __init__(self, config: CampaignConfig, update_map_every: int = 3) -> None:
        area = flown_area(config)
        self.classes = area.classes
        self.viewer = SceneViewer(quiet=True)  # the caller says where and for how long
        self.viewer.show_scene(area)
        self.viewer.set_view()
        self.update_map_every = update_map_every
        from sim3d.camera import Intrinsics

        m = config.mission
        self.intrinsics = Intrinsics.from_fov(m.image_size, m.image_size, m.fov_deg)

    @property
    def url(self) -> str:
        return self.viewer.url

    def on_waypoint(self, mission: int, log: MissionLog, vmap: VoxelMap) -> None:
        from sim3d.camera import camera_pose

        colour = MISSION_COLOURS[mission % len(MISSION_COLOURS)]
        path = log.path_array()
        if len(path) >= 2:
            self.viewer.add_path(f"missions/{mission:02d}", path, colour)
        here = log.waypoints[-1]
        self.viewer.add_frustum("camera", self.intrinsics, camera_pose(*here), depth=10.0)
        if len(log.waypoints) % self.update_map_every == 0:
            centres, colours = map_points(vmap, self.classes, "class", max_points=50_000)
            self.viewer.add_points("map", centres, colours, size=float(vmap.resolution[0]))


def export_run_html(
    run: str | os.PathLike, html: str | os.PathLike, mode: str = "class", force: bool = False
) -> Path:
    """One self-contained HTML file of a run: the flown area, all missions' paths and
    waypoint frustums, the final map's surface voxels and, for strategy ``clicks``, each
    mission's answered segments (``clicks/mission_XX``, coloured by the class answered; hide
    the map in the viewer's tree to see them alone). An existing ``html`` file is replaced
    only with ``force``."""
    from semial.campaign.run_folder import RunFolder, RunFolderError
    from semial.storage.arrays import read_arrays
    from sim3d.camera import Intrinsics, camera_pose
    from sim3d.files import check_output_file

    if mode not in MAP_MODES:
        raise ConfigError(f"unknown map colouring {mode!r}; choose one of {', '.join(MAP_MODES)}")
    check_output_file(html, suffix=".html", kind="meshcat page", force=force)
    run = Path(run)
    config = RunFolder.stored_config(run)
    RunFolder(run, config).state()  # a damaged state.json is refused before any work
    RunFolder.check_paths(run, config, ("scene",))
    area = flown_area(config)
    m = config.mission
    intrinsics = Intrinsics.from_fov(m.image_size, m.image_size, m.fov_deg)
    paths = sorted((run / "paths").glob("mission_*.npz"))
    if not paths:
        raise RunFolderError(f"{run} has no finished mission yet (no paths/); nothing to show")
    # quiet: the server ends with this function, so its address is of no use to anyone
    with SceneViewer(quiet=True) as viewer:
        viewer.show_scene(area)
        viewer.set_view()
        for i, f in enumerate(paths):
            data = read_arrays(f)
            pts, wps = data["path"], data["waypoints"]
            colour = MISSION_COLOURS[i % len(MISSION_COLOURS)]
            if len(pts) >= 2:
                viewer.add_path(f"missions/{f.stem}", pts, colour, waypoint_size=1.0)
            for j, w in enumerate(wps):
                viewer.add_frustum(
                    f"frustums/{f.stem}/{j:03d}", intrinsics, camera_pose(*w), 6.0, colour
                )
        maps = sorted((run / "maps").glob("mission_*.npz"))
        if maps:
            vmap = load_map(maps[-1])
            centres, colours = map_points(vmap, area.classes, mode)
            viewer.add_points("map", centres, colours, size=float(vmap.resolution[0]))
            _add_answers(viewer, run, vmap, area.classes)
        return viewer.export_html(html)


def _add_answers(viewer: SceneViewer, run: Path, vmap: VoxelMap, classes: ClassTable) -> None:
    """Each mission's answered segments (``clicks/mission_XX.npz``) as one point cloud; the
    final map holds every voxel id answered before (ids never change)."""
    from semial.labelling.clicks import Answers
    from semial.storage.arrays import read_arrays

    for f in sorted((run / "clicks").glob("mission_*.npz")):
        answers = Answers.from_arrays(read_arrays(f))
        if len(answers):
            centres, colours = answered_points(
                vmap, answers.voxel_ids, answers.voxel_classes(), classes
            )
            viewer.add_points(
                f"clicks/{f.stem}", centres, colours, size=1.5 * float(vmap.resolution[0])
            )
