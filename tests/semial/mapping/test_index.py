import numpy as np
import pytest

from semial.mapping.index import VoxelIndex


def test_ids_follow_first_appearance_and_match_a_dict():
    rng = np.random.default_rng(0)
    index = VoxelIndex(capacity=16)  # grows through several doublings
    reference: dict[int, int] = {}
    for _ in range(6):
        keys = rng.integers(0, 5000, 3000)  # many repeats, within and across batches
        ids, new = index.insert_or_find(keys)
        before = len(reference)
        for key in keys.tolist():
            reference.setdefault(key, len(reference))
        assert new == len(reference) - before
        np.testing.assert_array_equal(ids, [reference[k] for k in keys.tolist()])
    assert index.size == len(reference)
    stored = np.array(list(reference))
    np.testing.assert_array_equal(index.keys[: index.size], stored)
    np.testing.assert_array_equal(index.find(stored), np.arange(len(stored)))
    assert 2 * index.size <= len(index.table)  # load factor at most 1/2


def test_find_absent_keys_and_empty_batches():
    index = VoxelIndex.from_keys(np.array([7, 3, 10**12], np.int64))
    np.testing.assert_array_equal(index.find([3, 4, 10**12, 7]), [1, -1, 2, 0])
    assert index.find(np.zeros(0, np.int64)).shape == (0,)
    ids, new = index.insert_or_find(np.zeros(0, np.int64))
    assert ids.shape == (0,) and new == 0 and index.size == 3


def test_bad_keys_are_refused():
    with pytest.raises(ValueError, match="distinct"):
        VoxelIndex.from_keys(np.array([1, 2, 1]))
    with pytest.raises(ValueError, match=">= 0"):
        VoxelIndex().insert_or_find(np.array([5, -1]))
