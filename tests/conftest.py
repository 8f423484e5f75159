"""Shared fixtures and hypothesis settings for the respgrid tests."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import HealthCheck, settings

# The kernels under test are the compiled ones: no call goes to their numpy twin unless a
# test asks (tests/fusion/test_numpy_path.py); subprocesses inherit it. Set the variable to
# "always" to run the suite through the numpy twin instead.
os.environ.setdefault("RESPGRID_NUMPY_KERNELS", "never")

settings.register_profile(
    "ci", max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.register_profile(
    "dev", max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow]
)
settings.load_profile("ci" if os.environ.get("CI") else "dev")

REPO = Path(__file__).resolve().parents[1]
# ../shared beside the checkout; RESPGRID_SHARED points elsewhere (a worktree's checkout)
SHARED = Path(os.environ.get("RESPGRID_SHARED", REPO.parent / "shared"))


@pytest.fixture
def shared_dir() -> Path:
    """The ``shared/`` folder beside the checkout; tests that need it skip without it."""
    if not SHARED.is_dir():
        pytest.skip("../shared is not beside this checkout")
    return SHARED
