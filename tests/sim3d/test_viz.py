"""sim3d.viz: meshcat views, the exported HTML, and what a real browser draws from it."""

import base64
import shutil
import subprocess
import tempfile
from pathlib import Path

import cv2
import numpy as np
import pytest

from sim3d.camera import Intrinsics, camera_pose
from sim3d.scene import Scene
from sim3d.viz import (
    SceneViewer,
    VizError,
    choose_mesh_step,
    colour_map,
    frustum_segments,
    hex_colour,
)
from tests.fixtures import decode_commands

REPO = Path(__file__).resolve().parents[2]
INSTALL_CHROMIUM = REPO / "scripts" / "install_chromium.sh"
SCREENSHOT_COPY = Path("/tmp/viz_screenshot.png")
GREEN, RED = (30, 200, 30), (220, 30, 30)
SHOT_W, SHOT_H = 800, 600


def green_town() -> Scene:
    """50 x 50 m at 0.5 m/px: strong green ground, a red 10 m building over x, y in
    [20, 35] m (pixel rows 30..59, cols 40..69)."""
    h = w = 100
    rgb = np.empty((h, w, 3), np.uint8)
    rgb[:] = GREEN
    dsm = np.zeros((h, w), np.float32)
    labels = np.zeros((h, w), np.uint8)
    rgb[30:60, 40:70] = RED
    dsm[30:60, 40:70] = 10.0
    labels[30:60, 40:70] = 1
    return Scene(rgb, dsm, labels, 0.5, name="green-town")


PATH = np.array([[5, 5, 30], [45, 5, 30], [45, 45, 30], [5, 45, 30]], float)
VOXELS = np.stack(np.meshgrid(np.arange(5, 15), np.arange(5, 15), [2.0]), -1).reshape(-1, 3)


def attribute(geometry: dict, name: str, dtype, item_size: int) -> np.ndarray:
    attr = geometry["data"]["attributes"][name]
    assert attr["itemSize"] == item_size
    return np.frombuffer(attr["array"].data, dtype).reshape(-1, item_size)


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """One viewer with terrain, path, frustum and voxels; an oblique and a top-down page."""
    out = tmp_path_factory.mktemp("viz")
    with SceneViewer() as viewer:
        assert viewer.url.startswith("http://127.0.0.1:")
        step = viewer.show_scene(green_town())
        viewer.add_path("paths/planned", PATH, (255, 255, 0), waypoint_size=1.0)
        viewer.add_frustum(
            "frustums/0", Intrinsics.from_fov(400, 400, 90), camera_pose(25, 25, 30), 10.0
        )
        viewer.add_points("map/uncertainty", VOXELS, colour_map(VOXELS[:, 0]), size=1.0)
        oblique = viewer.export_html(out / "oblique.html")
        viewer.set_view(elevation_deg=90.0)
        top = viewer.export_html(out / "top.html")
        proc = viewer.visualizer.window.server_proc
    assert proc.poll() is not None, "close() must stop the meshcat server it started"
    return {"step": step, "oblique": oblique, "top": top, "folder": out}


# --- pure helpers ----------------------------------------------------------------------------
def test_mesh_step_meets_the_triangle_budget():
    assert choose_mesh_step((100, 100)) == 1  # 2 * 99 * 99 = 19602 triangles
    # 1000 px: step 4 gives 251 rows (250 cells, 125000 triangles), step 5 gives 80000.
    assert choose_mesh_step((1000, 1000)) == 5
    assert choose_mesh_step((1000, 1000), max_triangles=125_000) == 4
    with pytest.raises(VizError, match="max_triangles"):
        choose_mesh_step((10, 10), max_triangles=1)


def test_nadir_frustum_corners_by_hand():
    # 90 degree square camera at 30 m, far plane 10 m below: corners +-10 m around (10, 20).
    seg = frustum_segments(Intrinsics.from_fov(400, 400, 90), camera_pose(10, 20, 30), 10.0)
    assert seg.shape == (10, 2, 3)
    np.testing.assert_allclose(seg[:4, 0], np.tile([10, 20, 30], (4, 1)))
    # Image top is north, left is west: top-left, top-right, bottom-right, bottom-left.
    expected = [[0, 30, 20], [20, 30, 20], [20, 10, 20], [0, 10, 20]]
    np.testing.assert_allclose(seg[:4, 1], expected, atol=1e-9)
    # The "up" marker points north of the top edge, a tenth of the image height.
    np.testing.assert_allclose(seg[8, 1], [10, 32, 20], atol=1e-9)
    with pytest.raises(VizError, match="depth"):
        frustum_segments(Intrinsics.from_fov(), camera_pose(0, 0, 30), 0.0)


def test_colour_map_values():
    rgb = colour_map(np.array([0.0, 0.5, 1.0, np.nan]))
    assert rgb.dtype == np.uint8 and rgb.shape == (4, 3)
    np.testing.assert_array_equal(rgb[0], [68, 1, 84])  # viridis(0)
    np.testing.assert_array_equal(rgb[2], [253, 231, 37])  # viridis(1)
    np.testing.assert_array_equal(rgb[3], [128, 128, 128])  # non-finite -> grey
    # Fixed limits clip: 5 and 10 both map to the top colour.
    np.testing.assert_array_equal(colour_map([5.0, 10.0], vmin=0, vmax=5), [[253, 231, 37]] * 2)
    with pytest.raises(VizError, match="colour map"):
        colour_map([1.0], cmap="no-such-map")


def test_hex_colour_forms():
    assert hex_colour((255, 128, 0)) == 0xFF8000
    assert hex_colour("#00ff7f") == 0x00FF7F
    assert hex_colour(0x123456) == 0x123456
    with pytest.raises(VizError, match="0..255"):
        hex_colour((300, 0, 0))


# --- the exported page -----------------------------------------------------------------------
def test_export_holds_the_geometry(exported):
    html = exported["oblique"].read_text()
    cmds = decode_commands(html)
    # Terrain: a 100 x 100 px scene fits the budget at full resolution, with UVs and texture.
    assert exported["step"] == 1
    terrain = cmds[("set_object", "/sim3d/terrain")]["object"]
    (geom,) = terrain["geometries"]
    xyz = attribute(geom, "position", np.float32, 3)
    uv = attribute(geom, "uv", np.float32, 2)
    assert xyz.shape == (100 * 100, 3) and uv.shape == (100 * 100, 2)
    np.testing.assert_allclose(xyz[0], [0.25, 49.75, 0.0])  # pixel (0, 0): north-west
    assert xyz[:, 2].max() == 10.0
    assert len(np.frombuffer(geom["data"]["index"]["array"].data, np.uint32)) == 3 * 2 * 99 * 99
    (image,) = terrain["images"]
    png = base64.b64decode(image["url"].split(",", 1)[1])
    tex = cv2.cvtColor(
        cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
    )
    np.testing.assert_array_equal(tex[0, 0], GREEN)
    np.testing.assert_array_equal(tex[45, 55], RED)
    # The path's vertices, exactly.
    path = cmds[("set_object", "/sim3d/paths/planned")]["object"]
    assert path["object"]["type"] == "Line"
    np.testing.assert_allclose(attribute(path["geometries"][0], "position", np.float32, 3), PATH)
    assert path["materials"][0]["color"] == 0xFFFF00
    # Frustum: 10 segments; voxels: one uint8 colour per centre, normalised on the GPU.
    frustum = cmds[("set_object", "/sim3d/frustums/0")]["object"]
    assert attribute(frustum["geometries"][0], "position", np.float32, 3).shape == (20, 3)
    voxels = cmds[("set_object", "/sim3d/map/uncertainty")]["object"]["geometries"][0]
    np.testing.assert_allclose(attribute(voxels, "position", np.float32, 3), VOXELS)
    colours = attribute(voxels, "color", np.uint8, 3)
    np.testing.assert_array_equal(colours, colour_map(VOXELS[:, 0]))
    assert voxels["data"]["attributes"]["color"]["normalized"] is True
    # The root moves the scene centre (25, 25, lowest height 0) to the viewer's origin.
    matrix = np.array(cmds[("set_transform", "/sim3d")]["matrix"]).reshape(4, 4).T
    np.testing.assert_allclose(matrix[:3, 3], [-25, -25, 0])
    camera = cmds[("set_object", "/Cameras/default/rotated")]["object"]["object"]
    assert camera["type"] == "PerspectiveCamera" and camera["far"] > 100


def test_export_is_small_and_atomic(exported):
    size = exported["oblique"].stat().st_size
    # meshcat's viewer script is ~0.85 MB; this scene adds ~0.6 MB.
    assert 0.9e6 < size < 3e6, size
    assert exported["oblique"].stat().st_mode & 0o777 == 0o644
    assert sorted(p.name for p in exported["folder"].iterdir()) == ["oblique.html", "top.html"]


def test_bad_arguments_say_what_to_do():
    with SceneViewer() as viewer:
        with pytest.raises(VizError, match=r"uint8"):
            viewer.add_points("map", VOXELS, np.zeros(VOXELS.shape), size=1.0)
        with pytest.raises(VizError, match="relative path"):
            viewer.add_path("/abs", PATH)
        with pytest.raises(VizError, match="N >= 2"):
            viewer.add_path("one", PATH[:1])
        with pytest.raises(VizError, match="'rgb' or 'labels'"):
            viewer.show_scene(green_town(), texture="depth")
    with pytest.raises(VizError, match="closed"):
        viewer.add_path("late", PATH)
    viewer.close()  # twice is fine


# --- a real browser --------------------------------------------------------------------------
def find_chromium() -> str | None:
    for name in ("chromium", "chromium-browser", "google-chrome"):
        if path := shutil.which(name):
            return path
    return None


@pytest.fixture(scope="session")
def chromium() -> str:
    """Path of a headless Chromium; installs Debian's where missing and possible, else skips."""
    path = find_chromium()
    if path is None:
        run = subprocess.run(
            ["bash", str(INSTALL_CHROMIUM)], capture_output=True, text=True, timeout=900
        )
        path = find_chromium()
        if run.returncode != 0 or path is None:
            reason = run.stderr.strip().splitlines()[-1:] or ["no output"]
            pytest.skip(f"no headless Chromium for the browser test: {reason[0]}")
    return path


def screenshot(chromium: str, html: Path, png: Path) -> np.ndarray:
    """Render ``html`` in headless Chromium (software WebGL) -> (H, W, 3) uint8 RGB."""
    base = [
        chromium, "--headless=new", "--no-sandbox", "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader", "--disable-background-networking",
        "--disable-component-update", "--disable-sync", "--no-first-run",
        "--hide-scrollbars", f"--window-size={SHOT_W},{SHOT_H}",
        "--virtual-time-budget=5000",
    ]  # fmt: skip
    errors = []
    # Software GL works without --disable-gpu on Debian's build; keep it as a fallback.
    for extra in ([], ["--disable-gpu"]):
        png.unlink(missing_ok=True)
        with tempfile.TemporaryDirectory() as profile:
            args = base + extra + [f"--user-data-dir={profile}", f"--screenshot={png}"]
            run = subprocess.run(
                [*args, html.resolve().as_uri()], capture_output=True, text=True, timeout=60
            )
        bgr = cv2.imread(str(png), cv2.IMREAD_COLOR) if png.is_file() else None
        if bgr is not None and bgr.std() > 5:
            return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        errors.append(f"{extra}: rc {run.returncode}, {run.stderr.strip()[-300:]}")
    pytest.fail(f"Chromium drew no usable screenshot of {html}: {errors}")


def hue_masks(rgb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(green, red) masks of strongly saturated pixels (OpenCV hue 0..179)."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    hue, strong = hsv[..., 0].astype(int), (hsv[..., 1] > 120) & (hsv[..., 2] > 60)
    return strong & (abs(hue - 60) <= 10), strong & ((hue <= 8) | (hue >= 172))


@pytest.mark.slow
def test_browser_draws_the_scene(chromium, exported):
    rgb = screenshot(chromium, exported["oblique"], exported["folder"] / "oblique.png")
    shutil.copyfile(exported["folder"] / "oblique.png", SCREENSHOT_COPY)
    assert rgb.shape == (SHOT_H, SHOT_W, 3)
    assert rgb.std() > 20
    green, red = hue_masks(rgb)
    # meshcat's background is a blue gradient: the green and red can only be the terrain.
    assert green.mean() > 0.2, f"ground covers only {green.mean():.1%} of the picture"
    assert red.mean() > 0.03, f"building covers only {red.mean():.1%} of the picture"


def test_browser_top_view_puts_north_up_and_east_right(chromium, exported):
    rgb = screenshot(chromium, exported["top"], exported["folder"] / "top.png")
    _, red = hue_masks(rgb)
    rows, cols = np.nonzero(red)
    # Hand-computed: the camera is 0.6 * 50 / tan(22.5 deg) = 72.4 m above the ground, so the
    # roof (10 m up) shows at 300 px / (62.4 m * tan 22.5 deg) = 11.5 px/m. Its centre lies
    # 2.5 m east and 2.5 m north of the scene centre: column 400 + 29, row 300 - 29.
    assert abs(cols.mean() - 429) < 12 and abs(rows.mean() - 271) < 12, (cols.mean(), rows.mean())
    # The roof spans 14.5 m (pixel centres 20.25..34.75 m): ~167 px, walls seen from above
    # add a little on the sides away from the centre.
    assert 150 < np.ptp(cols) < 200 and 150 < np.ptp(rows) < 200, (np.ptp(cols), np.ptp(rows))


def test_a_quiet_viewer_prints_no_address_and_still_has_one(capsys):
    with SceneViewer() as viewer:
        assert viewer.url in capsys.readouterr().out  # meshcat's own note of its server
    with SceneViewer(quiet=True) as viewer:
        assert viewer.url.startswith("http://127.0.0.1:")
    assert capsys.readouterr().out == ""
