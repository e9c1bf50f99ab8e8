"""Chunked, acknowledged transfer of one payload over a lossy datagram link; pure, no ROS.

One federated payload (a 2.2 MB model) sent as a single DDS sample travels as ~64 KB UDP
datagrams the kernel splits into ~44 IP fragments; lose one fragment and the whole datagram is
repaired, so at 5 % frame loss only ~10 % of datagrams survive a try, and nothing tells the
sender whether the sample ever arrived (``benchmarks/bench_links.py`` measures it). Here the
payload is cut into chunks that each fit one Ethernet frame; the receiver acknowledges what it
holds, the sender retransmits what is missing, and every transfer ends in exactly one of two
ways, known to the sender: **delivered** (the receiver holds the intact payload, CRC-checked,
handed over exactly once) or **failed** (its deadline passed first). The receiver drops a
partial transfer that stays idle for ``idle_timeout_s`` and reports it expired.

Frames (all little-endian)::

    chunk: b"FLCK" u8 version u8 0 u16 0 | u64 transfer_id | u32 index | u32 count
           u32 chunk_size | u32 total_size | u32 payload_crc32 | u32 send_seq
           | u32 frame_crc32 | data
    ack:   b"FLAK" u8 version u8 flags u16 0 | u64 transfer_id | u32 count
           | u32 highest_seq | u32 receiver | u32 frame_crc32 | bitmap (ceil(count / 8) bytes,
           bit i of byte i // 8 = chunk i held; empty when flags & ACK_COMPLETE)

``send_seq`` numbers every transmission of a sender (from 1; a retransmission gets a new one);
``highest_seq`` is the highest ``send_seq`` of the transfer the receiver has seen (0: none). It
tells the sender which copy of a retransmitted chunk arrived, so a late first copy cannot make
the chunks sent after it look lost. ``receiver`` is a random number each :class:`Receiver` draws
when it is made: a receiver that restarted (a ``kill -9``d aggregator) has forgotten the chunks
its predecessor acknowledged, so a sender that sees a new one starts that transfer over instead
of reporting it delivered.

``frame_crc32`` covers the frame with that field zeroed. Every chunk but the last carries
exactly ``chunk_size`` bytes and ``count == ceil(total_size / chunk_size)``.

Sending: at most ``cwnd`` chunks are in flight (sent, not yet acknowledged, not yet judged
lost), and ``cwnd`` follows the link (congestion control, TCP Westwood+ style, because radio
links lose frames at random and loss alone says little about congestion): it starts at
``initial_window``, grows by one per acknowledged chunk (slow start) up to ``ssthresh``, then by
one per window; on a loss event (at most one per round trip) it drops to the measured
bandwidth-delay product (recent peak delivery rate x (minimum RTT + the receiver's ack delay)),
not to half, so random loss does not starve a link the sender is filling; on a timeout it
restarts from two chunks. ``window`` caps ``cwnd`` (default 64 chunks, ~80 kB). A chunk is
judged lost when a chunk sent three transmissions after it has arrived (``highest_seq``; the
link keeps order) or, for the oldest chunk in flight only, when the retransmission timeout
passes: RTO = SRTT + 4 RTTVAR from unretransmitted chunks
(RFC 6298), doubling on each timeout, within ``[min_rto_s, max_rto_s]``. Only the oldest goes on
a timeout: after a delayed or lost ack the rest of the window is usually still on its way, and
resending it all would double the load of a link that is already late. Lost chunks go before
new ones.

The caller owns the clock and the link: it passes ``now`` (seconds, monotonic) to every call
and sends the frames ``poll`` / ``on_chunk`` return.
"""

from __future__ import annotations

import math
import random
import struct
import zlib
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import StrEnum
from typing import Final

VERSION: Final = 2
CHUNK_MAGIC: Final = b"FLCK"
ACK_MAGIC: Final = b"FLAK"
ACK_COMPLETE: Final = 1
DEFAULT_CHUNK_BYTES: Final = 1160
"""Data per chunk: frame 1200 B + ~90 B DDS/CDR + 28 B IP/UDP stay under a 1500 B MTU."""
DEFAULT_MAX_BYTES: Final = 64 * 1024 * 1024
REORDER_THRESHOLD: Final = 3
ACK_BATCH: Final = 8
ACK_PERIOD_S: Final = 0.05
"""Longest a :class:`Receiver` holds an ack back (its default ``ack_period_s``)."""
RATE_SAMPLES: Final = 10
"""New chunks a :class:`Receiver` takes before it acks (its default ``ack_every``)."""
"""A chunk is lost once this many chunks sent after it have been acknowledged."""

_CHUNK = struct.Struct("<4sBBHQIIIIIII")
_ACK = struct.Struct("<4sBBHQIIII")
_SEQ_AT_CHUNK: Final = _CHUNK.size - 8
_CRC_AT_CHUNK: Final = _CHUNK.size - 4
_CRC_AT_ACK: Final = _ACK.size - 4


class Outcome(StrEnum):
    DELIVERED = "delivered"
    FAILED = "failed"


class FrameError(ValueError):
    """A frame that is not a valid chunk or ack (bad magic, version, CRC, sizes)."""


@dataclass(frozen=True)
class Chunk:
    transfer_id: int
    index: int
    count: int
    chunk_size: int
    total_size: int
    payload_crc: int
    data: bytes
    send_seq: int = 0


@dataclass(frozen=True)
class Ack:
    transfer_id: int
    count: int
    complete: bool
    bitmap: bytes
    """Empty when ``complete``."""
    highest_seq: int = 0
    receiver: int = 0


@dataclass(frozen=True)
class TransferResult:
    """How a transfer ended, for the sender."""

    transfer_id: int
    outcome: Outcome
    payload_bytes: int
    chunks: int
    chunks_sent: int
    """Including retransmissions."""
    elapsed_s: float
    reason: str
    """``"acknowledged"``, ``"deadline"`` or ``"cancelled"``."""


@dataclass(frozen=True)
class Expired:
    """A partial transfer the receiver gave up on after ``idle_timeout_s`` without a chunk."""

    transfer_id: int
    received: int
    count: int


def _with_crc(frame: bytearray, at: int) -> bytes:
    struct.pack_into("<I", frame, at, zlib.crc32(frame))
    return bytes(frame)


def _check_crc(frame: bytes, at: int) -> None:
    (declared,) = struct.unpack_from("<I", frame, at)
    zeroed = bytearray(frame)
    zeroed[at : at + 4] = b"\0\0\0\0"
    if zlib.crc32(zeroed) != declared:
        raise FrameError("frame CRC32 does not match")


def encode_chunk(chunk: Chunk) -> bytes:
    frame = bytearray(
        _CHUNK.pack(
            CHUNK_MAGIC,
            VERSION,
            0,
            0,
            chunk.transfer_id,
            chunk.index,
            chunk.count,
            chunk.chunk_size,
            chunk.total_size,
            chunk.payload_crc,
            chunk.send_seq,
            0,
        )
    )
    frame += chunk.data
    return _with_crc(frame, _CRC_AT_CHUNK)


def decode_chunk(frame: bytes, max_bytes: int = DEFAULT_MAX_BYTES) -> Chunk:
    if len(frame) < _CHUNK.size:
        raise FrameError(f"chunk frame of {len(frame)} bytes is shorter than its header")
    magic, version, _, _, tid, index, count, size, total, crc, seq, _ = _CHUNK.unpack_from(frame)
    if magic != CHUNK_MAGIC:
        raise FrameError(f"chunk magic {magic!r}")
    if version != VERSION:
        raise FrameError(f"chunk version {version}, this reader reads {VERSION}")
    _check_crc(frame, _CRC_AT_CHUNK)
    data = frame[_CHUNK.size :]
    if size == 0 or total > max_bytes or count != max(1, math.ceil(total / size)):
        raise FrameError(f"inconsistent sizes: count {count}, chunk {size}, total {total}")
    if index >= count:
        raise FrameError(f"chunk index {index} of {count}")
    expected = size if index < count - 1 else total - size * (count - 1)
    if len(data) != expected:
        raise FrameError(f"chunk {index} carries {len(data)} bytes, expected {expected}")
    return Chunk(tid, index, count, size, total, crc, data, seq)


def encode_ack(ack: Ack) -> bytes:
    flags = ACK_COMPLETE if ack.complete else 0
    frame = bytearray(
        _ACK.pack(
            ACK_MAGIC,
            VERSION,
            flags,
            0,
            ack.transfer_id,
            ack.count,
            ack.highest_seq,
            ack.receiver,
            0,
        )
    )
    frame += b"" if ack.complete else ack.bitmap
    return _with_crc(frame, _CRC_AT_ACK)


def decode_ack(frame: bytes) -> Ack:
    if len(frame) < _ACK.size:
        raise FrameError(f"ack frame of {len(frame)} bytes is shorter than its header")
    magic, version, flags, _, tid, count, highest, receiver, _ = _ACK.unpack_from(frame)
    if magic != ACK_MAGIC:
        raise FrameError(f"ack magic {magic!r}")
    if version != VERSION:
        raise FrameError(f"ack version {version}, this reader reads {VERSION}")
    _check_crc(frame, _CRC_AT_ACK)
    bitmap = frame[_ACK.size :]
    complete = bool(flags & ACK_COMPLETE)
    if len(bitmap) != (0 if complete else (count + 7) // 8):
        raise FrameError(f"ack bitmap of {len(bitmap)} bytes for {count} chunks")
    return Ack(tid, count, complete, bitmap, highest, receiver)


def split(payload: bytes, transfer_id: int, chunk_size: int = DEFAULT_CHUNK_BYTES) -> list[bytes]:
    """The chunk frames of ``payload`` (at least one, even for an empty payload)."""
    if chunk_size <= 0:
        raise ValueError(f"chunk_size must be positive, got {chunk_size}")
    total = len(payload)
    count = max(1, math.ceil(total / chunk_size))
    crc = zlib.crc32(payload)
    view = memoryview(payload)
    return [
        encode_chunk(
            Chunk(
                transfer_id,
                i,
                count,
                chunk_size,
                total,
                crc,
                bytes(view[i * chunk_size : (i + 1) * chunk_size]),
            )
        )
        for i in range(count)
    ]


# ---------------------------------------------------------------------------------------------
# Sender


@dataclass
class _Outgoing:
    transfer_id: int
    frames: list[bytes]
    payload_bytes: int
    started: float
    deadline: float
    acked: int = 0
    """Bitmask: bit i set = chunk i acknowledged."""
    acked_count: int = 0
    next_new: int = 0
    sent: int = 0
    max_acked_seq: int = -1
    receiver: int | None = None
    """The receiver id of the first ack (module doc)."""

    def __post_init__(self) -> None:
        count = len(self.frames)
        self.sent_at = [0.0] * count
        self.seq = [-1] * count
        self.retransmitted = [False] * count
        self.outstanding: dict[int, None] = {}
        """Chunks in flight, oldest send first (a resend moves a chunk to the end)."""
        self.lost: set[int] = set()


class Sender:
    """Sends payloads as chunks until acknowledged or their deadline passes (module doc)."""

    def __init__(
        self,
        *,
        chunk_size: int = DEFAULT_CHUNK_BYTES,
        window: int = 64,
        initial_window: int = 4,
        initial_rto_s: float = 0.5,
        min_rto_s: float = 0.3,
        max_rto_s: float = 3.0,
        rng: random.Random | None = None,
    ) -> None:
        """
        Args:
            chunk_size: data bytes per chunk (default 1160: one frame on a 1500 B MTU).
            window: chunks in flight at most, over all transfers (default 64, ~80 kB): the cap
                of the congestion window; keep ``window * ~1.3 kB`` below the link's queue.
            initial_window: congestion window before any ack (default 4 chunks).
            initial_rto_s: retransmission timeout before any RTT sample (default 0.5 s).
            min_rto_s / max_rto_s: bounds of the timeout (defaults 0.3 s / 3 s; the floor
                leaves room for the receiver's 50 ms ack delay and a loaded host's timers).
            rng: source of transfer ids (default: a ``random.SystemRandom``).
        """
        if chunk_size <= 0 or window <= 0:
            raise ValueError(f"chunk_size and window must be positive: {chunk_size}, {window}")
        if not 1 <= initial_window <= window:
            raise ValueError(f"need 1 <= initial_window <= window, got {initial_window}")
        if not 0 < min_rto_s <= initial_rto_s <= max_rto_s:
            raise ValueError("need 0 < min_rto_s <= initial_rto_s <= max_rto_s")
        self.chunk_size = chunk_size
        self.window = window
        self.cwnd = float(initial_window)
        """Congestion window in chunks (module doc); ``window`` caps it."""
        self.ssthresh = float(window)
        self.min_rtt_s: float | None = None
        self.delivery_rate: float | None = None
        """Bandwidth estimate in chunks/s: the highest of the last ``RATE_SAMPLES`` per-RTT
        delivery rates (a windowed maximum, as BBR: random loss and idle gaps only lower
        single samples)."""
        self._rate_samples: deque[float] = deque(maxlen=RATE_SAMPLES)
        self._rate_mark: tuple[float, int] | None = None
        """(time, chunks acknowledged so far) at the start of the current rate sample."""
        self._acked_total = 0
        self._recovery_seq = -1
        """Losses of chunks sent before this sequence number belong to the last loss event."""
        self.loss_events = 0
        self.timeouts = 0
        self.receiver_restarts = 0
        """Transfers started over because their receiver restarted."""
        self.min_rto_s = min_rto_s
        self.max_rto_s = max_rto_s
        self.rto_s = initial_rto_s
        self.srtt_s: float | None = None
        self.rttvar_s = 0.0
        self._rng = rng or random.SystemRandom()
        self._seq = 1
        self._transfers: dict[int, _Outgoing] = {}
        self._results: deque[TransferResult] = deque()
        self.rejected_frames = 0

    @property
    def active(self) -> int:
        """Transfers neither delivered nor failed yet."""
        return len(self._transfers)

    def in_flight(self) -> int:
        return sum(len(t.outstanding) for t in self._transfers.values())

    def start(self, payload: bytes, now: float, deadline_s: float) -> int:
        """Queue ``payload``; it must be acknowledged within ``deadline_s``. Its transfer id."""
        if deadline_s <= 0:
            raise ValueError(f"deadline_s must be positive, got {deadline_s}")
        transfer_id = self._rng.getrandbits(63)
        while transfer_id in self._transfers:
            transfer_id = self._rng.getrandbits(63)
        frames = split(payload, transfer_id, self.chunk_size)
        self._transfers[transfer_id] = _Outgoing(
            transfer_id, frames, len(payload), now, now + deadline_s
        )
        return transfer_id

    def cancel(self, transfer_id: int, now: float) -> None:
        """Give up on a transfer (reported as failed, reason ``cancelled``)."""
        if transfer_id in self._transfers:
            self._finish(self._transfers[transfer_id], Outcome.FAILED, now, "cancelled")

    def pop_results(self) -> list[TransferResult]:
        """Transfers that ended since the last call, in the order they ended."""
        results = list(self._results)
        self._results.clear()
        return results

    def on_ack(self, frame: bytes, now: float) -> None:
        """Take an ack frame; a malformed or unknown one is counted and ignored."""
        try:
            ack = decode_ack(frame)
        except FrameError:
            self.rejected_frames += 1
            return
        transfer = self._transfers.get(ack.transfer_id)
        if transfer is None or ack.count != len(transfer.frames):
            return  # another sender's transfer, or one that already ended
        if transfer.receiver is None:
            transfer.receiver = ack.receiver
        elif ack.receiver != transfer.receiver:
            self._start_over(transfer, ack.receiver)
        count = len(transfer.frames)
        bits = (1 << count) - 1 if ack.complete else int.from_bytes(ack.bitmap, "little")
        new = bits & ~transfer.acked
        newly_acked = new.bit_count()
        sample_seq, sample_rtt = -1, 0.0
        while new:
            low = new & -new
            index = low.bit_length() - 1
            new ^= low
            transfer.acked |= low
            transfer.acked_count += 1
            transfer.outstanding.pop(index, None)
            transfer.lost.discard(index)
            seq = transfer.seq[index]
            if not transfer.retransmitted[index] and seq > sample_seq and seq >= 0:
                sample_seq, sample_rtt = seq, now - transfer.sent_at[index]
        transfer.max_acked_seq = max(transfer.max_acked_seq, ack.highest_seq)
        if sample_seq >= 0:
            self._rtt_sample(sample_rtt)
        if newly_acked:
            self._on_delivered(newly_acked, now)
        if transfer.acked_count == count:
            self._finish(transfer, Outcome.DELIVERED, now, "acknowledged")

    def poll(self, now: float) -> list[bytes]:
        """End overdue transfers; the chunk frames to send now (retransmissions first)."""
        for transfer in list(self._transfers.values()):
            if now >= transfer.deadline:
                self._finish(transfer, Outcome.FAILED, now, "deadline")
        lost_seq = -1
        for transfer in self._transfers.values():
            while transfer.outstanding:
                index = next(iter(transfer.outstanding))
                if transfer.seq[index] + REORDER_THRESHOLD >= transfer.max_acked_seq:
                    break
                lost_seq = max(lost_seq, transfer.seq[index])
                del transfer.outstanding[index]
                transfer.lost.add(index)
        if lost_seq > self._recovery_seq:
            self._on_loss_event()
        # A timed-out chunk goes at once, window or not: a full window of chunks that may all
        # be lost must not block the one probe that can bring the acks back.
        frames = self._retransmit_oldest_if_timed_out(now)
        budget = int(self.cwnd) - self.in_flight()
        for transfer in self._transfers.values():
            if budget <= 0:
                break
            for index in sorted(transfer.lost)[:budget]:
                transfer.lost.discard(index)
                transfer.retransmitted[index] = True
                frames.append(self._send(transfer, index, now))
                budget -= 1
            while budget > 0 and transfer.next_new < len(transfer.frames):
                frames.append(self._send(transfer, transfer.next_new, now))
                transfer.next_new += 1
                budget -= 1
        return frames

    def _start_over(self, transfer: _Outgoing, receiver: int) -> None:
        """The receiver restarted and lost what it held: every chunk sent so far is due again."""
        self.receiver_restarts += 1
        transfer.receiver = receiver
        transfer.acked = 0
        transfer.acked_count = 0
        transfer.max_acked_seq = -1
        transfer.outstanding.clear()
        transfer.lost = set(range(transfer.next_new))

    def _retransmit_oldest_if_timed_out(self, now: float) -> list[bytes]:
        oldest: tuple[float, _Outgoing, int] | None = None
        for transfer in self._transfers.values():
            if transfer.outstanding:
                index = next(iter(transfer.outstanding))
                if oldest is None or transfer.sent_at[index] < oldest[0]:
                    oldest = (transfer.sent_at[index], transfer, index)
        if oldest is None or now - oldest[0] < self.rto_s:
            return []
        _, transfer, index = oldest
        self.timeouts += 1
        self.rto_s = min(self.max_rto_s, self.rto_s * 2)
        self.ssthresh = self._bdp_chunks()
        self.cwnd = 2.0
        self._recovery_seq = self._seq
        transfer.retransmitted[index] = True
        return [self._send(transfer, index, now)]

    def _on_loss_event(self) -> None:
        """Chunks sent after the last loss event were lost: back off to the measured BDP."""
        self.loss_events += 1
        self.ssthresh = self._bdp_chunks()
        self.cwnd = min(self.cwnd, self.ssthresh)
        self._recovery_seq = self._seq

    def _bdp_chunks(self) -> float:
        """The window that keeps the link busy without a queue: delivery rate x minimum RTT,
        plus the chunks a receiver holds before it acks (they are in flight but not yet on the
        wire)."""
        if self.delivery_rate is None or self.min_rtt_s is None:
            return max(2.0, self.cwnd / 2)
        bdp = self.delivery_rate * (self.min_rtt_s + ACK_PERIOD_S) + ACK_BATCH
        return min(float(self.window), max(2.0, bdp))

    def _on_delivered(self, chunks: int, now: float) -> None:
        self._acked_total += chunks
        if self.cwnd < self.ssthresh:
            self.cwnd = min(float(self.window), self.cwnd + chunks)
        else:
            self.cwnd = min(float(self.window), self.cwnd + chunks / self.cwnd)
        # Westwood+: one delivery-rate sample per round trip, low-pass filtered.
        if self._rate_mark is None:
            self._rate_mark = (now, self._acked_total)
            return
        started, acked_then = self._rate_mark
        interval = now - started
        if interval >= max(self.srtt_s or 0.0, 0.05):
            self._rate_samples.append((self._acked_total - acked_then) / interval)
            self.delivery_rate = max(self._rate_samples)
            self._rate_mark = (now, self._acked_total)

    def _send(self, transfer: _Outgoing, index: int, now: float) -> bytes:
        transfer.seq[index] = self._seq
        self._seq += 1
        transfer.sent_at[index] = now
        transfer.outstanding.pop(index, None)
        transfer.outstanding[index] = None
        transfer.sent += 1
        frame = bytearray(transfer.frames[index])
        struct.pack_into("<II", frame, _SEQ_AT_CHUNK, transfer.seq[index] & 0xFFFFFFFF, 0)
        return _with_crc(frame, _CRC_AT_CHUNK)

    def _rtt_sample(self, rtt: float) -> None:
        self.min_rtt_s = rtt if self.min_rtt_s is None else min(self.min_rtt_s, rtt)
        if self.srtt_s is None:
            self.srtt_s, self.rttvar_s = rtt, rtt / 2
        else:
            self.rttvar_s = 0.75 * self.rttvar_s + 0.25 * abs(self.srtt_s - rtt)
            self.srtt_s = 0.875 * self.srtt_s + 0.125 * rtt
        rto = self.srtt_s + 4 * self.rttvar_s
        self.rto_s = min(self.max_rto_s, max(self.min_rto_s, rto))

    def _finish(self, transfer: _Outgoing, outcome: Outcome, now: float, reason: str) -> None:
        del self._transfers[transfer.transfer_id]
        self._results.append(
            TransferResult(
                transfer_id=transfer.transfer_id,
                outcome=outcome,
                payload_bytes=transfer.payload_bytes,
                chunks=len(transfer.frames),
                chunks_sent=transfer.sent,
                elapsed_s=now - transfer.started,
                reason=reason,
            )
        )


# ---------------------------------------------------------------------------------------------
# Receiver


@dataclass
class _Incoming:
    count: int
    chunk_size: int
    total_size: int
    payload_crc: int
    last_activity: float
    chunks: dict[int, bytes]
    unacked: int = 0
    last_ack: float = -math.inf
    highest_seq: int = 0

    def bitmap(self) -> bytes:
        bits = bytearray((self.count + 7) // 8)
        for index in self.chunks:
            bits[index >> 3] |= 1 << (index & 7)
        return bytes(bits)


class Receiver:
    """Reassembles chunks into payloads and produces the acks (module doc)."""

    def __init__(
        self,
        *,
        max_bytes: int = DEFAULT_MAX_BYTES,
        idle_timeout_s: float = 10.0,
        ack_every: int = ACK_BATCH,
        ack_period_s: float = ACK_PERIOD_S,
        max_transfers: int = 64,
        remember_s: float = 60.0,
        on_payload: Callable[[int, bytes], None] | None = None,
        receiver_id: int | None = None,
    ) -> None:
        """
        Args:
            max_bytes: largest payload accepted (default 64 MiB, as ``wire``).
            idle_timeout_s: a partial transfer without a new chunk this long is dropped.
            ack_every: ack after this many new chunks of a transfer (default 8, half the window)...
            ack_period_s: ...or this long after an unacknowledged one arrived (default 50 ms).
            max_transfers: partial transfers held at once; the oldest is dropped beyond.
            remember_s: how long a finished transfer is re-acknowledged as complete (never
                delivered twice).
            on_payload: called with (transfer_id, payload) for each intact payload, once.
            receiver_id: this receiver's id in its acks (default: 32 random bits).
        """
        self.max_bytes = max_bytes
        self.idle_timeout_s = idle_timeout_s
        self.ack_every = ack_every
        self.ack_period_s = ack_period_s
        self.max_transfers = max_transfers
        self.remember_s = remember_s
        self.on_payload = on_payload
        self.receiver_id = (
            receiver_id if receiver_id is not None else random.SystemRandom().getrandbits(32)
        )
        """Sent in every ack, so senders notice a restarted receiver (module doc)."""
        self._partial: dict[int, _Incoming] = {}
        self._done: dict[int, tuple[int, float]] = {}
        """transfer id -> (count, finished at), to answer late chunks with a complete ack."""
        self._completed: deque[tuple[int, bytes]] = deque()
        self._expired: deque[Expired] = deque()
        self.rejected: dict[str, int] = {}

    def pop_completed(self) -> list[tuple[int, bytes]]:
        """(transfer_id, payload) of transfers completed since the last call."""
        out = list(self._completed)
        self._completed.clear()
        return out

    def pop_expired(self) -> list[Expired]:
        out = list(self._expired)
        self._expired.clear()
        return out

    def _reject(self, reason: str) -> list[bytes]:
        self.rejected[reason] = self.rejected.get(reason, 0) + 1
        return []

    def on_chunk(self, frame: bytes, now: float) -> list[bytes]:
        """Take a chunk frame; the ack frames to send now (possibly none)."""
        try:
            chunk = decode_chunk(frame, self.max_bytes)
        except FrameError:
            return self._reject("malformed")
        tid = chunk.transfer_id
        if tid in self._done:
            count, _ = self._done[tid]
            complete = Ack(tid, count, True, b"", chunk.send_seq, self.receiver_id)
            return [encode_ack(complete)] if count == chunk.count else []
        state = self._partial.get(tid)
        if state is None:
            if len(self._partial) >= self.max_transfers:
                oldest = min(self._partial, key=lambda t: self._partial[t].last_activity)
                self._expire(oldest)
            state = _Incoming(
                chunk.count, chunk.chunk_size, chunk.total_size, chunk.payload_crc, now, {}
            )
            self._partial[tid] = state
        elif (state.count, state.chunk_size, state.total_size, state.payload_crc) != (
            chunk.count,
            chunk.chunk_size,
            chunk.total_size,
            chunk.payload_crc,
        ):
            return self._reject("inconsistent")
        state.last_activity = now
        state.highest_seq = max(state.highest_seq, chunk.send_seq)
        if chunk.index not in state.chunks:
            state.chunks[chunk.index] = chunk.data
        # A duplicate counts too: it means the sender missed an ack, so it needs one soon.
        state.unacked += 1
        if len(state.chunks) == state.count:
            return self._complete(tid, state, now)
        if state.unacked >= self.ack_every:
            return [self._ack(tid, state, now)]
        return []

    def poll(self, now: float) -> list[bytes]:
        """Acks that are due, and expiry of idle partial transfers and old memories."""
        acks = []
        for tid, state in list(self._partial.items()):
            if now - state.last_activity >= self.idle_timeout_s:
                self._expire(tid)
            elif state.unacked and now - state.last_ack >= self.ack_period_s:
                acks.append(self._ack(tid, state, now))
        for tid, (_, finished) in list(self._done.items()):
            if now - finished >= self.remember_s:
                del self._done[tid]
        return acks

    def _ack(self, tid: int, state: _Incoming, now: float) -> bytes:
        state.unacked = 0
        state.last_ack = now
        bitmap = state.bitmap()
        return encode_ack(Ack(tid, state.count, False, bitmap, state.highest_seq, self.receiver_id))

    def _complete(self, tid: int, state: _Incoming, now: float) -> list[bytes]:
        del self._partial[tid]
        payload = b"".join(state.chunks[i] for i in range(state.count))
        if zlib.crc32(payload) != state.payload_crc or len(payload) != state.total_size:
            # Every chunk passed its own CRC, so the sender built them inconsistently: restart.
            return self._reject("payload_crc")
        self._done[tid] = (state.count, now)
        self._completed.append((tid, payload))
        if self.on_payload is not None:
            self.on_payload(tid, payload)
        return [encode_ack(Ack(tid, state.count, True, b"", state.highest_seq, self.receiver_id))]

    def _expire(self, tid: int) -> None:
        state = self._partial.pop(tid)
        self._expired.append(Expired(tid, len(state.chunks), state.count))
