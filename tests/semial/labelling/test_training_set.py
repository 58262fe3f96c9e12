"""Labelling after a mission on hand-made scenes: who labels which pixels of which image."""

from dataclasses import replace

import numpy as np
import pytest

from semial.labelling.config import LabellingConfig
from semial.labelling.selection import region_impurity, scaled_alpha
from semial.labelling.training_set import (
    add_training_counts,
    label_by_human,
    pseudo_confusion,
    training_set,
)
from semial.mapping import VoxelMapConfig, backproject
from semial.metrics import IGNORE_INDEX
from semial.storage.frames import FrameStore
from semial.training import SOURCE_HUMAN, SOURCE_PSEUDO
from sim3d.camera import Intrinsics, camera_pose
from sim3d.render import Renderer
from sim3d.scene import Scene
from tests.fixtures import collect_frames, make_scene

K = 6
INTRINSICS = Intrinsics.from_fov(40, 40, 90)


@pytest.fixture()
def collected(tmp_path):
    """Two waypoint and two stream frames over a 40 m scene, fused into a map with the
    ground truth as the prediction."""
    visits = [((12, 12), "waypoint"), ((28, 28), "waypoint"), ((20, 12), "stream")]
    visits.append(((12, 28), "stream"))
    scene = make_scene(h=80, w=80, gsd=0.5)
    return collect_frames(scene, 0.5, visits, K, INTRINSICS, tmp_path / "frames")


def test_alpha_is_scaled_with_the_image_area():
    assert scaled_alpha(1000, 400 * 400) == 1000
    assert scaled_alpha(1000, 200 * 200) == 250  # 0.625 % of the pixels at any size
    assert scaled_alpha(1000, 40 * 40) == 10
    assert scaled_alpha(1, 10) == 1


def test_region_impurity_ignores_invalid_pixels():
    pred = np.zeros((5, 5), np.uint8)
    pred[:, 3:] = IGNORE_INDEX  # invalid right part: not a class border
    assert region_impurity(pred, K).max() == 0.0
    pred[:, 3:] = 1  # a real border between classes 0 and 1
    assert region_impurity(pred, K)[2, 2] == pytest.approx(
        -(2 / 3) * np.log(2 / 3) - (1 / 3) * np.log(1 / 3)
    )


def test_semi_labels_waypoints_sparsely_and_pseudo_labels_in_between_images(collected):
    store, vmap, keys = collected
    config = LabellingConfig(strategy="semi")
    human = label_by_human(store, keys, config, K, np.random.default_rng(0))
    assert sorted(human) == keys[:2]  # waypoint images only
    for lab in human.values():
        assert int((lab != IGNORE_INDEX).sum()) == scaled_alpha(1000, 40 * 40)
    data, train_keys = training_set(
        store, human, vmap, config, INTRINSICS, np.random.default_rng(0)
    )
    assert train_keys == keys
    for key, sample in zip(train_keys, data, strict=True):
        sources = set(np.unique(sample.source[sample.labels != IGNORE_INDEX]).tolist())
        assert sources == ({SOURCE_HUMAN} if key in human else {SOURCE_PSEUDO})
    # pseudo labels are the map's classes, here the ground truth
    stream = store.load(keys[2])
    lab = data[2].labels
    assert np.all(lab[lab != IGNORE_INDEX] == stream.labels[lab != IGNORE_INDEX])


def test_pseudo_labels_on_all_images_when_asked_and_none_for_full(collected):
    store, vmap, keys = collected
    rng = np.random.default_rng(0)
    config = LabellingConfig(strategy="semi", pseudo_images="all")
    human = label_by_human(store, keys, config, K, rng)
    data, _ = training_set(store, human, vmap, config, INTRINSICS, rng)
    assert SOURCE_PSEUDO in np.unique(data[0].source)
    full = LabellingConfig(strategy="full")
    human = label_by_human(store, keys, full, K, rng)
    data, train_keys = training_set(store, human, vmap, full, INTRINSICS, rng)
    assert train_keys == keys[:2]
    assert np.array_equal(data[0].labels, store.load(keys[0]).labels)  # dense
    own = LabellingConfig(strategy="self")
    assert label_by_human(store, keys, own, K, rng) == {}
    _, train_keys = training_set(store, {}, vmap, own, INTRINSICS, rng)
    assert train_keys == keys


def test_training_counts_cover_each_images_field_of_view_once(collected):
    store, vmap, keys = collected
    counted = add_training_counts(vmap, store, keys[:1], INTRINSICS)
    seen = vmap.render(store.load(keys[0]).pose, INTRINSICS)
    ids = np.unique(seen.voxel_ids[seen.observed])
    assert counted == len(ids) > 100
    assert np.all(vmap.train_count_of(ids) == 1.0)
    add_training_counts(vmap, store, keys[:1], INTRINSICS)
    assert np.all(vmap.train_count_of(ids) == 2.0)


# --- a scene with one class border and a map certain on one side of it --------------------
CAMERA = Intrinsics.from_fov(32, 32, 60.0)
BORDER_X = 20.0
# (position, kind): two waypoint images over the border, one stream image between them
SHOTS = [((20.0, 16.0, 20.0), "waypoint"), ((20.0, 20.0, 20.0), "stream")]
SHOTS += [((20.0, 24.0, 20.0), "waypoint")]
# alpha per 400 x 400 px: 20 human and 30 pseudo pixels of a 32 x 32 image
SEMI = LabellingConfig(
    strategy="semi", human_alpha=3125, human_beta=0.05, pseudo_alpha=4688, pseudo_beta=0.4
)


def halves_scene() -> Scene:
    """Flat 40 x 40 m: class 0 west of x = 20 m, class 2 east of it."""
    h = w = 80  # 0.5 m/px
    labels = np.zeros((h, w), np.uint8)
    labels[:, w // 2 :] = 2
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[..., 1] = labels * 100
    return Scene(rgb, np.zeros((h, w), np.float32), labels, 0.5)


@pytest.fixture
def halves(tmp_path):
    """The shots over ``halves_scene`` (predictions = truth), fused into a map with the true
    classes and an uncertainty of 0.1 west of the border, 0.6 east of it."""
    scene = halves_scene()
    store = FrameStore(tmp_path / "frames")
    vmap = VoxelMapConfig(resolution_xy=0.5, resolution_z=0.5).build(
        np.array([0.0, 0.0, -2.0]), np.array([40.0, 40.0, 30.0]), K
    )
    for position, kind in SHOTS:
        f = Renderer(scene).render(camera_pose(*position), CAMERA)
        assert f.valid.all()  # every pixel sees the scene
        store.add(0, kind, f.rgb, f.depth, f.labels, f.labels.copy(), f.pose)
        probs = np.eye(K, dtype=np.float32)[f.labels]
        points, pix = backproject(f.depth, f.pose, CAMERA)
        unc = np.zeros(f.depth.shape, np.float32)
        unc.reshape(-1)[pix] = np.where(points[:, 0] < BORDER_X, 0.1, 0.6)
        vmap.fuse(f.depth, f.pose, CAMERA, probs, unc)
    return store, vmap


def test_semi_human_labels_are_alpha_pixels_of_highest_impurity(halves):
    store, _ = halves
    human = label_by_human(store, store.keys(), SEMI, K, np.random.default_rng(0))
    assert sorted(human) == ["mission_00/0000", "mission_00/0002"]
    for key, lab in human.items():
        frame = store.load(key)
        chosen = lab != IGNORE_INDEX
        assert chosen.sum() == 20  # scaled_alpha(3125, 32 * 32)
        np.testing.assert_array_equal(lab[chosen], frame.labels[chosen])  # the truth there
        # 5 % of 32 x 32 = 52 pixels to draw from, all in the two columns at the class
        # border (64 pixels of impurity > 0): every chosen pixel has both classes around it
        assert np.all(region_impurity(frame.pred, K)[chosen] > 0)
        assert set(np.unique(lab[chosen])) == {0, 2}
    again = label_by_human(store, store.keys(), SEMI, K, np.random.default_rng(0))
    assert all(np.array_equal(human[k], again[k]) for k in human)  # same seed, same pixels


def test_pseudo_labels_come_from_the_most_certain_map_pixels(halves):
    store, vmap = halves
    rng = np.random.default_rng(2)
    config = replace(SEMI, pseudo_images="all")
    human = label_by_human(store, store.keys(), config, K, rng)
    data, keys = training_set(store, human, vmap, config, CAMERA, rng)
    assert keys == store.keys()
    for key, sample in zip(keys, data, strict=True):
        truth = store.load(key).labels
        n_human = sample.count(SOURCE_HUMAN)
        assert n_human == (20 if key in human else 0)
        if key in human:  # a human label wins where both fall on one pixel
            hum = sample.source == SOURCE_HUMAN
            np.testing.assert_array_equal(sample.labels[hum], human[key][hum])
        # alpha = 30 pixels (fewer where a human label took the pixel) among the 40 % most
        # certain map pixels, i.e. of the western half (0.1), whose class is 0
        pseudo = sample.source == SOURCE_PSEUDO
        assert 30 - n_human <= pseudo.sum() <= 30
        assert np.all(sample.labels[pseudo] == 0) and np.all(truth[pseudo] == 0)
        assert np.all(sample.labels[sample.source == 0] == IGNORE_INDEX)


def test_overlapping_images_count_their_common_voxels_twice(halves):
    store, vmap = halves
    first, _, last = store.keys()
    assert add_training_counts(vmap, store, [first, last], CAMERA) > 0
    views = [vmap.render(store.load(k).pose, CAMERA) for k in (first, last)]
    a, b = (set(np.unique(v.voxel_ids[v.observed]).tolist()) for v in views)
    both, one = sorted(a & b), sorted(a ^ b)
    assert len(both) > 100 and len(one) > 100  # the footprints, 8 m apart, overlap
    assert np.all(vmap.train_count_of(np.array(both)) == 2.0)
    assert np.all(vmap.train_count_of(np.array(one)) == 1.0)
    assert vmap.train_counts().sum() == 2 * len(both) + len(one)


def test_pseudo_labels_from_a_map_of_the_truth_are_all_right_and_wrong_ones_are_counted(collected):
    # the map holds the ground truth as its prediction: every sparse (most certain) pseudo
    # label is the truth
    store, vmap, keys = collected
    config = LabellingConfig(strategy="self", self_pseudo="sparse")
    data, train_keys = training_set(store, {}, vmap, config, INTRINSICS, np.random.default_rng(0))
    conf = pseudo_confusion(data, train_keys, store, K)
    pseudo = sum(s.count(SOURCE_PSEUDO) for s in data)
    assert conf.sum() == pseudo > 0 and np.trace(conf) == conf.sum()
    # shift one image's pseudo labels to the next class: each is off the diagonal now
    first = data[0]
    mine = first.source == SOURCE_PSEUDO
    assert mine.any()
    first.labels[mine] = (first.labels[mine] + 1) % K
    conf2 = pseudo_confusion(data, train_keys, store, K)
    assert conf2.sum() == conf.sum() and np.trace(conf2) == conf.sum() - int(mine.sum())


def test_self_with_dense_pseudo_labels_labels_every_observed_pixel_with_the_map(collected):
    store, vmap, keys = collected
    config = LabellingConfig(strategy="self", self_pseudo="dense")
    data, train_keys = training_set(store, {}, vmap, config, INTRINSICS, np.random.default_rng(0))
    assert train_keys == store.keys()
    for sample, key in zip(data, train_keys, strict=True):
        view = vmap.render(store.load(key).pose, INTRINSICS)
        candidates = view.observed & (view.labels != IGNORE_INDEX) & np.isfinite(view.uncertainty)
        assert np.array_equal(sample.source == SOURCE_PSEUDO, candidates)
        assert np.array_equal(sample.labels[candidates], view.labels[candidates])
    sparse, _ = training_set(
        store,
        {},
        vmap,
        LabellingConfig(strategy="self", self_pseudo="sparse"),
        INTRINSICS,
        np.random.default_rng(0),
    )
    assert sum(s.count(SOURCE_PSEUDO) for s in sparse) < sum(s.count(SOURCE_PSEUDO) for s in data)
