"""Uploads across a real rate-limited, lossy link between two network namespaces.

The robot namespace sends 10 ModelUploads (int8, the paper's 0.56 MB) to the aggregator
namespace over 1 Mbit/s with 5 % random frame loss in both directions, through
``fl_swarm_msgs_py.transfer_ros``. Every upload must either arrive intact (decoded with the
expected tensor spec) or be reported failed by the sender before its deadline; none may vanish.
Skips where namespaces cannot be made (not root, no ``ip``/``tc``/``nft``).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import netns

import capabilities

pytestmark = [pytest.mark.slow, pytest.mark.ros]

UPLOADS = 10
DEADLINE_S = 25.0


@pytest.fixture
def lossy_link():
    reason = netns.unavailable_reason()
    if reason is not None:
        capabilities.missing(reason)
    with netns.point_to_point(rate_mbit=1.0, loss_percent=5) as link:
        yield link
    assert not any(ns in netns._run(["ip", "netns", "list"]) for ns in link.namespaces)


def test_every_upload_arrives_intact_or_is_reported_failed_in_time(lossy_link):
    # Execute
    result = netns.measure_uploads(
        lossy_link,
        scheme="chunked",
        count=UPLOADS,
        encoding="int8",
        deadline_s=DEADLINE_S,
        timeout_s=UPLOADS * DEADLINE_S + 30,
    )

    # Assert
    print(result)
    assert not result["timed_out"], result
    assert sum(result["frames_dropped_by_loss"].values()) > 0, "the loss rule dropped nothing"
    assert result["corrupt_received"] == 0
    assert result["unreported_losses"] == 0, result
    assert result["delivered"] + result["reported_failed"] == UPLOADS
    outcomes = result["sender_outcomes"]
    assert outcomes.count("delivered") == result["delivered"]
    for stats in result["sender_stats"]:
        assert stats["elapsed_s"] <= DEADLINE_S + 0.5
    # On this link nothing should need to fail: 0.56 MB takes ~5 s at 1 Mbit/s.
    assert result["delivered"] == UPLOADS, result
    # The wire carried the payloads at least once (the veth counters see the real link).
    assert result["wire_bytes"]["robot"] >= result["payload_bytes_total"]
