import numpy as np
import pytest

from sim3d.textures import (
    STYLES,
    Material,
    Style,
    cast_shadows,
    fractal_noise,
    label_instances,
    slope_shading,
    synthesize_rgb,
)


def box_dsm(n=200, height=10.0):
    z = np.zeros((n, n), np.float32)
    z[90:110, 90:110] = height
    return z


def test_flat_dsm_is_fully_lit():
    lit = cast_shadows(np.zeros((50, 60), np.float32), 0.2, 123.0, 30.0)
    assert lit.shape == (50, 60) and lit.dtype == np.float32
    np.testing.assert_allclose(lit, 1.0, atol=1e-5)


def test_box_shadow_falls_away_from_a_southern_sun():
    # 10 m box, gsd 0.5 m, sun due south at 45 degrees: a 10 m = 20 px shadow to the north
    lit = cast_shadows(box_dsm(), 0.5, 180.0, 45.0)
    col = lit[:, 100]
    assert np.all(col[73:89] < 0.05)  # just north of the box (rows 70..89): dark
    assert np.all(col[:66] > 0.95)  # beyond the shadow's tip: lit
    assert np.all(col[112:] > 0.95)  # sunny south side: lit
    assert np.all(lit[92:108, 92:108] > 0.95)  # the roof itself
    assert 18 <= np.count_nonzero(col[:90] < 0.5) <= 22


def test_box_shadow_length_follows_sun_elevation_east():
    # sun due east at 30 degrees: shadow to the west, 10 / tan(30) = 17.3 m = 34.6 px
    lit = cast_shadows(box_dsm(), 0.5, 90.0, 30.0)
    row = lit[100]
    assert np.all(row[60:88] < 0.05)
    assert 32 <= np.count_nonzero(row[:90] < 0.5) <= 37
    assert np.all(row[112:] > 0.95)


def test_cast_shadows_refuses_bad_input():
    with pytest.raises(ValueError, match="elevation"):
        cast_shadows(box_dsm(), 0.5, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"\(H, W\)"):
        cast_shadows(np.zeros(5, np.float32), 0.5, 0.0, 40.0)


def test_slope_shading_of_planes():
    flat = slope_shading(np.zeros((20, 20), np.float32), 0.5, 180.0, 40.0)
    np.testing.assert_allclose(flat, 1.0, atol=1e-6)
    rows = np.arange(20, dtype=np.float32)[:, None] * np.ones((1, 20), np.float32)
    rising_north = rows * 0.3  # height grows southwards: the plane faces north
    away = slope_shading(rising_north, 1.0, 180.0, 40.0)
    towards = slope_shading(-rising_north, 1.0, 180.0, 40.0)
    assert np.all(away < 0.8) and np.all(towards > 1.1)


def test_fractal_noise_statistics_and_seed():
    a = fractal_noise((256, 256), 16, np.random.default_rng(0), octaves=3)
    b = fractal_noise((256, 256), 16, np.random.default_rng(0), octaves=3)
    assert a.shape == (256, 256) and a.dtype == np.float32
    np.testing.assert_array_equal(a, b)
    assert abs(a.mean()) < 0.25 and 0.6 < a.std() < 1.4


def test_label_instances_splits_components_per_class():
    labels = np.full((20, 20), 2, np.uint8)
    labels[2:6, 2:6] = 1
    labels[10:15, 10:15] = 1
    inst = label_instances(labels)
    assert inst.dtype == np.int32
    assert inst[3, 3] != inst[12, 12] and inst[3, 3] > 0
    assert len(np.unique(inst)) == 3  # two buildings and the grass


def checker_layout(n=128):
    labels = np.full((n, n), 2, np.uint8)  # low vegetation
    labels[:, n // 2 :] = 3  # tree
    return labels


def test_synthesize_rgb_shape_dtype_and_determinism():
    labels = checker_layout()
    a = synthesize_rgb(labels, None, 0.15, STYLES["source"], np.random.default_rng(5))
    b = synthesize_rgb(labels, None, 0.15, STYLES["source"], np.random.default_rng(5))
    c = synthesize_rgb(labels, None, 0.15, STYLES["source"], np.random.default_rng(6))
    assert a.shape == (128, 128, 3) and a.dtype == np.uint8
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    assert a.std() > 5  # textured, not flat colour


def test_source_vegetation_is_greener_than_target():
    labels = checker_layout()
    src = synthesize_rgb(labels, None, 0.15, STYLES["source"], np.random.default_rng(0))
    tgt = synthesize_rgb(labels, None, 0.15, STYLES["target"], np.random.default_rng(0))
    for cls in (2, 3):
        s = src[labels == cls].astype(float).mean(axis=0)
        t = tgt[labels == cls].astype(float).mean(axis=0)
        assert s[1] > s[0] + 20  # summer: green dominates red
        assert (s[1] - s[0]) - (t[1] - t[0]) > 20


def test_each_roof_draws_its_own_colour():
    labels = np.full((100, 100), 0, np.uint8)
    for i in range(5):
        for j in range(5):
            labels[i * 20 + 3 : i * 20 + 17, j * 20 + 3 : j * 20 + 17] = 1
    mats = np.where(labels == 1, Material.ROOF_TILE, Material.AUTO).astype(np.uint8)
    rgb = synthesize_rgb(
        labels, None, 0.15, STYLES["source"], np.random.default_rng(1), materials=mats
    )
    inst = label_instances(labels)
    means = [rgb[inst == k].mean(axis=0) for k in np.unique(inst[labels == 1])]
    assert len(means) == 25
    assert np.ptp(np.asarray(means)[:, 0]) > 15  # red channels differ between roofs
    roof_red = np.mean(means, axis=0)
    assert roof_red[0] > roof_red[2] + 40  # red tiles


def test_shadow_darkens_grass_next_to_a_tall_box():
    labels = np.full((200, 200), 2, np.uint8)
    labels[90:110, 90:110] = 1
    style = Style(sun_azimuth_deg=180.0, sun_elevation_deg=45.0)
    rgb = synthesize_rgb(labels, box_dsm(), 0.5, style, np.random.default_rng(2))
    shadowed = rgb[72:88, 92:108].astype(float).mean()
    sunny = rgb[112:128, 92:108].astype(float).mean()
    assert shadowed < 0.7 * sunny


def test_ignore_pixels_are_neutral_grey():
    labels = checker_layout(32)
    labels[:4] = 255
    rgb = synthesize_rgb(labels, None, 0.15, STYLES["source"], np.random.default_rng(0))
    top = rgb[1:3, 4:28].astype(float)
    assert np.all(np.abs(top.mean(axis=(0, 1)) - 128) < 12)


def test_synthesize_rgb_refuses_mismatched_rasters():
    labels = checker_layout(32)
    with pytest.raises(ValueError, match="heights"):
        synthesize_rgb(
            labels, np.zeros((8, 8), np.float32), 0.15, STYLES["source"], np.random.default_rng(0)
        )
    with pytest.raises(ValueError, match="uint8"):
        synthesize_rgb(
            labels.astype(np.int64), None, 0.15, STYLES["source"], np.random.default_rng(0)
        )


def test_styles_are_valid_and_distinct():
    assert {"source", "target"} <= set(STYLES)
    src, tgt = STYLES["source"], STYLES["target"]
    assert tgt.sun_elevation_deg < src.sun_elevation_deg - 15
    assert src.season != tgt.season and src.asphalt != tgt.asphalt
    with pytest.raises(ValueError, match="sun_elevation_deg"):
        Style(sun_elevation_deg=0.0)
