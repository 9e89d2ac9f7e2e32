"""Shared test setup.

The LMI designs are cached in the user's cache folder (``synthesis.common.cache_dir``).
The suite uses a folder of its own, new for each session, so that every session solves
each design afresh on this machine's solver path (and never reads a user's cache).
"""

import os

import pytest


@pytest.fixture(scope="session", autouse=True)
def _fresh_design_cache(tmp_path_factory):
    old = os.environ.get("MJFAULT_CACHE_DIR")
    os.environ["MJFAULT_CACHE_DIR"] = str(tmp_path_factory.mktemp("design-cache"))
    yield
    if old is None:
        os.environ.pop("MJFAULT_CACHE_DIR", None)
    else:
        os.environ["MJFAULT_CACHE_DIR"] = old
