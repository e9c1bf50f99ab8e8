"""The redelivery rules: when a robot sends its upload again, what the aggregator answers."""

from __future__ import annotations

from fl_swarm_msgs_py.redelivery import HeldUploads, PendingUpload, RecentDigests, digest
from fl_swarm_msgs_py.wire import RoundStatus

PERIOD = 1.0


def status(round_: int, state: str, received: tuple[int, ...]) -> RoundStatus:
    return RoundStatus(round=round_, state=state, expected=(0, 1), received=received)


def pending(sent_at: float = 0.0) -> PendingUpload:
    return PendingUpload("/fl_swarm/model_upload", b"upload", 3, robot_id=1, sent_at=sent_at)


def test_an_upload_nobody_confirmed_is_sent_again_once_per_period():
    upload = pending()
    assert not upload.due(0.99, PERIOD)
    assert upload.due(1.0, PERIOD)
    upload.sent_again(1.0)
    assert (upload.repeats, upload.sent_at) == (1, 1.0)
    assert not upload.due(1.5, PERIOD)
    assert upload.due(2.0, PERIOD)


def test_a_status_saying_the_aggregator_holds_it_keeps_the_robot_quiet_for_a_period():
    upload = pending()
    upload.on_status(status(3, "collecting", (0, 1)), now=0.6)
    assert not upload.due(1.5, PERIOD)  # the round is open with this upload: wait
    assert upload.due(1.6, PERIOD)  # a period without that word: ask again


def test_only_a_status_of_its_own_open_round_naming_it_counts():
    for other in (
        status(3, "collecting", (0,)),  # the aggregator does not hold this robot's upload
        status(2, "collecting", (0, 1)),  # an older round (a replay)
        status(4, "collecting", (0, 1)),  # a later round
        status(3, "aggregated", (0, 1)),  # closed: the download is what it waits for now
    ):
        upload = pending()
        upload.on_status(other, now=0.6)
        assert upload.due(1.0, PERIOD), other


def test_recent_digests_forget_the_oldest_beyond_their_capacity():
    recent = RecentDigests(capacity=2)
    for i in range(3):
        recent.remember(digest(bytes([i])), robot_id=i, round_=i)
    assert recent.get(digest(b"\x00")) is None
    assert recent.get(digest(b"\x02")) == (2, 2)
    assert len(recent) == 2
    assert digest(b"a") != digest(b"b") and len(digest(b"a")) == 16


def test_the_aggregator_answers_each_robot_at_most_once_per_period():
    held = HeldUploads()
    held.accepted(digest(b"up0"), robot_id=0, round_=5)
    assert held.repeat_of(digest(b"up0")) == (0, 5)
    assert held.repeat_of(digest(b"other")) is None
    assert held.may_answer(0, now=10.0, period_s=0.5)
    # A flood of replays of robot 0's upload: no answer until the period has passed.
    assert not any(held.may_answer(0, now=10.0 + i / 1000, period_s=0.5) for i in range(499))
    assert held.may_answer(1, now=10.1, period_s=0.5)  # another robot is answered on its own
    assert held.may_answer(0, now=10.5, period_s=0.5)


def test_once_a_round_closes_only_its_uploads_and_later_ones_are_repeats():
    held = HeldUploads()
    for round_ in (4, 5, 6):
        held.accepted(digest(bytes([round_])), robot_id=0, round_=round_)
    held.closed(5)
    assert held.repeat_of(digest(b"\x04")) is None  # refused as late instead
    assert held.repeat_of(digest(b"\x05")) == (0, 5)
    assert held.repeat_of(digest(b"\x06")) == (0, 6)
