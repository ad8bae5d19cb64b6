"""Test-wide settings: property and fuzz tests are derandomised in CI.

With ``CI`` set (``.ci/run`` runs with ``CI=true``) hypothesis uses the
``ci`` profile: a fixed seed per test (``derandomize``), no example database,
so every CI run tries exactly the same inputs and a failure reproduces.
Locally the ``dev`` profile explores new inputs each run; any failure it finds
is to be added as a plain regression test (see tests/test_reliability.py).
Select a profile explicitly with ``HYPOTHESIS_PROFILE=ci|dev``.
"""

from __future__ import annotations

import os

from hypothesis import settings

settings.register_profile("ci", derandomize=True, database=None, print_blob=True)
settings.register_profile("dev", print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev"))
