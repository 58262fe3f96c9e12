"""Replay buffers on disk: a buffer reads back as written, and a damaged one is named."""

import numpy as np
import pytest

from semial.storage.arrays import DamagedFileError
from semial.storage.buffers import load_buffer, save_buffer
from semial.training import Sample


def samples(n: int) -> list[Sample]:
    """n 4 x 4 images whose pixels all hold their index."""
    return [
        Sample(
            np.full((4, 4, 3), i, np.uint8),
            np.full((4, 4), i % 6, np.uint8),
            np.full((4, 4), 1 + i % 2, np.uint8),
        )
        for i in range(n)
    ]


def test_a_buffer_reads_back_as_written(tmp_path):
    buffer = samples(3)
    save_buffer(tmp_path / "memory.npz", buffer, [0.5, float("nan"), 2.0], seen=7)
    got, seen, scores = load_buffer(tmp_path / "memory.npz")
    assert seen == 7 and scores[0] == 0.5 and np.isnan(scores[1]) and scores[2] == 2.0
    for a, b in zip(got, buffer, strict=True):
        for name in ("rgb", "labels", "source"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    save_buffer(tmp_path / "empty.npz", [], [], seen=0)
    assert load_buffer(tmp_path / "empty.npz") == ([], 0, [])


def test_a_damaged_buffer_is_named(tmp_path):
    save_buffer(tmp_path / "memory.npz", samples(2), [1.0, 2.0], seen=2)
    data = (tmp_path / "memory.npz").read_bytes()
    (tmp_path / "memory.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(DamagedFileError, match="memory.npz is damaged"):
        load_buffer(tmp_path / "memory.npz")
