"""A missing capability skips a test on a workstation and fails it in CI."""

from __future__ import annotations

import pytest

import capabilities


@pytest.mark.parametrize(
    ("environment", "outcome"),
    [
        ({}, pytest.skip.Exception),
        ({"FL_SWARM_CI": "0"}, pytest.skip.Exception),
        ({"FL_SWARM_CI": "1"}, pytest.fail.Exception),
        ({"CI": "true"}, pytest.fail.Exception),
    ],
    ids=["workstation", "ci-variable-off", "ci-run", "ci-service"],
)
def test_missing_skips_outside_ci_and_fails_in_it(monkeypatch, environment, outcome):
    # Prepare
    monkeypatch.delenv("FL_SWARM_CI", raising=False)
    monkeypatch.delenv("CI", raising=False)
    for name, value in environment.items():
        monkeypatch.setenv(name, value)

    # Execute / Assert: the reason travels either way.
    with pytest.raises(outcome, match="'nft' is not installed"):
        capabilities.missing("'nft' is not installed")
