from __future__ import annotations

import numpy as np

from fl_swarm_aggregator.rounds import CloseReason, RoundCollector, Verdict, tensor_problems

REF = {"w": (2, 2)}


def _collector(min_count: int = 3) -> RoundCollector[dict[str, np.ndarray]]:
    return RoundCollector(
        expected=(0, 1, 2, 3),
        min_count=min_count,
        timeout_s=10.0,
        check=lambda payload: tensor_problems(payload, REF),
    )


def test_quorum_closes_the_round_and_reports_contributors() -> None:
    # Prepare
    rounds = _collector(min_count=3)
    good = {"w": np.zeros((2, 2))}

    # Execute
    verdicts = [rounds.offer(robot, 1, good, now=float(robot)) for robot in (2, 0)]
    not_yet = rounds.close_if_due(now=2.0)
    rounds.offer(3, 1, good, now=3.0)
    closed = rounds.close_if_due(now=3.0)

    # Assert
    assert verdicts == [Verdict.ACCEPTED, Verdict.ACCEPTED]
    assert not_yet is None
    assert closed is not None and closed.reason is CloseReason.QUORUM
    assert closed.contributors == (0, 2, 3) and closed.missing == (1,)
    assert rounds.current_round == 2


def test_timeout_closes_with_whatever_arrived_and_late_uploads_are_counted() -> None:
    # Prepare
    rounds = _collector(min_count=4)
    good = {"w": np.ones((2, 2))}
    rounds.offer(1, 1, good, now=100.0)

    # Execute
    early = rounds.close_if_due(now=109.9)
    closed = rounds.close_if_due(now=110.0)
    late = rounds.offer(0, 1, good, now=111.0)

    # Assert
    assert early is None
    assert closed is not None and closed.reason is CloseReason.TIMEOUT
    assert closed.contributors == (1,)
    assert late is Verdict.LATE and rounds.counts["late"] == 1
    assert rounds.close_if_due(now=1000.0) is None  # an empty round never times out


def test_bad_uploads_are_rejected_and_counted() -> None:
    # Prepare
    rounds = _collector()
    good = {"w": np.zeros((2, 2))}

    # Execute
    verdicts = [
        rounds.offer(9, 1, good, 0.0),
        rounds.offer(0, 2, good, 0.0),
        rounds.offer(0, 1, {"w": np.zeros((3, 2))}, 0.0),
        rounds.offer(0, 1, {"v": np.zeros((2, 2))}, 0.0),
        rounds.offer(0, 1, good, 0.0),
        rounds.offer(0, 1, good, 0.0),
    ]

    # Assert
    assert verdicts == [
        Verdict.UNKNOWN_ROBOT,
        Verdict.FUTURE_ROUND,
        Verdict.BAD_TENSORS,
        Verdict.BAD_TENSORS,
        Verdict.ACCEPTED,
        Verdict.DUPLICATE,
    ]
    assert rounds.rejected() == {
        "unknown_robot": 1,
        "future_round": 1,
        "bad_tensors": 2,
        "duplicate": 1,
    }
    assert rounds.status().received == (0,)
