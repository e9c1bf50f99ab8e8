"""Redelivery of federated payloads sent as single DDS samples; pure, no ROS.

A federated reader keeps the last ``qos.READER_DEPTH`` samples of a keyless topic, so junk that
arrives faster than a node takes it pushes genuine samples out, and nothing tells their writer
(docs/links-and-security.md). So every genuine payload is kept until its receiver is known to
hold it, and sent again until then:

- **Uploads.** A robot waiting for a round keeps its upload (:class:`PendingUpload`) and sends
  it again every ``federated.resend_period_s`` unless, within that period, a round status said
  the aggregator holds it (the round is open, waiting for others). The aggregator republishes
  its latest status every half period, so a robot whose round is open stays quiet.
- **Downloads.** The aggregator answers a repeated upload (recognised by its digest before it is
  decoded, :class:`HeldUploads`) with its status while the round is open, or with the round's
  download once that round has closed with the robot in it: a robot that lost its download keeps
  asking by sending its upload again, until the download is merged or its patience ends. At most
  one answer per robot and period, so a replayed upload cannot make the aggregator publish
  faster than genuine repeats would.
- Both sides recognise a repeat by its digest, before decoding, and never apply it twice:
  :class:`RecentDigests`. That also makes a flood of replays cheap to refuse.

Repeats are never charged to a budget: the ledgers charge what a round accepted or merged.
"""

from __future__ import annotations

import hashlib
import math
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Final

from fl_swarm_msgs_py.wire import RoundStatus

DIGEST_BYTES: Final = 16


def digest(payload: bytes) -> bytes:
    """A payload's identity for spotting repeats (BLAKE2b, 128 bits)."""
    return hashlib.blake2b(payload, digest_size=DIGEST_BYTES).digest()


@dataclass
class PendingUpload:
    """A robot's upload of one round, kept while the robot waits for that round."""

    topic: str
    payload: bytes
    round: int
    robot_id: int
    sent_at: float
    """When it was last sent [s, any monotonic clock]."""
    held_at: float = -math.inf
    """When a status last said the aggregator holds it (its round open, this robot received)."""
    repeats: int = 0

    def on_status(self, status: RoundStatus, now: float) -> None:
        if (
            status.round == self.round
            and status.state == "collecting"
            and self.robot_id in status.received
        ):
            self.held_at = now

    def due(self, now: float, period_s: float) -> bool:
        """Whether to send it again: a period since it was last sent, and no status within the
        last period said the aggregator holds it."""
        return now - self.sent_at >= period_s and now - self.held_at >= period_s

    def sent_again(self, now: float) -> None:
        self.sent_at = now
        self.repeats += 1


@dataclass
class RecentDigests:
    """The digests of the last ``capacity`` payloads a node took, with what each one was."""

    capacity: int = 16
    _entries: OrderedDict[bytes, tuple[int, int]] = field(default_factory=OrderedDict)

    def remember(self, payload_digest: bytes, robot_id: int, round_: int) -> None:
        self._entries[payload_digest] = (robot_id, round_)
        self._entries.move_to_end(payload_digest)
        while len(self._entries) > self.capacity:
            self._entries.popitem(last=False)

    def get(self, payload_digest: bytes) -> tuple[int, int] | None:
        """(robot, round) of a payload taken before, or None."""
        return self._entries.get(payload_digest)

    def forget_before(self, round_: int) -> None:
        """Forget every payload of a round before ``round_``."""
        for key in [k for k, (_, r) in self._entries.items() if r < round_]:
            del self._entries[key]

    def __len__(self) -> int:
        return len(self._entries)


@dataclass
class HeldUploads:
    """The aggregator's side: which uploads it holds, and when it last answered each robot."""

    capacity: int = 64
    """Uploads remembered (of the open and the last closed rounds; a swarm's robots, twice)."""
    taken: RecentDigests = field(init=False)
    refused: RecentDigests = field(init=False)
    """Uploads refused for the robot's own state (over budget): its repeats would be refused
    again, and journaled as often as the robot repeats them."""
    _answered_at: dict[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        self.taken = RecentDigests(self.capacity)
        self.refused = RecentDigests(self.capacity)

    def accepted(self, payload_digest: bytes, robot_id: int, round_: int) -> None:
        self.taken.remember(payload_digest, robot_id, round_)

    def refused_for_budget(self, payload_digest: bytes, robot_id: int, round_: int) -> None:
        self.refused.remember(payload_digest, robot_id, round_)

    def repeat_of(self, payload_digest: bytes) -> tuple[int, int] | None:
        """(robot, round) if this payload repeats an upload a round accepted."""
        return self.taken.get(payload_digest)

    def refused_repeat_of(self, payload_digest: bytes) -> tuple[int, int] | None:
        """(robot, round) if this payload repeats an upload refused as over budget."""
        return self.refused.get(payload_digest)

    def closed(self, round_: int) -> None:
        """``round_`` closed: only its uploads and the next round's can still be repeated for
        a reason (a lost download); an older one is refused as late, like any replay."""
        self.taken.forget_before(round_)
        self.refused.forget_before(round_)

    def may_answer(self, robot_id: int, now: float, period_s: float) -> bool:
        """At most one answer per robot and period: replays of its upload (anyone can publish
        one) must not make the aggregator publish faster than the robot's own repeats would."""
        if now - self._answered_at.get(robot_id, -math.inf) < period_s:
            return False
        self._answered_at[robot_id] = now
        return True
