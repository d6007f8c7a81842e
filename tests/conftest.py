"""One reference cache for the whole test session (issue 23 item 3).

Every test process, and every `phongval` process a test starts with a copy of the environment, finds its Mitsuba
references in one folder made for this session, so that a reference two tests ask for (the same scene, size, spp,
batches and seed) is rendered once, and no test reads or fills the user's own cache (~/.cache/phongval). Tests
whose subject is the cache itself (reuse, interrupted renders, corrupt entries) keep a cache of their own in their
tmp_path. The folder is removed when the session ends."""

import os
import shutil
import tempfile

import pytest

SUITE_CACHE = tempfile.mkdtemp(prefix="phongval-suite-cache-")
os.environ["PHONGVAL_CACHE"] = SUITE_CACHE  # before any test imports phongval.reference or starts a process


@pytest.fixture(scope="session", autouse=True)
def suite_cache():
    """The session's reference cache folder ($PHONGVAL_CACHE); removed at the end of the session."""
    yield SUITE_CACHE
    shutil.rmtree(SUITE_CACHE, ignore_errors=True)
