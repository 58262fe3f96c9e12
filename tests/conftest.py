"""Test-session settings: a fresh cache for built scenes and pre-trained models, shared by
all tests (and the notebooks' kernels, which inherit the environment), and, when the tests
run in parallel (pytest-xdist, ``make test-full``), how they are shared out."""

import os
import tempfile

import pytest

# Under pytest-xdist the controller loads this file first and its workers inherit the
# environment: they take the controller's cache, so a model is pre-trained once per run
# (two processes asking for one model build it once: semial.pretrain locks the entry).
_CACHE = os.environ.get("SEMIAL_TEST_CACHE") or tempfile.mkdtemp(prefix="semial-test-cache-")
os.environ["SEMIAL_TEST_CACHE"] = _CACHE
os.environ["SEMIAL_CACHE"] = _CACHE
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

RAY_TESTS = ("semial/sweep/test_runner.py", "semial/cli/test_sweep.py", "[chaos_sweep.py]")
"""Tests that start Ray instances (test files, or a test id's ending): they run on one
worker, one after another (their checks count the Ray session folders in the system temp
directory, which another test's Ray instance would change)."""


@pytest.fixture(scope="session")
def semial_cache() -> str:
    return _CACHE


def pytest_collection_modifyitems(config, items):
    """For ``--dist loadgroup``: each test file is one group (its module fixtures, often a
    whole campaign, run once), the tests that start Ray together one group."""
    for item in items:
        path = item.path.as_posix()
        ray = path.endswith(RAY_TESTS[:2]) or item.nodeid.endswith(RAY_TESTS[2:])
        item.add_marker(pytest.mark.xdist_group("ray" if ray else path))
