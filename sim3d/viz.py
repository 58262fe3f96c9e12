"""meshcat views of a scene: textured terrain, camera frustums, paths and voxel maps.

Everything is drawn from plain arrays in the scene frame (x east, y north, z up, metres),
so that sim3d needs nothing from semial: a voxel map is shown as ``centres (N, 3)`` and
``colours (N, 3) uint8``, a path as ``points (N, 3)``.

Framing. meshcat's orbit camera always turns about the viewer's origin and its default
camera sits 3 m from it with a 100 m far plane. So all geometry lives under one root node
(``/sim3d``) whose transform moves the scene's centre (at the DSM's lowest height) to the
viewer's origin, in metres (no scaling, so point sizes stay in metres), and
:meth:`SceneViewer.set_view` replaces the default camera by one whose far plane and
distance fit the scene. meshcat's 20 m grid, axes and its two short-range point lights are
hidden, and the ambient light is raised to full so that the orthomosaic shows its own
colours (with its baked-in shading); meshcat's horizontal fill light shades the walls.

Live mode: ``SceneViewer()`` starts meshcat's server on localhost (``.url`` to open in a
browser); ``SceneViewer(zmq_url=...)`` attaches to a running one. Static mode:
:meth:`SceneViewer.export_html` writes the whole scene as one self-contained HTML file.
"""

from __future__ import annotations

import os
import tempfile
from functools import cache
from pathlib import Path

import cv2
import numpy as np

from sim3d.camera import Intrinsics
from sim3d.mesh import terrain_mesh
from sim3d.scene import Scene

__all__ = [
    "VizError",
    "SceneViewer",
    "choose_mesh_step",
    "frustum_segments",
    "colour_map",
    "hex_colour",
]

ROOT = "/sim3d"
"""meshcat path under which every object of a SceneViewer lives."""

MAX_TRIANGLES = 100_000
"""Default triangle budget of the terrain mesh (keeps an exported file small)."""

MAX_TEXTURE_PX = 1024
"""Default longest side in pixels of the terrain texture."""


class VizError(ValueError):
    """Arguments for a view are not usable; the message says what to change."""


# --- pure helpers -----------------------------------------------------------------------------
def choose_mesh_step(shape: tuple[int, int], max_triangles: int = MAX_TRIANGLES) -> int:
    """The smallest pixel step whose terrain mesh of a raster ``shape`` (H, W) has at most
    ``max_triangles`` triangles (as built by :func:`sim3d.mesh.terrain_mesh`)."""
    if max_triangles < 2:
        raise VizError(f"max_triangles must be at least 2, got {max_triangles}")
    h, w = shape

    def count(step: int) -> int:
        nr = len(np.unique(np.r_[np.arange(0, h, step), h - 1]))
        nc = len(np.unique(np.r_[np.arange(0, w, step), w - 1]))
        return 2 * (nr - 1) * (nc - 1)

    step = max(1, int(np.sqrt(2.0 * (h - 1) * (w - 1) / max_triangles)))
    while count(step) > max_triangles:
        step += 1
    return step


def frustum_segments(intrinsics: Intrinsics, pose: np.ndarray, depth: float) -> np.ndarray:
    """Line segments of a camera frustum -> (10, 2, 3) float64 scene metres.

    Four edges from the camera centre to the image corners at z-depth ``depth`` metres,
    the far rectangle (top-left, top-right, bottom-right, bottom-left), and a small
    triangle above the image's top edge that shows which way the image is up.
    pose is T_world_cam (4, 4) with OpenCV camera axes.
    """
    pose = np.asarray(pose, float)
    if pose.shape != (4, 4) or not np.all(np.isfinite(pose)):
        raise VizError(f"pose must be a finite (4, 4) T_world_cam matrix, got shape {pose.shape}")
    if not (np.isfinite(depth) and depth > 0):
        raise VizError(f"frustum depth must be a positive number of metres, got {depth}")
    k = intrinsics
    uv = np.array([[0, 0], [k.width, 0], [k.width, k.height], [0, k.height]], float)
    # The "up" marker: a triangle over the top edge, a tenth of the image height tall.
    uv = np.vstack([uv, [[k.width / 2, -0.1 * k.height]]])
    cam = np.stack([(uv[:, 0] - k.cx) / k.fx, (uv[:, 1] - k.cy) / k.fy, np.ones(5)], -1) * depth
    world = cam @ pose[:3, :3].T + pose[:3, 3]
    c = pose[:3, 3]
    tl, tr, br, bl, up = world
    pairs = [
        (c, tl), (c, tr), (c, br), (c, bl),
        (tl, tr), (tr, br), (br, bl), (bl, tl),
        (tl, up), (up, tr),
    ]  # fmt: skip
    return np.array(pairs)


def colour_map(
    values: np.ndarray,
    vmin: float | None = None,
    vmax: float | None = None,
    cmap: str = "viridis",
    nan_colour: tuple[int, int, int] = (128, 128, 128),
) -> np.ndarray:
    """Scalar values (N,) (e.g. uncertainty, counts) -> colours (N, 3) uint8.

    Values are scaled linearly from [vmin, vmax] (default: their finite min and max) to
    [0, 1] and clipped; ``cmap`` is a matplotlib colour map name. Non-finite values get
    ``nan_colour``.
    """
    from matplotlib import colormaps  # imported on first use: matplotlib is slow to load

    try:
        lut = colormaps[cmap]
    except KeyError:
        raise VizError(
            f"unknown colour map {cmap!r}; use a matplotlib name such as viridis, magma, turbo"
        ) from None
    v = np.asarray(values, float).ravel()
    finite = np.isfinite(v)
    if vmin is None:
        vmin = float(v[finite].min()) if finite.any() else 0.0
    if vmax is None:
        vmax = float(v[finite].max()) if finite.any() else 1.0
    lo, hi = float(vmin), float(vmax)
    span = hi - lo if hi > lo else 1.0
    t = np.clip((np.where(finite, v, lo) - lo) / span, 0.0, 1.0)
    rgb = np.rint(lut(t)[:, :3] * 255).astype(np.uint8)
    rgb[~finite] = nan_colour
    return rgb


def hex_colour(colour: tuple[int, int, int] | int | str) -> int:
    """An RGB colour as (r, g, b) 0..255, 0xRRGGBB or "#rrggbb" -> 0xRRGGBB int."""
    if isinstance(colour, str):
        text = colour.lstrip("#")
        if len(text) != 6:
            raise VizError(f"colour string must look like '#rrggbb', got {colour!r}")
        return int(text, 16)
    if isinstance(colour, int | np.integer):
        if not 0 <= colour <= 0xFFFFFF:
            raise VizError(f"colour int must lie in 0..0xFFFFFF, got {colour:#x}")
        return int(colour)
    rgb = np.asarray(colour)
    if rgb.shape != (3,) or rgb.min() < 0 or rgb.max() > 255:
        raise VizError(f"colour must be (r, g, b) with values 0..255, got {colour!r}")
    r, g, b = (int(round(float(x))) for x in rgb)
    return (r << 16) | (g << 8) | b


def _rgb_png(image: np.ndarray) -> bytes:
    ok, buf = cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_RGB2BGR))
    if not ok:
        raise VizError(f"could not encode an image of shape {image.shape} as PNG")
    return buf.tobytes()


def _check_points(name: str, points: np.ndarray, min_count: int = 1) -> np.ndarray:
    pts = np.asarray(points, float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < min_count:
        raise VizError(f"{name} must be an (N, 3) array with N >= {min_count}, got {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise VizError(f"{name} holds {int(np.sum(~np.isfinite(pts)))} non-finite values")
    return pts


# --- meshcat glue ------------------------------------------------------------------------------
def _import_meshcat():
    """The meshcat module, or an ImportError that names the extra to install."""
    try:
        import meshcat
        import meshcat.geometry
    except ImportError as err:
        raise ImportError(
            f"the 3D viewer needs meshcat ({err}); pip install 'semial[viz]'"
        ) from err
    return meshcat


@cache
def _meshcat_types():
    """meshcat classes that 0.3.2 lacks: a textured mesh (uv attribute), uint8 point colours
    and a camera with a position. Built on first use so that importing sim3d.viz is cheap."""
    g = _import_meshcat().geometry

    def pack(x: np.ndarray, normalized: bool = False) -> dict:
        packed = g.pack_numpy_array(x)
        packed["normalized"] = normalized
        return packed

    class TexturedMeshGeometry(g.TriangularMeshGeometry):
        def __init__(self, vertices, faces, uvs):
            super().__init__(vertices, faces)
            self.uvs = np.asarray(uvs, np.float32)

        def lower(self, object_data):
            data = super().lower(object_data)
            data["data"]["attributes"]["uv"] = pack(self.uvs.T)
            return data

    class ColouredPointsGeometry(g.Geometry):
        """Positions (3, N) float32 and colours (3, N) uint8 (normalised on the GPU)."""

        def __init__(self, position, colour):
            super().__init__()
            self.position, self.colour = position, colour

        def lower(self, object_data):
            attrs = {"position": pack(self.position), "color": pack(self.colour, True)}
            return {"uuid": self.uuid, "type": "BufferGeometry", "data": {"attributes": attrs}}

    class PlacedCamera(g.PerspectiveCamera):
        def __init__(self, position, **kwargs):
            super().__init__(**kwargs)
            self.position = [float(v) for v in position]

        def lower(self):
            data = super().lower()
            data["object"]["position"] = self.position
            return data

    return g, TexturedMeshGeometry, ColouredPointsGeometry, PlacedCamera


class SceneViewer:
    """A meshcat viewer of one scene and what flies over it.

    ``SceneViewer()`` starts meshcat's server on localhost (``zmq_url=None``) or connects to
    the one at ``zmq_url``; ``open=True`` also opens the page in a web browser. meshcat
    prints the server's address when it starts; ``quiet=True`` keeps that line back (for a
    viewer used only to :meth:`export_html`, whose server ends with it: an address printed
    then would be dead once the program ends); :attr:`url` gives it either way. Object names
    are meshcat paths relative to the viewer's root, e.g. ``"paths/planned"``; setting a
    name again replaces that object. Use as a context manager or call :meth:`close`.
    """

    def __init__(self, zmq_url: str | None = None, open: bool = False, quiet: bool = False) -> None:
        import contextlib
        import io

        meshcat = _import_meshcat()
        self._types = _meshcat_types()
        with contextlib.redirect_stdout(io.StringIO()) if quiet else contextlib.nullcontext():
            self._vis = meshcat.Visualizer(zmq_url=zmq_url)
        self._root = self._vis[ROOT]
        self._extent = 100.0
        self._vis["/Grid"].set_property("visible", False)
        self._vis["/Axes"].set_property("visible", False)
        # meshcat's two point lights reach 10 m from the origin (a bright disc at the scene's
        # centre); a full ambient light shows the orthomosaic's own (baked-in) shading.
        for light in ("PointLightPositiveX", "PointLightNegativeX"):
            self._vis[f"/Lights/{light}"].set_property("visible", False)
        self._vis["/Lights/AmbientLight/<object>"].set_property("intensity", 1.0)
        self.set_frame((0.0, 0.0, 0.0), 100.0)
        if open:
            self._vis.open()

    # --- lifecycle ----------------------------------------------------------------------------
    @property
    def url(self) -> str:
        """The web address (http://127.0.0.1:PORT/static/) of the live viewer."""
        if self._vis is None:
            raise VizError("this SceneViewer is closed; make a new one")
        return self._vis.url()

    @property
    def visualizer(self):
        """The underlying ``meshcat.Visualizer`` (for anything this class does not cover)."""
        return self._vis

    def close(self) -> None:
        """Disconnect, and stop the server if this viewer started it. Safe to call twice."""
        if self._vis is None:
            return
        window = self._vis.window
        window.zmq_socket.close(linger=0)
        proc = window.server_proc
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)
            for stream in (proc.stdout, proc.stderr):
                if stream is not None:
                    stream.close()
        self._vis = None

    def __enter__(self) -> SceneViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _node(self, name: str):
        if self._vis is None:
            raise VizError("this SceneViewer is closed; make a new one")
        if not name or name.startswith("/") or "//" in name:
            raise VizError(
                f"object name must be a relative path like 'paths/planned', got {name!r}"
            )
        return self._root[name]

    # --- framing ------------------------------------------------------------------------------
    def set_frame(self, centre: tuple[float, float, float], extent: float) -> None:
        """Put scene point ``centre`` (3,) metres at the viewer's origin and frame a region
        ``extent`` metres across with the camera (see :meth:`set_view`)."""
        if not (np.isfinite(extent) and extent > 0):
            raise VizError(f"extent must be a positive number of metres, got {extent}")
        self._extent = float(extent)
        transform = np.eye(4)
        transform[:3, 3] = -np.asarray(centre, float).reshape(3)
        self._root.set_transform(transform)
        self.set_view()

    def set_view(
        self, elevation_deg: float = 55.0, azimuth_deg: float = -90.0, distance: float | None = None
    ) -> None:
        """Place the viewer's camera on a sphere about the frame's centre.

        azimuth_deg counter-clockwise from east (-90 = looking north from the south),
        elevation_deg above the horizon (90 = straight down, image top north), distance in
        metres (default: the framed extent fills the view: 0.6 * extent / tan(22.5 deg),
        with a 45 degree vertical field of view). The user can orbit from there.
        """
        if not -90.0 < elevation_deg <= 90.0:
            raise VizError(f"elevation must lie in (-90, 90] degrees, got {elevation_deg}")
        fov = 45.0
        if distance is None:
            distance = 0.6 * self._extent / np.tan(np.radians(fov) / 2)
        el, az = np.radians(elevation_deg), np.radians(azimuth_deg)
        # A tiny horizontal offset keeps the orbit controls well defined at 90 degrees.
        horizontal = distance * max(np.cos(el), 1e-3)
        a, b, c = horizontal * np.cos(az), horizontal * np.sin(az), distance * np.sin(el)
        _, _, _, placed_camera = self._types
        # meshcat's camera node is rotated +90 degrees about x (three.js is y-up):
        # viewer (a, b, c) is (a, c, -b) in that node.
        camera = placed_camera(
            (a, c, -b), fov=fov, near=distance / 1000, far=distance + 2 * self._extent
        )
        self._vis["/Cameras/default/rotated"].set_object(camera)

    # --- content ------------------------------------------------------------------------------
    def show_scene(
        self,
        scene: Scene,
        name: str = "terrain",
        texture: str = "rgb",
        max_triangles: int = MAX_TRIANGLES,
        max_texture_px: int = MAX_TEXTURE_PX,
        frame: bool = True,
    ) -> int:
        """Show the scene's terrain as a textured mesh; returns the mesh's pixel step.

        texture "rgb" drapes the orthomosaic, "labels" the class colours (resampled by
        nearest). The mesh uses the smallest step with at most ``max_triangles`` triangles
        and the texture is downscaled to at most ``max_texture_px`` on its longest side.
        ``frame`` centres the view on the scene and fits the camera to it.
        """
        g, textured_mesh, _, _ = self._types
        if texture == "rgb":
            image, interp = scene.rgb, cv2.INTER_AREA
        elif texture == "labels":
            image, interp = scene.classes.colourise(scene.labels), cv2.INTER_NEAREST
        else:
            raise VizError(f"texture must be 'rgb' or 'labels', got {texture!r}")
        if max_texture_px < 2:
            raise VizError(f"max_texture_px must be at least 2, got {max_texture_px}")
        h, w = image.shape[:2]
        scale = min(1.0, max_texture_px / max(h, w))
        if scale < 1.0:
            size = (max(2, round(w * scale)), max(2, round(h * scale)))
            image = cv2.resize(image, size, interpolation=interp)
        step = choose_mesh_step(scene.shape, max_triangles)
        mesh = terrain_mesh(scene, step)
        geometry = textured_mesh(mesh.vertices, mesh.triangles, mesh.uvs)
        # wrap 1001 = THREE.ClampToEdgeWrapping; the PNG's first row is the north edge (v = 1).
        material = g.MeshLambertMaterial(
            map=g.ImageTexture(image=g.PngImage(_rgb_png(image)), wrap=[1001, 1001])
        )
        self._node(name).set_object(geometry, material)
        if frame:
            sx, sy = scene.size_m
            self.set_frame((sx / 2, sy / 2, scene.height_range[0]), max(sx, sy))
        return step

    def add_frustum(
        self,
        name: str,
        intrinsics: Intrinsics,
        pose: np.ndarray,
        depth: float,
        colour: tuple[int, int, int] | int | str = (255, 140, 0),
    ) -> None:
        """Draw the frustum of a camera at ``pose`` (T_world_cam (4, 4)) out to ``depth``
        metres as lines (see :func:`frustum_segments`)."""
        g = self._types[0]
        seg = frustum_segments(intrinsics, pose, depth).reshape(-1, 3)
        geometry = g.PointsGeometry(seg.T.astype(np.float32))
        self._node(name).set_object(
            g.LineSegments(geometry, g.LineBasicMaterial(color=hex_colour(colour)))
        )

    def add_path(
        self,
        name: str,
        points: np.ndarray,
        colour: tuple[int, int, int] | int | str = (255, 0, 255),
        waypoint_size: float = 0.0,
    ) -> None:
        """Draw a polyline through ``points`` (N, 3) scene metres, N >= 2; with
        ``waypoint_size`` > 0 (metres) also a dot at every point."""
        g = self._types[0]
        pts = _check_points("path points", points, min_count=2)
        geometry = g.PointsGeometry(pts.T.astype(np.float32))
        node = self._node(name)
        node.set_object(g.Line(geometry, g.LineBasicMaterial(color=hex_colour(colour))))
        if waypoint_size > 0:
            rgb = np.array([(hex_colour(colour) >> s) & 255 for s in (16, 8, 0)], np.uint8)
            self.add_points(f"{name}/waypoints", pts, np.tile(rgb, (len(pts), 1)), waypoint_size)

    def add_points(
        self, name: str, centres: np.ndarray, colours: np.ndarray, size: float = 1.0
    ) -> None:
        """Draw points (e.g. the voxels of a map): centres (N, 3) scene metres, colours
        (N, 3) uint8, size the dot size in metres (use the voxel size)."""
        g, _, coloured_points, _ = self._types
        pts = _check_points("centres", centres)
        cols = np.asarray(colours)
        if cols.shape != pts.shape or cols.dtype != np.uint8:
            raise VizError(
                f"colours must be (N, 3) uint8 matching centres {pts.shape}, got "
                f"{cols.shape} {cols.dtype}; see colour_map() for scalar values"
            )
        if not (np.isfinite(size) and size > 0):
            raise VizError(f"point size must be a positive number of metres, got {size}")
        geometry = coloured_points(
            np.ascontiguousarray(pts.T, np.float32), np.ascontiguousarray(cols.T)
        )
        self._node(name).set_object(geometry, g.PointsMaterial(size=float(size)))

    def set_visible(self, name: str, visible: bool) -> None:
        """Show or hide an object (and what lies under its name)."""
        self._node(name).set_property("visible", bool(visible))

    def remove(self, name: str) -> None:
        """Delete an object and everything under its name."""
        self._node(name).delete()

    # --- export -------------------------------------------------------------------------------
    def static_html(self) -> str:
        """The current scene as one self-contained HTML page (meshcat's viewer inlined)."""
        if self._vis is None:
            raise VizError("this SceneViewer is closed; make a new one")
        return self._vis.static_html()

    def export_html(self, path: str | os.PathLike) -> Path:
        """Write :meth:`static_html` to ``path`` atomically (a temporary file, then rename)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        html = self.static_html().encode("utf-8")
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
        try:
            with os.fdopen(fd, "wb") as f:
                f.write(html)
            os.chmod(tmp, 0o644)  # mkstemp makes 0600; an export is meant to be shared
            os.replace(tmp, path)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return path
