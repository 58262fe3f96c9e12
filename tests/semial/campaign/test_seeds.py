"""The random streams of a campaign: seeded as the table of semial/campaign/seeds.py says,
and distinct from each other."""

import numpy as np

from semial.campaign.seeds import (
    CLICK_STREAM,
    MEMORY_STREAM,
    VALIDATION_STREAM,
    WARMUP_STREAM,
    mission_seed,
    seed_stream,
)


def test_a_stream_is_the_generator_of_its_seed_sequence():
    np.testing.assert_array_equal(
        seed_stream(7, 2).random(4), np.random.default_rng([7, 2]).random(4)
    )
    np.testing.assert_array_equal(
        seed_stream(7, 2, CLICK_STREAM).random(4),
        np.random.default_rng([7, 2, CLICK_STREAM]).random(4),
    )
    assert mission_seed(3, 5) == 3005


def test_the_streams_draw_differently():
    streams = [(0,), (1,), (0, CLICK_STREAM), (WARMUP_STREAM,), (VALIDATION_STREAM,)]
    streams += [(MEMORY_STREAM, 0), (MEMORY_STREAM, 1)]
    draws = {tuple(seed_stream(0, *s).integers(0, 2**31, 4)) for s in streams}
    assert len(draws) == len(streams)
    assert len({WARMUP_STREAM, VALIDATION_STREAM, CLICK_STREAM, MEMORY_STREAM}) == 4


def test_evaluation_seeds_are_their_own_and_fixed():
    from semial.campaign.seeds import evaluation_seed, mission_seed

    seeds = {evaluation_seed(s, m, j) for s in range(3) for m in range(6) for j in range(2)}
    assert len(seeds) == 36  # distinct per run seed, mission and index
    assert not seeds & {mission_seed(s, m) for s in range(100) for m in range(10)}
    assert evaluation_seed(0, 5, 1) == evaluation_seed(0, 5, 1)
