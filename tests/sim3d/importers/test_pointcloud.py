"""Classified point clouds: a hand-made 12 x 8 m LAS/LAZ scene written with laspy."""

import laspy
import numpy as np
import pytest
import tifffile

from sim3d.classes import IGNORE, POTSDAM
from sim3d.importers import DEFAULT_ASPRS, PointCloudConfig, SceneImportError
from sim3d.importers.pointcloud import auto_gsd

E0, N0 = 500000.0, 4000000.0  # CRS offset of the little scene
GREY, RED, GREEN = (120, 120, 120), (200, 30, 30), (60, 160, 50)
BUILDING, TREE, CAR, NOISE = (2, 4, 2, 4), (6, 7, 5, 6), (8, 8.5, 1, 1.5), (3.0, 3.0)


def _grid(x0, x1, y0, y1, step=0.25):
    xs = np.arange(x0 + step / 2, x1, step)
    ys = np.arange(y0 + step / 2, y1, step)
    gx, gy = np.meshgrid(xs, ys)
    return gx.ravel(), gy.ravel()


def make_points():
    """Ground at z = 100 m except a 4 x 4 m hole in the north-east corner; a building
    (6 m), a tree (unclassified, 5 m), a car (unclassified, 1.2 m), a green lawn patch and
    one noise point at 200 m. Returns x, y, z, classes, rgb (N, 3)."""
    gx, gy = _grid(0, 12, 0, 8)
    keep = ~((gx > 8) & (gy > 4))
    parts = [(gx[keep], gy[keep], 100.0, 2, GREY)]
    for (x0, x1, y0, y1), z, code, col in (
        (BUILDING, 106.0, 6, RED),
        (TREE, 105.0, 1, GREEN),
        (CAR, 101.2, 1, GREY),
    ):
        parts.append((*_grid(x0, x1, y0, y1), z, code, col))
    xs, ys, zs, cs, rgbs = [], [], [], [], []
    for x, y, z, code, col in parts:
        xs.append(x)
        ys.append(y)
        zs.append(np.full(len(x), z))
        cs.append(np.full(len(x), code, np.uint8))
        rgbs.append(np.tile(np.asarray(col, np.uint16), (len(x), 1)))
    x, y, z, c, rgb = (np.concatenate(a) for a in (xs, ys, zs, cs, rgbs))
    lawn = (x < 1) & (y > 6) & (c == 2)
    rgb[lawn] = GREEN
    x, y = np.append(x, NOISE[0]), np.append(y, NOISE[1])
    z, c = np.append(z, 200.0), np.append(c, np.uint8(7))
    rgb = np.vstack([rgb, [255, 255, 255]])
    return x + E0, y + N0, z, c, rgb


def write_las(path, x, y, z, c, rgb=None):
    header = laspy.LasHeader(point_format=3 if rgb is not None else 1, version="1.2")
    header.scales = np.array([0.001, 0.001, 0.001])
    header.offsets = np.array([E0, N0, 0.0])
    las = laspy.LasData(header)
    las.x, las.y, las.z = x, y, z
    las.classification = c
    if rgb is not None:
        las.red, las.green, las.blue = (rgb[:, i].astype(np.uint16) * 257 for i in range(3))
    las.write(path)
    return path


def cell(scene, x, y):
    """(row, col) of the scene cell at local metres (x, y)."""
    col, row = scene.to_pixel(x, y)
    return int(round(float(row))), int(round(float(col)))


@pytest.fixture(scope="module")
def coloured(tmp_path_factory):
    path = tmp_path_factory.mktemp("pc") / "cloud.laz"
    return write_las(path, *make_points())


def test_rasterises_highest_points_classes_and_colours(coloured):
    scene = PointCloudConfig((coloured,), gsd=0.5).build()
    assert scene.shape == (16, 24) and scene.gsd == 0.5
    assert scene.meta["origin_crs_m"] == [E0, N0]
    shift = scene.meta["height_shift_m"]
    assert shift == pytest.approx(100.0)
    # The noise point at 200 m is dropped; the building roof is the highest surface.
    assert scene.height_range[1] + shift == pytest.approx(106.0)
    k = POTSDAM.index
    for (x, y), name, colour, z in (
        ((3, 3), "building", RED, 106.0),
        ((6.5, 5.5), "tree", GREEN, 105.0),
        ((8.25, 1.25), "clutter", GREY, 101.2),
        ((0.5, 7.0), "low_vegetation", GREEN, 100.0),  # green ground
        ((6.0, 2.0), "impervious", GREY, 100.0),
    ):
        r, c = cell(scene, x, y)
        assert scene.labels[r, c] == k(name), name
        assert tuple(scene.rgb[r, c]) == colour, name
        assert scene.dsm[r, c] + shift == pytest.approx(z, abs=1e-3), name
    # The 4 x 4 m hole: its middle is beyond the fill radius -> ignore on the ground.
    r, c = cell(scene, 10.5, 6.5)
    assert scene.labels[r, c] == IGNORE
    assert scene.dsm[r, c] + shift == pytest.approx(100.0)
    # Its rim (one cell from data) is filled from the nearest occupied cell.
    r, c = cell(scene, 8.25, 4.75)
    assert scene.labels[r, c] == k("impervious")
    assert scene.meta["rgb_sources"]["points"] > 0.8
    assert scene.meta["asprs_counts"]["7"] == 1


def test_synthesised_colours_without_point_colours(tmp_path):
    x, y, z, c, _ = make_points()
    path = write_las(tmp_path / "plain.las", x, y, z, c)
    scene = PointCloudConfig((path,), gsd=0.5, seed=3).build()
    assert scene.meta["rgb_sources"]["synthetic"] > 0.8
    assert scene.meta["texture_style"] == "source"
    labelled = scene.labels != IGNORE
    assert scene.rgb[labelled].std() > 5  # painted, not flat
    # Without real colours the lawn stays ground: no green test on synthetic colours.
    r, cc = cell(scene, 0.5, 7.0)
    assert scene.labels[r, cc] == POTSDAM.index("impervious")
    again = PointCloudConfig((path,), gsd=0.5, seed=3).build()
    np.testing.assert_array_equal(scene.rgb, again.rgb)
    other = PointCloudConfig((path,), gsd=0.5, seed=4).build()
    assert not np.array_equal(scene.rgb, other.rgb)


def test_several_files_cover_their_union(tmp_path, coloured):
    x, y, z, c, rgb = make_points()
    west = x < E0 + 6
    a = write_las(tmp_path / "a.laz", x[west], y[west], z[west], c[west], rgb[west])
    b = write_las(tmp_path / "b.laz", x[~west], y[~west], z[~west], c[~west], rgb[~west])
    two = PointCloudConfig((a, b), gsd=0.5).build()
    one = PointCloudConfig((coloured,), gsd=0.5).build()
    assert two.shape == one.shape
    np.testing.assert_array_equal(two.labels, one.labels)
    np.testing.assert_array_equal(two.dsm, one.dsm)


def test_orthophoto_replaces_colours_where_it_overlaps(tmp_path, coloured):
    ortho = tmp_path / "ortho.tif"
    blue = np.zeros((16, 12, 3), np.uint8)
    blue[..., 2] = 250  # covers the western half (x 0..6 m) at the scene's GSD
    tifffile.imwrite(
        ortho,
        blue,
        extratags=[
            (33550, "d", 3, (0.5, 0.5, 0.0), False),
            (33922, "d", 6, (0, 0, 0, E0, N0 + 8.0, 0), False),
        ],
    )
    scene = PointCloudConfig((coloured,), rgb=ortho).build()
    assert scene.gsd == 0.5  # taken from the orthophoto
    assert np.all(scene.rgb[:, :12] == (0, 0, 250))
    r, c = cell(scene, 8.25, 1.25)
    assert tuple(scene.rgb[r, c]) == GREY  # east: still the point colours
    assert scene.meta["rgb_sources"]["orthophoto"] == pytest.approx(0.5)


def test_asprs_table_is_overridable(coloured):
    table = {**DEFAULT_ASPRS, 6: "clutter", 1: ("low_vegetation", "low_vegetation")}
    scene = PointCloudConfig((coloured,), gsd=0.5, asprs=table).build()
    r, c = cell(scene, 3, 3)
    assert scene.labels[r, c] == POTSDAM.index("clutter")
    r, c = cell(scene, 6.5, 5.5)
    assert scene.labels[r, c] == POTSDAM.index("low_vegetation")
    with pytest.raises(SceneImportError, match="unknown class 'roof'"):
        PointCloudConfig((coloured,), asprs={6: "roof"}).build()


def test_no_points_in_the_extent(coloured):
    with pytest.raises(SceneImportError, match="no points lie in the extent") as err:
        PointCloudConfig((coloured,), gsd=0.5, bounds=(0, 0, 10, 10)).build()
    assert "the clouds cover x 500000" in str(err.value)


def test_bounds_crop_the_scene(coloured):
    scene = PointCloudConfig((coloured,), gsd=0.5, bounds=(E0 + 2, N0 + 2, E0 + 4, N0 + 4)).build()
    assert scene.shape == (4, 4)
    assert np.all(scene.labels == POTSDAM.index("building"))


def test_bad_files_get_clear_errors(tmp_path, coloured):
    junk = tmp_path / "junk.laz"
    junk.write_bytes(b"LASF but not really" * 10)
    with pytest.raises(SceneImportError, match=r"cannot read .*junk.laz as LAS/LAZ"):
        PointCloudConfig((junk,)).build()
    with pytest.raises(SceneImportError, match="does not exist"):
        PointCloudConfig((tmp_path / "missing.laz",)).build()
    plain = tmp_path / "plain.tif"
    tifffile.imwrite(plain, np.zeros((4, 4, 3), np.uint8))
    with pytest.raises(SceneImportError, match="no GeoTIFF georeference"):
        PointCloudConfig((coloured,), rgb=plain).build()
    with pytest.raises(SceneImportError, match="no point cloud files"):
        PointCloudConfig(())


@pytest.mark.parametrize("keep", [0.3, 0.6, 0.9])
def test_a_truncated_laz_is_named_not_a_traceback(tmp_path, coloured, keep):
    """A crash or a cut-off copy can leave a LAZ file short: the decompressor's error is
    reported as the file's."""
    data = coloured.read_bytes()
    cut = tmp_path / "cut.laz"
    cut.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(SceneImportError, match=r"cannot read .*cut.laz as LAS/LAZ"):
        PointCloudConfig((cut,)).build()


def test_a_laz_whose_decompressor_aborts_is_named_not_a_crash(tmp_path, coloured):
    """A damaged chunk table makes lazrs try to allocate tens of GB and abort the process
    (SIGABRT, found by benchmarks/fuzz_inputs.py): the child that decodes it dies instead,
    and the import names the file."""
    import struct

    data = bytearray(coloured.read_bytes())
    points_at = struct.unpack_from("<I", data, 96)[0]  # LAS header: offset to point data
    table_at = struct.unpack_from("<q", data, points_at)[0]  # LAZ: offset of the chunk table
    struct.pack_into("<I", data, table_at + 4, 0xFFFFFFF0)  # its number of chunks
    damaged = tmp_path / "damaged.laz"
    damaged.write_bytes(bytes(data))
    with pytest.raises(SceneImportError, match=r"cannot read .*damaged.laz as LAZ: the decomp"):
        PointCloudConfig((damaged,)).build()
    assert PointCloudConfig((coloured,), gsd=0.5).build().shape == (16, 24)  # still works


def test_auto_gsd_rounds_to_about_two_points_per_cell():
    assert auto_gsd(400_000, 10_000) == 0.25
    assert auto_gsd(480_000, 240_000) == 1.0
    assert auto_gsd(10, 1e6) == 10.0


@pytest.mark.filterwarnings("ignore:invalid value encountered in cast:RuntimeWarning")  # -inf
def test_damaged_headers_and_options_are_refused_before_memory_runs_out(tmp_path, coloured):
    """What fuzzing found: a header whose offset is -inf, an extent that needs 142 GiB, a
    fill radius of 10^6 cells and a seed of 2**64 (the last two crashed the process)."""
    raw = bytearray(write_las(tmp_path / "far.las", *make_points()[:4]).read_bytes())
    raw[131:147] = np.array([10.0, 10.0]).tobytes()  # damaged x, y scales: a 120 km extent
    far = tmp_path / "far.las"
    far.write_bytes(bytes(raw))
    with pytest.raises(SceneImportError, match="cells of 0.5 m .at most 100,000,000"):
        PointCloudConfig((far,), gsd=0.5).build()
    las = laspy.read(coloured)
    las.header.offsets = np.array([E0, N0, -np.inf])
    las.write(tmp_path / "inf.las")
    with pytest.raises(SceneImportError, match="coordinates that are not finite"):
        PointCloudConfig((tmp_path / "inf.las",), gsd=0.5).build()
    with pytest.raises(SceneImportError, match="fill_radius_px must be 0..1000"):
        PointCloudConfig((coloured,), fill_radius_px=1_000_000)
    with pytest.raises(SceneImportError, match="seed must be"):
        PointCloudConfig((coloured,), seed=2**64)
    with pytest.raises(SceneImportError, match="gsd must be positive"):
        PointCloudConfig((coloured,), gsd=float("inf"))
    # A subnormal gsd (the 10 000-input fuzz run of 2026-12-24): cell counts overflow ints.
    for bounds in (None, (E0, N0, E0 + 10.0, N0 + 10.0)):
        with pytest.raises(SceneImportError, match="inf x inf cells of 4.94066e-324 m"):
            PointCloudConfig((coloured,), gsd=5e-324, bounds=bounds).build()
