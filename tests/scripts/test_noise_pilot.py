"""Tests of scripts/noise_pilot.py: a full trial's training set rebuilt from its committed
waypoints is the campaign's, held-out images included; the pilot's pooled spreads."""

import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("noise_pilot", ROOT / "scripts" / "noise_pilot.py")
pilot = importlib.util.module_from_spec(spec)
spec.loader.exec_module(pilot)


def test_the_summary_pools_seeds_and_draws_apart():
    rows = [
        dict(trial="a", mission=5, train_seed=11, draw=0, miou=0.60),
        dict(trial="a", mission=5, train_seed=12, draw=0, miou=0.64),
        dict(trial="b", mission=5, train_seed=11, draw=0, miou=0.70),
        dict(trial="b", mission=5, train_seed=12, draw=0, miou=0.70),
        dict(trial="a", mission=5, train_seed=11, draw=1, miou=0.62),
    ]
    out = pilot.summary(rows)
    # seeds: a spreads 0.04 / sqrt(2), b 0 -> pooled sqrt((0.0008 + 0) / 2) = 0.02
    assert out["retraining_noise"] == pytest.approx(0.02) and out["retraining_cells"] == 2
    # draws at seed 11: trial a has 0.60 (draw 0) and 0.62 (draw 1)
    assert out["validation_draw_noise"] == pytest.approx(0.02 / math.sqrt(2))
    assert math.isnan(pilot.summary(rows[:4])["validation_draw_noise"])


@pytest.mark.slow
def test_a_rebuilt_training_set_is_the_campaigns_held_out_images_apart(tmp_path):
    from semial.campaign import campaign_preset, run_campaign, with_overrides
    from semial.campaign.campaign import held_out_keys
    from semial.campaign.world import World
    from semial.storage.frames import FrameStore

    config = with_overrides(
        campaign_preset("smoke"), {"labelling": {"strategy": "full"}, "validation": "held_out"}
    )
    run = tmp_path / "run"
    rows = run_campaign(config, run, progress=False, tensorboard=False).rows
    train_set, held = pilot.rebuild_training_set(run, config, World(config), 1)
    store = FrameStore(run / "frames")
    out = [k for m in range(2) for k in held_out_keys(store, config, m)]
    kept = [k for k in store.keys(kind="waypoint") if k not in out]
    assert len(train_set) + len(held) == rows[-1]["human_images"]
    assert len(held) == rows[-1]["validation_images"] == len(out)
    for keys, rebuilt in ((out, held), (kept, train_set)):
        for key, sample in zip(keys, rebuilt, strict=True):
            frame = store.load(key)
            assert np.array_equal(sample.rgb, frame.rgb)
            assert np.array_equal(sample.labels, frame.labels)
