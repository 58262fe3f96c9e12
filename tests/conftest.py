"""Test-session settings: a fresh cache for built scenes and pre-trained models, shared by
all tests (and the notebooks' kernels, which inherit the environment)."""

import os
import tempfile

import pytest

_CACHE = tempfile.mkdtemp(prefix="semial-test-cache-")
os.environ["SEMIAL_CACHE"] = _CACHE
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")


@pytest.fixture(scope="session")
def semial_cache() -> str:
    return _CACHE
