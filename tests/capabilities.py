"""What a missing capability means for a test: a skip naming it on a workstation, a failure in CI.

A test that needs something this machine may lack (root for network namespaces, ``nft``/``tc``,
the real ``ros2`` command line) asks :func:`missing` to end it. Outside CI that is a skip whose
reason says what to install; in CI (``.ci/run`` exports :data:`CI_VARIABLE`, and CI services set
``CI=true``) nothing that matters may skip, so the same call fails the test.
"""

from __future__ import annotations

import os
from typing import NoReturn

import pytest

CI_VARIABLE = "FL_SWARM_CI"
"""Set to 1 by .ci/run: every test must run, a missing capability is a failure."""


def in_ci() -> bool:
    """Whether this is a CI run, where a missing capability fails instead of skipping."""
    flag = os.environ.get(CI_VARIABLE, "").strip().lower()
    return flag not in ("", "0", "false") or os.environ.get("CI", "").strip().lower() == "true"


def missing(reason: str) -> NoReturn:
    """End the calling test for lack of what ``reason`` names: skip, or fail in CI."""
    if in_ci():
        pytest.fail(f"{reason} ({CI_VARIABLE} or CI=true is set: this test must run here)")
    pytest.skip(reason)
