import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def isolated_cache(tmp_path_factory):
    """Built scenes and pre-trained models go to a fresh cache for the test session."""
    cache = tmp_path_factory.mktemp("semial-cache")
    old = os.environ.get("SEMIAL_CACHE")
    os.environ["SEMIAL_CACHE"] = str(cache)
    yield cache
    if old is None:
        os.environ.pop("SEMIAL_CACHE", None)
    else:
        os.environ["SEMIAL_CACHE"] = old
