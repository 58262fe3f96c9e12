"""Scoped torch thread count for the map's few-millisecond tensor ops."""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager

import torch

__all__ = ["one_torch_thread"]


@contextmanager
def one_torch_thread() -> Iterator[None]:
    """Run torch ops on one thread, restoring the caller's thread count afterwards.

    The map's tensor ops take a few milliseconds each; with torch's thread pool waiting on
    a second core that is busy elsewhere they measured ~10x slower on a 2-core machine.
    Setting the count is process-wide, so do not run torch on other Python threads meanwhile.
    """
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(threads)
