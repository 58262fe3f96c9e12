"""Variety by place (sim3d.town.places): colours and materials that differ between the
superblocks of one town, rare zones at seeded positions, a source world without the
target's rare content, and towns without the features drawn exactly as before."""

import numpy as np
import pytest

from sim3d.recipes import load_recipe
from sim3d.textures import STYLES, Material, PlaceTints, synthesize_rgb
from sim3d.town import DISTRICTS, TownConfig, generate_layout, generate_town
from sim3d.town.places import RARE_KINDS

BUILDING, LOW_VEG = 1, 2


def zone_means(rgb, labels, zones, cls, least=2000):
    """(Z, 3) mean colour of class ``cls`` in each superblock holding enough of it."""
    out = []
    for z in np.unique(zones[zones > 0]):
        sel = (zones == z) & (labels == cls)
        if sel.sum() >= least:
            out.append(rgb[sel].mean(axis=0))
    return np.array(out)


@pytest.fixture(scope="module")
def pair():
    """One layout painted with one appearance everywhere and with variety by place."""
    plain = TownConfig(size_m=400, gsd=0.5, seed=4, style="places")
    varied = TownConfig(size_m=400, gsd=0.5, seed=4, style="places", place_variety=0.8)
    return plain.build(), varied.build(), generate_layout(varied)


def test_colours_differ_between_the_superblocks_of_one_town(pair):
    plain, varied, layout = pair
    assert np.array_equal(plain.labels, varied.labels)  # appearance only: same layout
    # the spread of the superblocks' mean colours of a class grows: roofs of one family and
    # tint per superblock; lawns less, as their colour varies by place already (parks'
    # meadows against gardens, dry patches, shade)
    for cls, factor in ((BUILDING, 1.5), (LOW_VEG, 1.2)):
        spread_plain = zone_means(plain.rgb, plain.labels, layout.zones, cls).std(axis=0).mean()
        spread_varied = zone_means(varied.rgb, varied.labels, layout.zones, cls).std(axis=0)
        assert spread_varied.mean() > factor * spread_plain, (cls, spread_plain, spread_varied)


def test_each_superblock_keeps_to_its_roof_family(pair):
    _, _, layout = pair
    plain = generate_layout(TownConfig(size_m=400, gsd=0.5, seed=4))
    pitched = (Material.ROOF_TILE, Material.ROOF_SLATE)

    def dominant_share(mat):
        shares = []
        for z in np.unique(layout.zones[layout.zones > 0]):
            roofs = mat[(layout.zones == z) & np.isin(mat, pitched)]
            if roofs.size > 500:
                shares.append(np.bincount(roofs).max() / roofs.size)
        return np.mean(shares)

    assert dominant_share(layout.materials) > dominant_share(plain.materials) + 0.1


def test_rare_zones_sit_at_seeded_positions():
    def layout(seed):
        return generate_layout(TownConfig(size_m=600, gsd=1.0, seed=seed, rare_zones=3))

    a, again, other = layout(5), layout(5), layout(6)
    assert np.array_equal(a.rare_centres, again.rare_centres)
    assert np.array_equal(a.districts, again.districts)
    assert not np.allclose(a.rare_centres, other.rare_centres)
    assert a.rare_centres.shape == (3, 2)
    rows, cols = np.indices(a.districts.shape)
    for kind, (u, v) in zip(RARE_KINDS, a.rare_centres, strict=True):
        sel = a.districts == DISTRICTS.index(kind)
        assert sel.mean() > 0.01, kind
        # the zone's pixels cluster around its centre: two superblocks of ~100-130 m
        dist = np.hypot(cols[sel] + 0.5 - u, rows[sel] + 0.5 - v)
        assert np.median(dist) < 130, (kind, np.median(dist))
    # zones sit away from the town centre
    assert np.all(np.linalg.norm(a.rare_centres - 300, axis=1) >= 0.3 * 600 - 1e-9)


def test_the_source_world_lacks_the_targets_rare_content():
    def content(name):
        town = dict(load_recipe(name)["town"], gsd=1.0)
        layout = generate_layout(TownConfig(**town))
        districts = np.bincount(layout.districts.ravel(), minlength=len(DISTRICTS))
        containers = (layout.materials == Material.CONTAINER).mean()
        return districts / districts.sum(), containers

    source, source_containers = content("places-source")
    target, target_containers = content("places")
    for kind in ("industrial", "construction", "depot", "parking"):
        assert source[DISTRICTS.index(kind)] == 0, kind
        assert target[DISTRICTS.index(kind)] > 0.02, kind
    assert source_containers < 0.002 < 0.02 < target_containers


def test_tints_that_change_nothing_paint_the_same_image():
    layout = generate_layout(TownConfig(size_m=100, gsd=0.5, seed=2))
    zone = layout.zones
    neutral = PlaceTints(
        zone=zone,
        gain=np.ones((int(zone.max()) + 1, 256, 3), np.float32),
        keep=np.ones((int(zone.max()) + 1, 256, 16), bool),
    )
    args = (layout.labels, layout.dsm, 0.5, STYLES["places"])
    kw = dict(materials=layout.materials, instances=layout.instances)
    plain = synthesize_rgb(*args, np.random.default_rng(1), **kw)
    tinted = synthesize_rgb(*args, np.random.default_rng(1), tints=neutral, **kw)
    assert np.array_equal(plain, tinted)


def test_the_places_style_sun_is_a_survey_flights():
    assert 35 <= STYLES["places"].sun_elevation_deg <= 55
    meta = generate_town(TownConfig(size_m=100, gsd=1.0, style="places", rare_zones=1)).meta
    assert meta["rare_zones"] == 1 and len(meta["rare_zone_centres_m"]) == 1


@pytest.mark.parametrize(
    "kwargs", [{"place_variety": 1.5}, {"rare_zones": 7}, {"rare_zone_blocks": 0}]
)
def test_bad_place_fields_are_refused(kwargs):
    with pytest.raises(ValueError):
        TownConfig(**kwargs)
