"""One-click labels on a hand-made scene: a building, a lawn and a tree on open ground."""

import numpy as np
import pytest

from semial.labelling.clicks import Answers, annotate, answer_segments, best_views, click_labels
from semial.labelling.config import ClickConfig, LabellingConfig
from semial.labelling.training_set import human_seconds, training_set
from semial.mapping import map_segments
from semial.metrics import IGNORE_INDEX
from semial.training import SOURCE_HUMAN, SOURCE_PSEUDO
from sim3d.camera import Intrinsics
from sim3d.scene import Scene
from tests.fixtures import collect_frames

K = 6
INTRINSICS = Intrinsics.from_fov(40, 40, 90)


def town() -> Scene:
    """40 m x 40 m at 0.5 m/px: ground (0), a 6 m building (1) of 15 m x 15 m, a lawn (2)
    of 10 m x 10 m and a 3 m tree (3) of 5 m x 10 m."""
    n = 80
    labels = np.zeros((n, n), np.uint8)
    dsm = np.zeros((n, n), np.float32)
    labels[10:40, 10:40], dsm[10:40, 10:40] = 1, 6.0
    labels[50:70, 10:30] = 2
    labels[50:60, 50:70], dsm[50:60, 50:70] = 3, 3.0
    return Scene(np.zeros((n, n, 3), np.uint8), dsm, labels, 0.5, name="town")


def collect(tmp_path):
    """Four frames (two waypoints, two in-between) fused into a 1 m map, with the ground
    truth as the prediction."""
    visits = [((14, 26), "waypoint"), ((26, 14), "waypoint"), ((20, 20), "stream")]
    visits.append(((26, 26), "stream"))
    return collect_frames(town(), 1.0, visits, K, INTRINSICS, tmp_path / "frames")


def test_the_annotator_answers_the_majority_and_errs_at_its_rate():
    rng = np.random.default_rng(0)
    truth = np.array([0, 0, 1, IGNORE_INDEX, 1, 0], np.uint8)
    assert annotate(truth, K, 0.0, rng) == (0, 0, pytest.approx(0.6))
    assert annotate(np.array([2, 1], np.uint8), K, 0.0, rng)[0] == 1  # ties: lowest class
    assert annotate(np.full(4, IGNORE_INDEX, np.uint8), K, 0.0, rng) is None

    def answers(rate, seed):
        rng = np.random.default_rng(seed)
        return np.array([annotate(truth, K, rate, rng)[0] for _ in range(2000)])

    wrong = answers(0.3, 7) != 0
    assert 0.27 < wrong.mean() < 0.33
    np.testing.assert_array_equal(answers(0.3, 7), answers(0.3, 7))  # seeded
    always = answers(1.0, 1)
    assert set(always.tolist()) == {1, 2, 3, 4, 5}  # every other class, never the truth


def test_answers_on_a_known_scene(tmp_path):
    store, vmap, keys = collect(tmp_path)
    config = ClickConfig(per_mission=2, score="size", min_voxels=5)
    answers = answer_segments(vmap, store, INTRINSICS, config, np.random.default_rng(0))
    # The two largest segments: the open ground and the building (roof and seen walls).
    assert len(answers) == 2
    np.testing.assert_array_equal(answers.answer, [0, 1])
    np.testing.assert_array_equal(answers.truth, answers.answer)
    # Most shown pixels are of the answered class (1 m voxels against 0.7 m pixels: the
    # building's rendered edges and walls overlap the ground in a few pixels).
    assert answers.purity[0] == 1.0 and answers.purity[1] > 0.85
    assert np.all(np.diff(answers.score) <= 0)  # shown best first
    # Their voxels, and only theirs, carry the answered class in the map.
    human = vmap.human_classes()
    np.testing.assert_array_equal(np.flatnonzero(human != 255), np.sort(answers.voxel_ids))
    np.testing.assert_array_equal(human[answers.voxel_ids], answers.voxel_classes())
    roof = answers.voxels(1)
    centres = vmap.voxel_centres(roof)
    assert np.all((centres[:, 0] > 4) & (centres[:, 0] < 21) & (centres[:, 1] > 19))
    # Later segments leave the answered voxels out; more clicks answer the lawn and the tree.
    more = answer_segments(
        vmap, store, INTRINSICS, ClickConfig(per_mission=10, min_voxels=5), np.random.default_rng(0)
    )
    assert not set(more.voxel_ids.tolist()) & set(answers.voxel_ids.tolist())
    assert {2, 3} <= set(more.answer.tolist())
    np.testing.assert_array_equal(more.truth, more.answer)

    saved = Answers.from_arrays(answers.to_arrays())
    np.testing.assert_array_equal(saved.voxel_ids, answers.voxel_ids)
    assert saved.image.tolist() == answers.image.tolist()


def test_same_seed_same_answers_and_a_random_score(tmp_path):
    config = ClickConfig(per_mission=3, score="random", min_voxels=5, confusion_rate=0.5)
    runs = []
    for name in ("a", "b"):
        store, vmap, _ = collect(tmp_path / name)
        runs.append(answer_segments(vmap, store, INTRINSICS, config, np.random.default_rng(4)))
    np.testing.assert_array_equal(runs[0].voxel_ids, runs[1].voxel_ids)
    np.testing.assert_array_equal(runs[0].answer, runs[1].answer)


def test_each_segment_is_shown_in_the_image_that_sees_most_of_it(tmp_path):
    store, vmap, keys = collect(tmp_path)
    segments = map_segments(vmap)
    of = segments.segment_of(vmap.num_voxels)
    best, seen = best_views(vmap, store, keys, INTRINSICS, of, len(segments))
    counts = np.zeros((len(keys), len(segments)), int)
    for i, key in enumerate(keys):
        view = vmap.render(store.load(key).pose, INTRINSICS)
        s = of[np.unique(view.voxel_ids[view.observed])]
        counts[i] = np.bincount(s[s >= 0], minlength=len(segments))
    np.testing.assert_array_equal(seen, counts.max(0))
    np.testing.assert_array_equal(best[seen > 0], counts.argmax(0)[seen > 0])


def test_a_stored_pose_renders_exactly_the_answered_voxels_as_labels(tmp_path):
    store, vmap, keys = collect(tmp_path)
    answers = answer_segments(
        vmap, store, INTRINSICS, ClickConfig(per_mission=3, min_voxels=5), np.random.default_rng(0)
    )
    human = np.full(vmap.num_voxels, IGNORE_INDEX, np.uint8)
    human[answers.voxel_ids] = answers.voxel_classes()
    config = LabellingConfig(strategy="clicks")
    data, train_keys = training_set(store, {}, vmap, config, INTRINSICS, np.random.default_rng(0))
    assert train_keys == keys  # every image sees an answered segment here
    for key, sample in zip(train_keys, data, strict=True):
        frame = store.load(key)
        view = vmap.render(frame.pose, INTRINSICS)
        ids = view.voxel_ids
        want = np.where(ids >= 0, human[np.maximum(ids, 0)], IGNORE_INDEX)
        np.testing.assert_array_equal(click_labels(view, vmap), want)
        # The human labels of the training sample are exactly those pixels ...
        is_human = sample.source == SOURCE_HUMAN
        np.testing.assert_array_equal(is_human, want != IGNORE_INDEX)
        np.testing.assert_array_equal(sample.labels[is_human], want[is_human])
        # ... and they mostly agree with the ground truth (the answers were right; the map's
        # 1 m surface misses the true edges by a pixel here and there).
        labelled = is_human & (frame.labels != IGNORE_INDEX)
        assert (sample.labels[labelled] == frame.labels[labelled]).mean() > 0.9
        # Pseudo labels go on the in-between images only, as with semi.
        has_pseudo = bool((sample.source == SOURCE_PSEUDO).any())
        assert has_pseudo == (frame.kind == "stream")


def test_human_seconds_by_strategy():
    def seconds(strategy, images, pixels, clicks):
        return human_seconds(LabellingConfig(strategy=strategy), images, pixels, clicks)

    assert seconds("full", 3, 30_000, 0) == 3 * 5400.0
    assert seconds("self", 2, 20_000, 0) == 2 * 5400.0  # the dense warm-up images
    assert seconds("semi", 3, 750, 0) == pytest.approx(750 * 2.4)
    assert seconds("clicks", 4, 90_000, 50) == pytest.approx(50 * 2.4)  # pixels come free
