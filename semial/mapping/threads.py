"""Scoped torch thread count for the map's few-millisecond tensor ops."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch

__all__ = ["one_torch_thread", "torch_threads"]


@contextmanager
def torch_threads(threads: int) -> Iterator[None]:
    """Run torch ops on ``threads`` threads, restoring the caller's count afterwards.

    Setting the count is process-wide, so do not run torch on other Python threads meanwhile.
    """
    before = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        yield
    finally:
        torch.set_num_threads(before)


def one_torch_thread():
    """:func:`torch_threads` (1): the map's tensor ops take a few milliseconds each, and
    with torch's thread pool waiting on a second core that is busy elsewhere they ran many
    times slower."""
    return torch_threads(1)
