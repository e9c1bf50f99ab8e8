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


def test_a_round_closes_as_soon_as_every_expected_robot_uploaded() -> None:
    # Prepare
    rounds = _collector(min_count=1)
    good = {"w": np.zeros((2, 2))}

    # Execute: three of four robots, well before the timeout, then the fourth.
    verdicts = [rounds.offer(robot, 1, good, now=float(robot)) for robot in (2, 0, 3)]
    not_yet = rounds.close_if_due(now=3.0)
    rounds.offer(1, 1, good, now=4.0)
    closed = rounds.close_if_due(now=4.0)

    # Assert
    assert verdicts == [Verdict.ACCEPTED] * 3
    assert not_yet is None
    assert closed is not None and closed.reason is CloseReason.QUORUM
    assert closed.contributors == (0, 1, 2, 3) and closed.missing == ()
    assert closed.opened_at == 2.0 and closed.closed_at == 4.0  # robot 2 came first
    assert closed.arrived_at == {2: 2.0, 0: 0.0, 3: 3.0, 1: 4.0}
    assert rounds.current_round == 2 and rounds.arrived_at == {}


def test_after_the_timeout_the_minimum_closes_the_round_and_late_uploads_are_counted() -> None:
    # Prepare: at least two robots after the 10 s timeout.
    rounds = _collector(min_count=2)
    good = {"w": np.ones((2, 2))}
    rounds.offer(1, 1, good, now=100.0)

    # Execute
    early = rounds.close_if_due(now=109.9)
    below_minimum = rounds.close_if_due(now=115.0)
    rounds.offer(3, 1, good, now=116.0)
    closed = rounds.close_if_due(now=116.0)
    late = rounds.offer(0, 1, good, now=117.0)

    # Assert
    assert early is None and below_minimum is None
    assert closed is not None and closed.reason is CloseReason.TIMEOUT
    assert closed.contributors == (1, 3) and closed.missing == (0, 2)
    assert closed.arrived_at == {1: 100.0, 3: 116.0}  # the late robot 0 never arrived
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


def test_would_accept_says_what_offer_would_do_and_changes_nothing() -> None:
    # Prepare: robot 0 has uploaded to round 1.
    rounds = _collector()
    good, bad = {"w": np.zeros((2, 2))}, {"w": np.zeros(3)}
    rounds.offer(0, 1, good, now=0.0)
    before = (dict(rounds.counts), rounds.last_problem, dict(rounds.payloads))

    # Execute
    answers = [
        rounds.would_accept(1, 1, good),
        rounds.would_accept(0, 1, good),  # duplicate
        rounds.would_accept(1, 2, good),  # future round
        rounds.would_accept(7, 1, good),  # unknown robot
        rounds.would_accept(1, 1, bad),  # wrong shape
    ]

    # Assert
    assert answers == [True, False, False, False, False]
    assert (dict(rounds.counts), rounds.last_problem, dict(rounds.payloads)) == before
