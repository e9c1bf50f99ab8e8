"""The chunked transfer without ROS: a simulated lossy, rate-limited link in both directions."""

from __future__ import annotations

import heapq
import random
import zlib
from dataclasses import dataclass, field

import pytest

from fl_swarm_msgs_py import transfer
from fl_swarm_msgs_py.transfer import (
    Ack,
    Chunk,
    FrameError,
    Outcome,
    Receiver,
    Sender,
    decode_ack,
    decode_chunk,
    encode_ack,
    encode_chunk,
    split,
)


@dataclass(order=True)
class _Event:
    time: float
    seq: int
    to_receiver: bool = field(compare=False)
    frame: bytes = field(compare=False)


class LossyLink:
    """Two directions, each a FIFO at ``rate_bps`` with ``delay_s`` and random frame loss.

    Optionally like the tbf-shaped veth of ``tests/netns.py``: each frame costs
    ``overhead_bytes`` more on the wire (RTPS, UDP, IP, Ethernet headers), a frame that finds
    more than ``queue_bytes`` queued is tail-dropped, and each arrival is late by up to
    ``jitter_s`` (a loaded host's scheduling), never overtaking an earlier frame.
    """

    def __init__(
        self,
        *,
        rate_bps: float,
        delay_s: float,
        loss: float,
        seed: int,
        queue_bytes: float = float("inf"),
        overhead_bytes: int = 0,
        jitter_s: float = 0.0,
    ) -> None:
        self.rate_bps, self.delay_s, self.loss = rate_bps, delay_s, loss
        self.queue_bytes, self.overhead_bytes, self.jitter_s = queue_bytes, overhead_bytes, jitter_s
        self.rng = random.Random(seed)
        self.events: list[_Event] = []
        self.busy_until = {True: 0.0, False: 0.0}
        self.last_arrival = {True: 0.0, False: 0.0}
        self.seq = 0
        self.wire_bytes = 0
        self.dropped = 0
        self.tail_dropped = 0

    def send(self, frame: bytes, now: float, *, to_receiver: bool) -> None:
        size = len(frame) + self.overhead_bytes
        queued = max(0.0, self.busy_until[to_receiver] - now) * self.rate_bps / 8
        if queued + size > self.queue_bytes:
            self.tail_dropped += 1
            return
        start = max(now, self.busy_until[to_receiver])
        self.busy_until[to_receiver] = start + size * 8 / self.rate_bps
        self.wire_bytes += size
        if self.rng.random() < self.loss:
            self.dropped += 1
            return
        self.seq += 1
        arrival = self.busy_until[to_receiver] + self.delay_s + self.rng.random() * self.jitter_s
        arrival = max(arrival, self.last_arrival[to_receiver])
        self.last_arrival[to_receiver] = arrival
        heapq.heappush(self.events, _Event(arrival, self.seq, to_receiver, frame))

    def due(self, now: float) -> list[_Event]:
        out = []
        while self.events and self.events[0].time <= now:
            out.append(heapq.heappop(self.events))
        return out


def run(
    sender: Sender,
    receiver: Receiver,
    link: LossyLink,
    payloads: list[bytes],
    *,
    deadline_s: float,
    step_s: float = 0.005,
    horizon_s: float = 600.0,
    max_in_flight: list[int] | None = None,
) -> tuple[dict[int, transfer.TransferResult], dict[int, bytes], float]:
    """Send ``payloads`` one after another; results by transfer id, deliveries, end time."""
    now = 0.0
    queue = list(payloads)
    results: dict[int, transfer.TransferResult] = {}
    delivered: dict[int, bytes] = {}
    while now < horizon_s:
        if sender.active == 0:
            if not queue:
                break
            sender.start(queue.pop(0), now, deadline_s)
        for event in link.due(now):
            if event.to_receiver:
                for ack in receiver.on_chunk(event.frame, now):
                    link.send(ack, now, to_receiver=False)
            else:
                sender.on_ack(event.frame, now)
        for ack in receiver.poll(now):
            link.send(ack, now, to_receiver=False)
        for frame in sender.poll(now):
            link.send(frame, now, to_receiver=True)
        if max_in_flight is not None:
            max_in_flight.append(sender.in_flight())
        for result in sender.pop_results():
            results[result.transfer_id] = result
        for tid, payload in receiver.pop_completed():
            assert tid not in delivered, "a payload was delivered twice"
            delivered[tid] = payload
        now += step_s
    return results, delivered, now


def _payloads(count: int, size: int, seed: int = 0) -> list[bytes]:
    rng = random.Random(seed)
    return [rng.randbytes(size) for _ in range(count)]


def test_a_payload_crosses_a_clean_link_once_per_chunk():
    # Prepare
    sender, receiver = Sender(rng=random.Random(1)), Receiver()
    link = LossyLink(rate_bps=8e6, delay_s=0.002, loss=0.0, seed=0)
    payload = _payloads(1, 100_000)[0]

    # Execute
    results, delivered, _ = run(sender, receiver, link, [payload], deadline_s=10)

    # Assert
    (result,) = results.values()
    assert result.outcome is Outcome.DELIVERED and result.reason == "acknowledged"
    assert result.chunks == -(-100_000 // transfer.DEFAULT_CHUNK_BYTES)
    assert result.chunks_sent == result.chunks
    assert delivered == {result.transfer_id: payload}


@pytest.mark.parametrize("loss", [0.05, 0.3])
def test_every_upload_arrives_intact_and_once_through_loss_both_ways(loss):
    # Prepare
    sender, receiver = Sender(rng=random.Random(2)), Receiver()
    link = LossyLink(rate_bps=1e6, delay_s=0.01, loss=loss, seed=3)
    payloads = _payloads(10, 60_000, seed=4)

    # Execute
    results, delivered, _ = run(sender, receiver, link, payloads, deadline_s=60)

    # Assert
    assert link.dropped > 0
    assert [r.outcome for r in results.values()] == [Outcome.DELIVERED] * 10
    assert sorted(delivered.values()) == sorted(payloads)
    for tid, result in results.items():
        assert delivered[tid] in payloads and result.chunks_sent > 0
    assert sum(r.chunks_sent for r in results.values()) > sum(r.chunks for r in results.values())


def test_a_dead_link_fails_the_transfer_at_its_deadline_and_the_receiver_forgets_it():
    # Prepare: the first window of chunks gets through, then the link dies.
    sender = Sender(rng=random.Random(5))
    receiver = Receiver(idle_timeout_s=2.0)
    payload = _payloads(1, 50_000)[0]
    tid = sender.start(payload, 0.0, deadline_s=3.0)
    first = sender.poll(0.0)
    for frame in first:
        receiver.on_chunk(frame, 0.01)

    # Execute
    now, results = 0.0, []
    while not results:
        now += 0.01
        sender.poll(now)  # everything it sends is lost
        results = sender.pop_results()
    receiver.poll(2.5)

    # Assert
    assert results[0].transfer_id == tid and results[0].outcome is Outcome.FAILED
    assert results[0].reason == "deadline" and 3.0 <= now < 3.02
    assert sender.active == 0 and sender.poll(now + 1) == []
    (expired,) = receiver.pop_expired()
    assert (expired.transfer_id, expired.received, expired.count) == (tid, len(first), 44)
    assert receiver.pop_completed() == []


def test_a_lost_final_ack_is_answered_again_and_nothing_is_delivered_twice():
    # Prepare
    sender, receiver = Sender(rng=random.Random(6)), Receiver()
    payload = b"x" * 3000
    tid = sender.start(payload, 0.0, deadline_s=10)
    frames = sender.poll(0.0)
    acks = [a for f in frames for a in receiver.on_chunk(f, 0.01)]
    assert decode_ack(acks[-1]).complete  # ... and it is lost

    # Execute: the sender times out and probes with its oldest chunk; the receiver re-acks as
    # complete.
    retransmitted = sender.poll(1.0)
    again = [a for f in retransmitted for a in receiver.on_chunk(f, 1.01)]
    sender.on_ack(again[0], 1.02)

    # Assert
    assert [decode_chunk(f).index for f in retransmitted] == [0]
    assert decode_chunk(retransmitted[0]).transfer_id == tid
    assert receiver.pop_completed() == [(tid, payload)]
    (result,) = sender.pop_results()
    assert result.outcome is Outcome.DELIVERED and result.chunks_sent == len(frames) + 1


def test_the_window_caps_chunks_in_flight():
    # Prepare
    sender, receiver = Sender(window=8, rng=random.Random(7)), Receiver()
    link = LossyLink(rate_bps=1e6, delay_s=0.05, loss=0.1, seed=8)
    in_flight: list[int] = []

    # Execute
    results, delivered, _ = run(
        sender, receiver, link, _payloads(2, 30_000), deadline_s=60, max_in_flight=in_flight
    )

    # Assert
    assert max(in_flight) == 8
    assert len(delivered) == 2 and all(r.outcome is Outcome.DELIVERED for r in results.values())


def test_frames_round_trip_and_every_corruption_is_refused():
    # Prepare
    chunk = Chunk(9, 1, 3, 4, 10, zlib.crc32(b"0123456789"), b"4567")
    frame = encode_chunk(chunk)
    ack = Ack(9, 3, False, b"\x05")

    # Execute / Assert
    assert decode_chunk(frame) == chunk
    assert decode_ack(encode_ack(ack)) == ack
    assert decode_ack(encode_ack(Ack(9, 3, True, b""))).complete
    for position in range(len(frame)):
        flipped = bytearray(frame)
        flipped[position] ^= 0x10
        with pytest.raises(FrameError):
            decode_chunk(bytes(flipped))
    with pytest.raises(FrameError, match="shorter"):
        decode_chunk(frame[:10])
    with pytest.raises(FrameError, match="carries"):
        decode_chunk(encode_chunk(Chunk(9, 1, 3, 4, 10, 0, b"45")))
    with pytest.raises(FrameError, match="inconsistent"):
        decode_chunk(encode_chunk(Chunk(9, 1, 5, 4, 10, 0, b"4567")))
    with pytest.raises(FrameError, match="inconsistent"):
        decode_chunk(frame, max_bytes=9)
    with pytest.raises(FrameError, match="magic"):
        decode_ack(frame)
    with pytest.raises(FrameError, match="bitmap"):
        decode_ack(encode_ack(Ack(9, 30, False, b"\x05")))


def test_split_covers_the_payload_and_an_empty_one_is_one_chunk():
    # Prepare
    payload = bytes(range(256)) * 10

    # Execute
    chunks = [decode_chunk(f) for f in split(payload, 1, chunk_size=1000)]
    empty = [decode_chunk(f) for f in split(b"", 2)]

    # Assert
    assert [len(c.data) for c in chunks] == [1000, 1000, 560]
    assert b"".join(c.data for c in chunks) == payload
    assert len(empty) == 1 and empty[0].data == b"" and empty[0].count == 1
    receiver = Receiver()
    receiver.on_chunk(split(b"", 2)[0], 0.0)
    assert receiver.pop_completed() == [(2, b"")]


def test_receiver_refuses_inconsistent_chunks_and_ignores_foreign_acks():
    # Prepare
    receiver = Receiver()
    first = split(b"a" * 3000, 11, chunk_size=1000)
    liar = split(b"b" * 5000, 11, chunk_size=1000)
    sender = Sender(rng=random.Random(12))
    tid = sender.start(b"c" * 2000, 0.0, 5.0)
    sender.poll(0.0)

    # Execute
    receiver.on_chunk(first[0], 0.0)
    receiver.on_chunk(liar[1], 0.0)
    receiver.on_chunk(b"garbage", 0.0)
    sender.on_ack(encode_ack(Ack(tid + 1, 2, True, b"")), 0.1)
    sender.on_ack(encode_ack(Ack(tid, 3, True, b"")), 0.1)
    sender.on_ack(b"FLAK-garbage-garbage-garbage", 0.1)

    # Assert
    assert receiver.rejected == {"inconsistent": 1, "malformed": 1}
    assert sender.active == 1 and sender.pop_results() == []
    assert sender.rejected_frames == 1


def test_interleaved_transfers_from_two_senders_reassemble_separately():
    # Prepare
    a, b = Sender(rng=random.Random(13)), Sender(rng=random.Random(14))
    receiver = Receiver()
    pa, pb = _payloads(2, 20_000, seed=15)
    ta, tb = a.start(pa, 0.0, 5.0), b.start(pb, 0.0, 5.0)

    # Execute
    now = 0.0
    while a.active or b.active:
        now += 0.01
        for fa, fb in zip(a.poll(now), b.poll(now), strict=False):
            for frame in (fa, fb):
                for ack in receiver.on_chunk(frame, now):
                    a.on_ack(ack, now)
                    b.on_ack(ack, now)
        for ack in receiver.poll(now):
            a.on_ack(ack, now)
            b.on_ack(ack, now)
        assert now < 5

    # Assert
    assert dict(receiver.pop_completed()) == {ta: pa, tb: pb}


def test_bad_configuration_is_refused():
    with pytest.raises(ValueError, match="positive"):
        Sender(window=0)
    with pytest.raises(ValueError, match="rto"):
        Sender(min_rto_s=1.0, initial_rto_s=0.5)
    with pytest.raises(ValueError, match="deadline"):
        Sender().start(b"x", 0.0, 0.0)


# A model of the benchmark link (tests/netns.py): 1 Mbit/s tbf with a 300 ms queue, ~130 B of
# headers per frame, a loaded host's timers.
RADIO = {"rate_bps": 1e6, "delay_s": 0.001, "overhead_bytes": 132, "jitter_s": 0.02}
RADIO_QUEUE_BYTES = 1e6 / 8 * 0.3 + 15_000
FLOAT32_MODEL_BYTES = 2_223_284


def _line_rate_s(payload_bytes: int, rate_bps: float) -> float:
    chunks = -(-payload_bytes // transfer.DEFAULT_CHUNK_BYTES)
    return (payload_bytes + chunks * RADIO["overhead_bytes"]) * 8 / rate_bps


@pytest.mark.parametrize("seed", [0, 1])
def test_a_float32_model_crosses_a_lossy_1_mbit_link_near_its_line_rate(seed: int) -> None:
    # Prepare: 5 % of the frames lost at random in both directions.
    sender, receiver = Sender(rng=random.Random(seed)), Receiver()
    link = LossyLink(**RADIO, loss=0.05, seed=seed, queue_bytes=RADIO_QUEUE_BYTES)
    payload = _payloads(1, FLOAT32_MODEL_BYTES, seed)[0]

    # Execute
    results, delivered, _ = run(sender, receiver, link, [payload], deadline_s=60)

    # Assert: within 25 % of the line rate, resending little more than what was lost.
    (result,) = results.values()
    assert result.outcome is Outcome.DELIVERED and list(delivered.values()) == [payload]
    assert result.elapsed_s < 1.25 * _line_rate_s(len(payload), RADIO["rate_bps"])
    assert result.chunks_sent < result.chunks * 1.12
    assert link.tail_dropped < result.chunks * 0.01


def test_no_chunk_is_resent_when_nothing_is_lost_however_long_the_queue() -> None:
    # Prepare: no random loss; the 300 ms queue delays chunks past the first timeouts.
    sender, receiver = Sender(rng=random.Random(3)), Receiver()
    link = LossyLink(**RADIO, loss=0.0, seed=3, queue_bytes=RADIO_QUEUE_BYTES)
    payload = _payloads(1, 600_000, 3)[0]

    # Execute
    results, delivered, _ = run(sender, receiver, link, [payload], deadline_s=60)

    # Assert: only the chunks the full queue dropped and a few timeout probes went twice (before
    # acks told which copy arrived, one late first copy made the whole window look lost).
    (result,) = results.values()
    assert result.outcome is Outcome.DELIVERED and list(delivered.values()) == [payload]
    assert sender.timeouts <= 5
    assert result.chunks_sent - result.chunks <= link.tail_dropped + sender.timeouts


def test_the_window_shrinks_to_a_slow_link_instead_of_flooding_its_queue() -> None:
    # Prepare: 256 kbit/s with a short 16 kB queue: 64 chunks in flight would overflow it.
    sender, receiver = Sender(rng=random.Random(4)), Receiver()
    link = LossyLink(**{**RADIO, "rate_bps": 256e3}, loss=0.02, seed=4, queue_bytes=16_000)
    payload = _payloads(1, 300_000, 4)[0]
    windows: list[float] = []

    # Execute
    original_poll = sender.poll

    def poll(now: float) -> list[bytes]:
        windows.append(sender.cwnd)
        return original_poll(now)

    sender.poll = poll  # type: ignore[method-assign]
    results, delivered, _ = run(sender, receiver, link, [payload], deadline_s=60)

    # Assert: delivered near the line rate; the window settled well below its cap.
    (result,) = results.values()
    assert result.outcome is Outcome.DELIVERED and list(delivered.values()) == [payload]
    assert result.elapsed_s < 1.3 * _line_rate_s(len(payload), 256e3)
    assert result.chunks_sent < result.chunks * 1.15
    late = windows[len(windows) // 2 :]
    assert max(late) < 0.5 * sender.window
    assert sender.loss_events > 0


def test_a_restarted_receiver_gets_the_whole_payload_again_not_a_false_delivery() -> None:
    # Prepare: the first receiver acks part of the transfer, then is killed and replaced.
    sender = Sender(rng=random.Random(15))
    first, second = Receiver(receiver_id=1), Receiver(receiver_id=2)
    payload = _payloads(1, 40_000, 15)[0]
    tid = sender.start(payload, 0.0, deadline_s=30)
    for frame in sender.poll(0.0):
        for ack in first.on_chunk(frame, 0.01):
            sender.on_ack(ack, 0.02)
    for ack in first.poll(0.1):
        sender.on_ack(ack, 0.11)
    held_by_first = len(first._partial[tid].chunks)

    # Execute: from now on only the second receiver answers.
    link = LossyLink(rate_bps=1e6, delay_s=0.01, loss=0.0, seed=15)
    now, results = 0.2, []
    while not results and now < 30:
        for event in link.due(now):
            if event.to_receiver:
                for ack in second.on_chunk(event.frame, now):
                    link.send(ack, now, to_receiver=False)
            else:
                sender.on_ack(event.frame, now)
        for ack in second.poll(now):
            link.send(ack, now, to_receiver=False)
        for frame in sender.poll(now):
            link.send(frame, now, to_receiver=True)
        results = sender.pop_results()
        now += 0.005

    # Assert: delivered means the second receiver holds all of it.
    assert held_by_first > 0
    (result,) = results
    assert result.outcome is Outcome.DELIVERED
    assert second.pop_completed() == [(tid, payload)]
    assert sender.receiver_restarts == 1
