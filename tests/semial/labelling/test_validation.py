"""Tests of semial.labelling.validation and of the held-out validation setting in a
campaign: what is held out, that it is never trained on, and that every report counts it."""

import numpy as np
import pytest

import semial.campaign.campaign as campaign_module
from semial.analysis.report import _labels_table
from semial.campaign import campaign_preset, run_campaign, with_overrides
from semial.campaign.campaign import held_out_keys
from semial.labelling.validation import hold_out, split_held_out, validation_cost
from semial.metrics import IGNORE_INDEX
from semial.storage.frames import FrameStore
from semial.training import LabelledSet, Sample


def test_hold_out_takes_the_share_at_least_one_never_all():
    keys = [f"mission_00/{i:04d}" for i in range(10)]
    rng = np.random.default_rng(0)
    held = hold_out(keys, 0.2, rng)
    assert len(held) == 2 and set(held) <= set(keys)
    assert held == sorted(held, key=keys.index)  # in the order of the keys
    assert hold_out(keys, 0.2, np.random.default_rng(0)) == held  # same seed, same keys
    assert len(hold_out(keys[:3], 0.2, rng)) == 1  # at least one of two or more
    assert len(hold_out(keys[:2], 0.9, rng)) == 1  # never all
    assert hold_out(keys[:1], 0.5, rng) == [] and hold_out([], 0.5, rng) == []


def _sample(value: int, labelled: int) -> Sample:
    labels = np.full((4, 4), IGNORE_INDEX, np.uint8)
    labels.flat[:labelled] = 1
    return Sample.from_labels(np.full((4, 4, 3), value, np.uint8), labels)


def test_split_held_out_and_the_cost_of_a_validation_set():
    data = LabelledSet([_sample(i, 3 + i) for i in range(8)])
    train, held = split_held_out(data, 0.25, np.random.default_rng(1))
    assert len(train) == 6 and len(held) == 2
    values = sorted(int(s.rgb[0, 0, 0]) for s in [*train, *held])
    assert values == list(range(8))  # a split: every image once
    cost = validation_cost(held, paid=True)
    assert cost.images == 2 and cost.paid
    assert cost.pixels == sum(3 + int(s.rgb[0, 0, 0]) for s in held)
    assert validation_cost(None, paid=False).to_dict() == {"images": 0, "pixels": 0, "paid": False}


def test_the_labels_table_adds_dense_validation_and_splits_held_out():
    def group(validation, images, pixels, v_images, v_pixels, seconds=10.0, v_seconds=5.0):
        return {
            "human_seconds": np.array([seconds]),
            "validation_seconds": np.array([v_seconds]),
            "miou": np.array([0.5]),
            "human_images": np.array([images]),
            "human_pixels": np.array([pixels]),
            "validation_images": np.array([v_images]),
            "validation_pixels": np.array([v_pixels]),
            "validation": validation,
        }

    agg = {
        "frontier / full": group("dense", 100, 4_000_000, 49, 1_960_000),
        "frontier / semi": group("held_out", 100, 25_000, 20, 5_000),
        "old / run": group("dense", 10, 1000, np.nan, np.nan),
    }
    rows = {line.split(" | ")[0][2:]: line.split(" | ")[1:] for line in _labels_table(agg)[9:]}
    # dense: the human's labels train, the dense views are added to them
    assert rows["frontier / full"][:8] == ["dense", "100", "4000000", "49", "1960000", "149",
                                           "5960000", "15 |"]  # fmt: skip
    # held_out: part of the human's labels, shown apart; the total is the human's
    assert rows["frontier / semi"][:8] == ["held_out", "80", "20000", "20", "5000", "100",
                                           "25000", "10 |"]  # fmt: skip
    assert rows["old / run"][3:5] == ["-", "-"]


def captured_run(folder, overrides: dict):
    """A smoke campaign of ``overrides`` run into ``folder / "run"`` with every training's
    (training set, validation set) captured: the run folder, its config, its result and
    the captured sets in the order they trained."""
    seen = []
    real_train = campaign_module.train

    def capture(model, train_set, val_set, *args, **kwargs):
        seen.append((train_set, val_set))
        return real_train(model, train_set, val_set, *args, **kwargs)

    config = with_overrides(campaign_preset("smoke"), overrides)
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(campaign_module, "train", capture)
        result = run_campaign(config, folder / "run", progress=False, tensorboard=False)
    return folder / "run", config, result, seen


@pytest.fixture(scope="module")
def held_out_run(tmp_path_factory):
    """One mission of semi labels with held-out validation."""
    overrides = {"labelling": {"strategy": "semi"}, "missions": 1, "validation": "held_out"}
    return captured_run(tmp_path_factory.mktemp("held"), {**overrides, "validation_share": 0.4})


def test_held_out_images_validate_and_are_never_trained_on(held_out_run):
    out, config, result, seen = held_out_run
    store = FrameStore(out / "frames")
    held = held_out_keys(store, config, 0)
    waypoints = store.keys(mission=0, kind="waypoint")
    assert len(held) == min(len(waypoints) - 1, max(1, round(0.4 * len(waypoints))))
    ((train_set, val_set),) = seen
    held_rgb = [store.load(key).rgb for key in held]
    # the validation set is the held-out images, with the human's sparse labels
    assert len(val_set) == len(held)
    for sample, rgb in zip(val_set, held_rgb, strict=True):
        assert np.array_equal(sample.rgb, rgb)
        assert 0 < (sample.labels != IGNORE_INDEX).sum() < sample.labels.size
    # and none of them is in the training set, as a human or a pseudo-labelled image
    for sample in train_set:
        assert not any(np.array_equal(sample.rgb, rgb) for rgb in held_rgb)
    row = result.rows[0]
    assert row["validation_images"] == len(held)
    assert row["validation_pixels"] == sum(int((s.labels != IGNORE_INDEX).sum()) for s in val_set)
    # the human labelled them: they are in the campaign's human figures
    assert row["human_images"] == len(waypoints)
    assert row["human_pixels"] >= row["validation_pixels"] > 0
    # semi's held-out labels cost what its sparse pixels cost, and are in human_seconds
    cost = config.labelling.cost
    assert row["validation_seconds"] == pytest.approx(row["validation_pixels"] * cost.pixel_s)
    assert row["human_seconds"] == pytest.approx(row["human_pixels"] * cost.pixel_s, abs=0.1)


@pytest.fixture(scope="module")
def self_run(tmp_path_factory):
    """One mission of ``self`` with held-out validation, its warm-up images kept in every
    re-training and dense pseudo labels."""
    labelling = {"strategy": "self", "self_keep_warmup": True, "self_pseudo": "dense"}
    overrides = {"labelling": labelling, "missions": 1, "validation": "held_out"}
    return captured_run(tmp_path_factory.mktemp("self"), overrides)


def test_self_holds_out_warm_up_images_and_keeps_the_others_in_training(self_run):
    from semial.campaign.campaign import warmup_sets
    from semial.campaign.world import World

    out, config, result, seen = self_run
    (warm_train, warm_val), (train_set, val_set) = seen  # the warm-up, then mission 0
    rebuilt_train, rebuilt_val = warmup_sets(config, World(config))
    assert len(warm_train) == len(rebuilt_train) == 1 and len(rebuilt_val) == 1  # 2 images
    # the warm-up and every re-training validate on the held-out warm-up image
    for val in (warm_val, val_set):
        assert len(val) == 1 and np.array_equal(val[0].rgb, rebuilt_val[0].rgb)
    # the kept warm-up image trains again in mission 0, the held-out one never
    assert any(np.array_equal(s.rgb, rebuilt_train[0].rgb) for s in train_set)
    assert not any(np.array_equal(s.rgb, rebuilt_val[0].rgb) for s in train_set)
    row = result.rows[0]
    assert row["train_images"] == len(train_set) and row["validation_images"] == 1
    assert row["human_images"] == 2  # the warm-up set, held-out image included


def test_dense_pseudo_labels_label_every_observed_pixel(self_run):
    from semial.training import SOURCE_PSEUDO

    out, config, result, seen = self_run
    (_, _), (train_set, _) = seen
    store = FrameStore(out / "frames")
    # the map of mission 0 before its re-fusion is gone; the counts still show density:
    # pseudo labels cover most of each image, far above semi's 0.625 %
    pseudo = [s for s in train_set if (s.source == SOURCE_PSEUDO).any()]
    assert len(pseudo) == len(store.keys(mission=0))
    shares = [float((s.source == SOURCE_PSEUDO).mean()) for s in pseudo]
    assert min(shares) > 0.1 and np.mean(shares) > 0.5
    assert result.rows[0]["pseudo_pixels"] == sum(
        int((s.source == SOURCE_PSEUDO).sum()) for s in pseudo
    )
