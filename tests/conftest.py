"""Test-wide settings: property and fuzz tests are derandomised in CI.

With ``CI`` set (``.ci/run`` runs with ``CI=true``) hypothesis uses the
``ci`` profile: a fixed seed per test (``derandomize``), no example database,
so every CI run tries exactly the same inputs and a failure reproduces.
Locally the ``dev`` profile explores new inputs each run; any failure it finds
is to be added as a plain regression test (see tests/test_reliability.py).
Select a profile explicitly with ``HYPOTHESIS_PROFILE=ci|dev``.

The caches (:mod:`gbe_filters.files.cache`) point at a fresh temporary directory unless
``GBE_CACHE_DIR`` is set.
"""

from __future__ import annotations

import os
import tempfile

from hypothesis import settings

# The compiled-network and fit caches of a test run live in a directory of their own (never the
# user's ~/.cache), inherited by the commands the tests start as subprocesses.
os.environ.setdefault("GBE_CACHE_DIR", tempfile.mkdtemp(prefix="gbe-test-cache-"))

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))
