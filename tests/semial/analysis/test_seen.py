"""What the human images saw: footprints from a run folder's waypoints, the ground under
them on a hand-made scene, a generated town's districts, and the report's tables."""

import math

import numpy as np
import pytest

from semial.analysis.report import write_report
from semial.analysis.seen import district_raster, human_footprints, seen_mask, seen_shares
from semial.campaign import RunFolder, campaign_preset, with_overrides
from semial.campaign.records import METRICS_COLUMNS
from sim3d.recipes import resolve_scene
from sim3d.scene import Scene


def scene_of(labels: np.ndarray, gsd: float = 1.0, meta: dict | None = None) -> Scene:
    h, w = labels.shape
    rgb = np.zeros((h, w, 3), np.uint8)
    return Scene(rgb, np.zeros((h, w), np.float32), labels.astype(np.uint8), gsd, meta=meta or {})


def run_with_paths(root, strategy="full", waypoints=(), evaluation_scene=None):
    """A smoke-preset run folder (fov 90 degrees: half side = height) with one finished
    mission row and the waypoints (M_i, 3) of each mission."""
    overrides = {"labelling": {"strategy": strategy}}
    if evaluation_scene is not None:
        overrides["evaluation"] = {"scene": evaluation_scene}
    config = with_overrides(campaign_preset("smoke"), overrides)
    run = RunFolder.open(root, config, resume=False, force=False)
    for m, wps in enumerate(waypoints):
        wps = np.asarray(wps, float)
        run.save_arrays("paths", m, path=wps, waypoints=wps)
        row = {c: 0 for c in METRICS_COLUMNS} | {"mission": m, "planner": "frontier"}
        run.commit_mission(row | {"strategy": strategy, "miou": 0.5})
    run.close()
    return root, config


def test_footprints_leave_out_the_later_missions_start(tmp_path):
    missions = [
        [[10, 10, 20], [30, 10, 20], [50, 10, 25]],
        [[10, 10, 20], [10, 40, 20]],  # starts where mission 0 did: no new image there
    ]
    root, config = run_with_paths(tmp_path / "f", waypoints=missions)
    assert config.mission.fov_deg == 90.0
    fp = human_footprints(root, config, 2)
    # mission, x, y and half side = height x tan(45 degrees)
    expected = [[0, 10, 10, 20], [0, 30, 10, 20], [0, 50, 10, 25], [1, 10, 40, 20]]
    np.testing.assert_allclose(fp, expected)
    assert human_footprints(root, config, 1).shape == (3, 4)
    assert human_footprints(root, config, 5).shape == (4, 4)  # only the stored missions
    # self labels no waypoint image: nothing its human saw from the air
    root, config = run_with_paths(tmp_path / "s", "self", missions)
    assert human_footprints(root, config, 2).shape == (0, 4)


def test_the_mask_holds_the_pixel_centres_under_a_footprint():
    scene = scene_of(np.zeros((10, 10)))  # 10 x 10 m at 1 m/px; row 0 is the north edge
    mask = seen_mask(scene, np.array([[0, 2.5, 7.5, 1.5]]))  # x 1..4, y 6..9 metres
    expected = np.zeros((10, 10), bool)
    expected[1:4, 1:4] = True  # centres x 1.5, 2.5, 3.5; y 8.5, 7.5, 6.5
    assert (mask == expected).all()
    # a footprint over the edge is clipped to the scene; none: nothing seen
    assert seen_mask(scene, np.array([[0, 0.0, 0.0, 2.0]])).sum() == 4
    assert not seen_mask(scene, np.zeros((0, 4))).any()


def test_shares_of_the_seen_ground_by_class_and_district():
    labels = np.zeros((10, 10))
    labels[:, 5:] = 5  # clutter in the eastern half
    labels[0, 0] = 255  # an unlabelled pixel counts in no class
    scene = scene_of(labels)
    districts = np.zeros((10, 10), np.uint8)
    districts[:, 5:] = 1
    # x 0..6, y 4..10 metres: the northern 6 rows of the western 6 columns, 36 pixels, 35
    # labelled, the sixth column clutter
    shares = seen_shares(scene, np.array([[0, 3.0, 7.0, 3.0]]), (districts, ("a", "b", "c")))
    assert shares["area"] == pytest.approx(0.36)
    classes = shares["classes"]
    assert classes["impervious"] == pytest.approx(29 / 35)
    assert classes["clutter"] == pytest.approx(6 / 35) and classes["car"] == 0.0
    assert sum(classes.values()) == pytest.approx(1.0)
    # of district a's 50 pixels 30 are seen, of b's 50 six; c is not in the area
    assert shares["districts"]["a"] == pytest.approx(0.6)
    assert shares["districts"]["b"] == pytest.approx(0.12)
    assert math.isnan(shares["districts"]["c"])
    assert "districts" not in seen_shares(scene, np.zeros((0, 4)))


def test_a_generated_towns_districts_are_regenerated_from_its_recipe():
    scene = resolve_scene("smoke")
    raster, kinds = district_raster(scene)
    assert raster.shape == scene.shape and kinds[0] == "centre"
    # the raster's district shares are the ones the generator recorded
    for i, kind in enumerate(kinds):
        share = float((raster == i).mean())
        assert share == pytest.approx(scene.meta["district_fractions"][kind], abs=1e-9)
    # a scene that is no generated town, or whose recipe no longer gives its labels: none
    assert district_raster(scene_of(np.zeros((4, 4)))) is None
    changed = scene_of(np.zeros((4, 4)), meta={"generator": "sim3d.town", "recipe": "smoke"})
    assert district_raster(changed) is None


def test_the_report_shows_what_the_human_images_saw(tmp_path):
    scene = resolve_scene("smoke")
    wps = [[[30, 30, 20], [90, 90, 20]], [[30, 30, 20], [30, 90, 20]]]
    root, config = run_with_paths(tmp_path / "f", waypoints=wps, evaluation_scene="smoke")
    self_root, _ = run_with_paths(tmp_path / "s", "self", wps, evaluation_scene="smoke")
    lines = write_report([root, self_root], tmp_path / "report").read_text().splitlines()
    head = lines.index("## What the human images saw")
    names = list(scene.classes.names)
    assert lines[head + 4] == "| planner / strategy | mission | seeds | area seen | " + (
        " | ".join(names) + " |"
    )
    flown = np.bincount(scene.labels.ravel(), minlength=256)[: len(names)]
    assert (
        lines[head + 6]
        == "| flown area | - | - | 100.0 | "
        + " | ".join(f"{100 * c / flown.sum():.1f}" for c in flown)
        + " |"
    )
    after = {m: human_footprints(root, config, m + 1) for m in (0, 1)}
    for m, row in zip((0, 1), lines[head + 7 : head + 9], strict=True):
        seen = seen_shares(scene, after[m])
        assert row.startswith(f"| frontier / full | {m} | 1 | {100 * seen['area']:.1f} (1 seed) |")
    # two footprints of 40 m in a 120 m town, then a third
    assert lines[head + 7].startswith("| frontier / full | 0 | 1 | 22.2 (1 seed) |")
    assert lines[head + 8].startswith("| frontier / full | 1 | 1 | 33.3 (1 seed) |")
    # the self run labels no waypoint image: no row; the districts table follows
    assert not any(line.startswith("| frontier / self |") for line in lines[head : head + 12])
    districts = lines.index(
        "| planner / strategy | mission | seeds | " + " | ".join(district_raster(scene)[1]) + " |"
    )
    assert lines[districts + 2].startswith("| frontier / full | 0 | 1 |")
