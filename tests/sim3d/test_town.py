import numpy as np
import pytest

from sim3d.classes import POTSDAM
from sim3d.scene import Scene
from sim3d.town import DISTRICTS, TownConfig, generate_layout, generate_town

POTSDAM_FRACTIONS = {
    "impervious": 0.29,
    "building": 0.27,
    "low_vegetation": 0.23,
    "tree": 0.15,
    "car": 0.02,
    "clutter": 0.04,
}
BUILDING, TREE, CAR = 1, 3, 4


@pytest.fixture(scope="module")
def small() -> Scene:
    return TownConfig(size_m=120, seed=3).build()


@pytest.fixture(scope="module")
def default_layout():
    return generate_layout(TownConfig())  # 300 m, seed 0: the tuned default town


def test_small_town_is_a_valid_scene(small):
    assert small.shape == (800, 800)
    assert small.rgb.dtype == np.uint8 and small.dsm.dtype == np.float32
    assert small.labels.dtype == np.uint8
    assert set(np.unique(small.labels)) <= set(range(POTSDAM.num_classes))
    Scene(rgb=small.rgb, dsm=small.dsm, labels=small.labels, gsd=small.gsd)  # validates
    assert small.size_m == pytest.approx((120.0, 120.0))
    assert small.meta["generator"] == "sim3d.town"
    assert small.meta["seed"] == 3 and small.meta["style"] == "source"
    assert small.meta["size_m"] == 120.0
    assert sum(small.meta["district_fractions"].values()) == pytest.approx(1.0)


def test_same_config_gives_bit_identical_scene(small):
    again = generate_town(TownConfig(size_m=120, seed=3))
    np.testing.assert_array_equal(again.rgb, small.rgb)
    np.testing.assert_array_equal(again.dsm, small.dsm)
    np.testing.assert_array_equal(again.labels, small.labels)


def test_different_seeds_give_different_towns(small):
    other = TownConfig(size_m=120, seed=4).build()
    assert np.mean(other.labels != small.labels) > 0.2
    assert np.mean(np.abs(other.dsm - small.dsm) > 1.0) > 0.1


def test_layout_matches_the_built_scene(small):
    layout = generate_layout(TownConfig(size_m=120, seed=3))
    np.testing.assert_array_equal(layout.labels, small.labels)
    np.testing.assert_array_equal(layout.dsm, small.dsm)
    assert layout.ground.shape == layout.instances.shape == layout.districts.shape == (800, 800)


def test_style_changes_appearance_not_geometry(small):
    target = TownConfig(size_m=120, seed=3, style="target").build()
    np.testing.assert_array_equal(target.labels, small.labels)
    np.testing.assert_array_equal(target.dsm, small.dsm)
    veg = np.isin(small.labels, (2, 3))
    src = small.rgb[veg].astype(float).mean(axis=0)
    tgt = target.rgb[veg].astype(float).mean(axis=0)
    assert np.linalg.norm(src - tgt) > 15
    # summer vegetation is green, autumn vegetation is yellow-brown (red catches up)
    assert (src[1] - src[0]) - (tgt[1] - tgt[0]) > 15
    assert target.meta["season"] == "autumn"
    assert target.meta["sun_elevation_deg"] < small.meta["sun_elevation_deg"]


def test_default_town_class_fractions_near_potsdam(default_layout):
    counts = np.bincount(default_layout.labels.ravel(), minlength=6)[:6]
    frac = counts / counts.sum()
    for k, name in enumerate(POTSDAM.names):
        assert abs(frac[k] - POTSDAM_FRACTIONS[name]) < 0.06, (name, frac[k])


def test_building_heights_and_pitched_roofs(default_layout):
    lay = default_layout
    above = lay.dsm - lay.ground
    building = lay.labels == BUILDING
    assert above[building].min() >= 3.0 - 1e-3
    assert above[building].max() <= 30.0
    ids = np.unique(lay.instances[building])
    spread = [np.ptp(lay.dsm[(lay.instances == i) & building]) for i in ids[:150]]
    pitched = np.count_nonzero(np.asarray(spread) > 2.0)
    assert pitched >= 30, f"only {pitched} buildings with a roof pitch"
    assert np.count_nonzero(np.asarray(spread) < 1.5) >= 10  # flat roofs too


def test_cars_and_trees_stand_at_plausible_heights(default_layout):
    lay = default_layout
    above = lay.dsm - lay.ground
    car = above[lay.labels == CAR]
    assert 1.0 <= np.median(car) <= 2.0
    assert np.percentile(car, 2) > 0.8 and car.max() < 2.1
    assert np.median(above[lay.labels == TREE]) > 5.0


def test_rare_districts_present_and_rare(default_layout):
    share = np.bincount(default_layout.districts.ravel(), minlength=len(DISTRICTS))
    share = share / share.sum()
    assert 0 < share[DISTRICTS.index("construction")] < 0.1
    assert 0 < share[DISTRICTS.index("industrial")] < 0.2
    assert share[DISTRICTS.index("centre")] > share[DISTRICTS.index("industrial")]


def test_flat_terrain_puts_ground_at_zero():
    lay = generate_layout(TownConfig(size_m=100, seed=1, terrain_amplitude_m=0))
    assert np.all(lay.ground == 0)
    ground_cls = np.isin(lay.labels, (0, 2))
    assert np.percentile(np.abs(lay.dsm[ground_cls]), 90) < 1.5  # hedges are low veg too


def test_gentle_terrain_stays_within_a_few_metres(default_layout):
    g = default_layout.ground
    assert 0.3 < np.ptp(g) < 6.0


def test_meta_survives_save_and_load(tmp_path):
    scene = TownConfig(size_m=100, seed=2, style="winter").build()
    back = Scene.load(scene.save(tmp_path / "town"))
    assert back.meta == scene.meta
    np.testing.assert_array_equal(back.labels, scene.labels)


@pytest.mark.parametrize("size", [50, 99.9, 1000.5, 5000])
def test_size_out_of_range_is_refused(size):
    with pytest.raises(ValueError, match=r"100\.\.1000"):
        TownConfig(size_m=size)


def test_unknown_style_names_the_known_ones():
    with pytest.raises(ValueError, match="source.*target"):
        TownConfig(style="summer")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"district_mix": (1, 1, 1)},
        {"district_mix": (0, 0, 0, 0)},
        {"gsd": 0},
        {"construction_sites": -1},
        {"terrain_amplitude_m": -1},
    ],
)
def test_bad_config_fields_are_refused(kwargs):
    with pytest.raises(ValueError):
        TownConfig(**kwargs)
