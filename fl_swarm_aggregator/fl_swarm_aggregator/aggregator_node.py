"""aggregator_node: the training server, wiring the federated topics to a server strategy.

The maths and the round orchestration live in :mod:`fl_swarm_aggregator.strategies` (the
strategy ``federated.strategy`` names, built by ``make_server_strategy``); this node decodes what
arrives, hands it over, publishes what comes back, meters, logs and checkpoints.

Topics (names from :mod:`fl_swarm_msgs_py.topics`, QoS from ``FEDERATED_TOPIC_QOS``, readers
from ``FEDERATED_READER_QOS``, every one a std_msgs/UInt8MultiArray carrying a
:mod:`fl_swarm_msgs_py.wire` payload):

================================  ==========  ==============================  ==================
topic                             direction   QoS                             payload
================================  ==========  ==============================  ==================
``/fl_swarm/model_upload``        in          reliable, volatile, depth 16    ModelUpload
``/fl_swarm/experience_upload``   in          reliable, volatile, depth 16    ExperienceUpload
``/fl_swarm/global_model``        out         reliable, transient local, 1    GlobalModel
``/fl_swarm/experience_download`` out         reliable, transient local, 1    ExperienceDownload
``/fl_swarm/round_status``        out         reliable, transient local, 1    RoundStatus
================================  ==========  ==============================  ==================

That is transport ``dds``; with ``chunked`` all but round status travel as chunks (Transport).

FLDDPG averages the model uploads of a round into a GlobalModel; SNDDPG trains the server's
network on the shared memory and sends it as a GlobalModel; SEDDPG pools experience and sends an
ExperienceDownload; IDDPG has no communication: the node runs, counts whatever arrives as
rejected and says so in its log. Downloads go out in ``federated.encoding``.

A round closes on its quorum (``federated.min_participants``) when an upload arrives, or by its
timeout (``federated.round_timeout_s`` after its first upload) when a wall-clock timer polls the
strategy every ``poll_period_s``; round timing is wall clock whatever ``use_sim_time`` says.

Bad input never stops the node: payloads that do not decode (garbage, truncated, wrong kind for
the topic), unknown robots, late, future or duplicate rounds, wrong shapes and over-budget
uploads are dropped, counted per reason (``rejected()``) and logged, throttled; every
``status_period_s`` one line reports the round, who uploaded, rejections and bytes.

Communication budget. Every upload and download is charged to its robot in a byte ledger
(``federated.budget_bytes``/``budget_scope``; ``<run_dir>/server_ledger.csv`` gets one flushed
row per charge). The strategy applies the budget's acceptance rule (see
:mod:`fl_swarm_aggregator.strategies`, the same code the in-process runner uses): a download is
charged to the round's contributors only, and an upload from a robot whose remaining budget
cannot cover the upload plus the download it asks for is refused (``over_budget``), so an
exhausted robot is never a contributor again and is never charged, or sent, a download meant
for it. Its robot side stops uploading by the same rule and ignores downloads of rounds it did
not upload to, so a broadcast that still reaches its reader is not merged and not counted.
(With transport ``chunked`` downloads go per robot, to the round's contributors only, so the
radio link does not carry them to an exhausted robot either.)

Transport (``transport``, see :mod:`fl_swarm_msgs_py.transport`): with ``chunked`` one
:class:`~fl_swarm_msgs_py.transfer_ros.ReliableReceiver` per upload topic reassembles uploads
(``/fl_swarm/model_upload/chunks``, acks on ``.../acks``) and hands each payload to the same
path as a DDS upload (decode, budget, keep, strategy). Each download goes to every contributor
of its round on that robot's own topic (``/robot_<id>/fl_swarm/global_model/chunks``, one
:class:`~fl_swarm_msgs_py.transfer_ros.ReliableSender` per robot and download topic) and ends
delivered or failed within ``transfer_deadline_s``; failures are logged and counted in the
status line. A robot whose download failed gives up waiting after twice the round timeout, as
when DDS loses it. Round status stays on DDS.

Files and resume (``run_dir`` set): ``server_ledger.csv`` and ``rejections.csv`` are journals,
one flushed row per charge and per rejection; ``rounds.csv`` has a row per closed round (who
made it, who did not, when each upload arrived, how long the round was open). After each closed
round the server state is committed atomically to ``<run_dir>/aggregator`` *before* that round's
download is published (see :mod:`fl_swarm_aggregator.server_checkpoint`), and each upload the
open round will accept is kept there until its round closes. With ``resume:=true`` a new node
(after a stop or a ``kill -9``) restores the state, takes the journals' rows after the
checkpoint (charges and rejections counted since), re-publishes the last download and round
status (transient local, for robots still waiting), offers the kept uploads again and collects
the next round: a round is neither lost nor repeated, and robots ignore downloads of rounds they
have merged. A fresh start refuses a ``run_dir`` that holds a checkpoint. IDDPG closes no
rounds, so it has nothing to resume (it starts over, with a warning).

Authentication (``swarm_key_file``): downloads and statuses carry the swarm key's HMAC-SHA256
tag, uploads must carry it (else ``wire_auth_failed``), and the ledger charges the tag's bytes.

Parameters (read once, validated; a bad value stops the node with exit code 2): see
:mod:`fl_swarm_aggregator.aggregator_config`.
"""

from __future__ import annotations

import sys
import time
from collections import Counter
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import Any

import rclpy
import rclpy.logging
import torch
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import UInt8MultiArray

from fl_swarm_aggregator.aggregator_config import AggregatorConfigError, AggregatorParams
from fl_swarm_aggregator.rounds import Verdict
from fl_swarm_aggregator.server_checkpoint import (
    LEDGER_CSV,
    LEDGER_FIELDS,
    REJECTION_FIELDS,
    REJECTIONS_CSV,
    ROUND_FIELDS,
    ROUNDS_CSV,
    CheckpointError,
    CsvJournal,
    Restored,
    ServerCheckpointer,
    ServerLedger,
    read_journal,
    round_row,
)
from fl_swarm_aggregator.strategies import OVER_BUDGET, ServerStrategy, make_server_strategy
from fl_swarm_msgs_py import redelivery, topics, transfer, wire
from fl_swarm_msgs_py.node_main import run_node
from fl_swarm_msgs_py.parameters_ros import declare_parameters
from fl_swarm_msgs_py.qos import FEDERATED_READER_QOS, FEDERATED_TOPIC_QOS
from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros
from fl_swarm_msgs_py.transfer_ros import ReliableReceiver, ReliableSender
from fl_swarm_msgs_py.transport import CHUNKED

NODE_NAME = "aggregator"
UPLOAD_TOPICS = (topics.MODEL_UPLOAD, topics.EXPERIENCE_UPLOAD)
DOWNLOAD_TOPICS = (topics.GLOBAL_MODEL, topics.EXPERIENCE_DOWNLOAD, topics.ROUND_STATUS)
CHUNKED_DOWNLOAD_TOPICS = (topics.GLOBAL_MODEL, topics.EXPERIENCE_DOWNLOAD)
"""What goes per robot with transport chunked; round status stays a DDS latest-state topic."""
TOPIC_BY_KIND = {kind: topic for topic, kind in wire.KIND_BY_TOPIC.items()}
CHECKPOINT_DIR = "aggregator"
"""Subdirectory of ``run_dir`` holding the server checkpoints."""
WIRE_REJECT_PREFIX = "wire_"
"""Payloads that do not decode count as ``wire_<RejectReason>``, as ``handle_bytes`` counts them."""
SERVER_ERROR = "server_error"
"""An upload the strategy raised on (it should count, not raise); logged as an error."""
REJECT_LOG_PERIOD_S = 1.0
ERROR_LOG_PERIOD_S = 10.0


class AggregatorNode(Node):
    """Serves the configured server strategy on the federated topics (see the module docstring)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        try:
            self._setup()
        except BaseException:
            Node.destroy_node(self)
            raise

    # ------------------------------------------------------------------ set-up
    def _setup(self) -> None:
        self.params = declare_parameters(self, AggregatorParams)
        self.config = self.params.agent_config()
        torch.set_num_threads(self.config.training.torch_threads)
        fed = self.config.federated
        self.encoding = wire.Encoding(fed.encoding)
        swarm_key = self.params.swarm_key()
        self.auth_key = swarm_key.key if swarm_key is not None else None
        for warning in swarm_key.warnings if swarm_key is not None else ():
            self.get_logger().warning(warning)
        self.ledger = ServerLedger.for_run(self.config, auth_key=self.auth_key)
        self.strategy: ServerStrategy = make_server_strategy(self.config, ledger=self.ledger)
        self.rx_bytes: Counter[str] = Counter()
        """Payload bytes received per topic, rejected ones included."""
        self.received: Counter[str] = Counter()
        """Payloads received per topic, rejected ones included."""
        self.tx_bytes: Counter[str] = Counter()
        """Payload bytes published per topic."""
        self.failures: Counter[str] = Counter()
        """Server-side failures (a download that would not encode, a checkpoint not written)."""
        self.downloads: Counter[str] = Counter()
        """Chunked downloads by outcome (``delivered``, ``failed``); empty with transport dds."""
        self._last_download: bytes | None = None
        self._last_status: bytes | None = None
        self.repeats: Counter[str] = Counter()
        """Uploads that repeat one a round accepted (a robot's own resend, or a replay), per
        topic: recognised by digest, neither offered to the strategy nor rejected."""
        self.answered_repeats: Counter[str] = Counter()
        """What was republished to answer a repeat: ``status`` or ``download``."""
        self._held = redelivery.HeldUploads()
        self._exhausted: set[int] = set()
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)

        run_dir = Path(self.params.run_dir) if self.params.run_dir else None
        self.checkpointer = ServerCheckpointer(run_dir / CHECKPOINT_DIR) if run_dir else None
        restored, rejection_rows = self._restore_or_refuse(run_dir)
        self.ledger_csv: CsvJournal | None = None
        self.rejections_csv: CsvJournal | None = None
        self.rounds_csv: CsvJournal | None = None
        # The collector runs on the monotonic clock; the rounds journal wants wall time.
        self._monotonic_to_unix = time.time() - time.monotonic()
        if run_dir is not None:
            try:
                self.ledger_csv = CsvJournal(
                    run_dir / LEDGER_CSV, LEDGER_FIELDS, self.ledger.rows()
                )
                self.rejections_csv = CsvJournal(
                    run_dir / REJECTIONS_CSV, REJECTION_FIELDS, rejection_rows
                )
                self.rounds_csv = CsvJournal(
                    run_dir / ROUNDS_CSV, ROUND_FIELDS, self._kept_round_rows(run_dir, restored)
                )
            except OSError as exc:
                raise AggregatorConfigError(f"parameter 'run_dir': {exc}") from exc
        self._csv_rows = len(self.ledger)

        self._download_senders: dict[tuple[str, int], ReliableSender] = {}
        self._upload_receivers: list[ReliableReceiver] = []
        self._upload_subs: list[Any] = []
        chunked = self.params.transport == CHUNKED
        if chunked:
            self._download_senders = {
                (topic, robot): ReliableSender(self, topics.robot_download_topic(robot, topic))
                for topic in CHUNKED_DOWNLOAD_TOPICS
                for robot in self.strategy.robot_ids
            }
            self._upload_receivers = [
                ReliableReceiver(
                    self,
                    topic,
                    partial(self._on_upload_payload, topic),
                    receiver=transfer.Receiver(max_bytes=self.params.max_payload_bytes),
                )
                for topic in UPLOAD_TOPICS
            ]
        else:
            self._upload_subs = [
                self.create_subscription(
                    UInt8MultiArray,
                    topic,
                    partial(self._on_upload, topic),
                    FEDERATED_READER_QOS[topic],
                )
                for topic in UPLOAD_TOPICS
            ]
        self._download_pubs = {
            topic: self.create_publisher(UInt8MultiArray, topic, FEDERATED_TOPIC_QOS[topic])
            for topic in DOWNLOAD_TOPICS
            if not (chunked and topic in CHUNKED_DOWNLOAD_TOPICS)
        }
        self._poll_timer = self.create_timer(
            self.params.poll_period_s, self._on_poll, clock=self._steady
        )
        self._status_timer = self.create_timer(
            self.params.status_period_s, self._on_status, clock=self._steady
        )
        if not chunked:
            # Twice per resend period: a robot that hears its round is open does not send
            # again (chunked uploads are acknowledged by their transfer instead).
            self.create_timer(fed.resend_period_s / 2, self._repeat_status, clock=self._steady)
        self.get_logger().info(self._startup_line())
        if restored is not None:
            self._continue(restored)
        else:
            self._publish([self.strategy.collector.status(message=self._idle_text())])

    def _restore_or_refuse(
        self, run_dir: Path | None
    ) -> tuple[Restored | None, list[dict[str, str]]]:
        """The restored state and the rejection journal to keep, or (None, []) for a fresh run."""
        if self.checkpointer is None or run_dir is None:
            return None, []
        committed = self.checkpointer.latest()
        if not self.params.resume:
            if committed is not None:
                raise AggregatorConfigError(
                    f"parameter 'run_dir': {self.checkpointer.directory} holds checkpoint "
                    f"{committed}; set resume:=true to continue that run or choose another run_dir"
                )
            return None, []
        if committed is None:
            self.get_logger().warning(
                f"resume:=true but {self.checkpointer.directory} holds no checkpoint: "
                "starting at round 1"
            )
            return None, []
        journals: list[list[dict[str, str]]] = []
        for name, fields in ((LEDGER_CSV, LEDGER_FIELDS), (REJECTIONS_CSV, REJECTION_FIELDS)):
            try:
                journals.append(read_journal(run_dir / name, fields))
            except CheckpointError as exc:
                self.get_logger().warning(f"journal not used: {exc}")
                journals.append([])
        ledger_journal, rejection_journal = journals
        try:
            restored = self.checkpointer.load(
                self.strategy, ledger_journal=ledger_journal, rejection_journal=rejection_journal
            )
        except CheckpointError as exc:
            raise CheckpointError(f"cannot resume: {exc}") from exc
        for problem in restored.journal_problems:
            self.get_logger().warning(f"resuming: {problem}")
        return restored, rejection_journal

    def _continue(self, restored: Restored) -> None:
        """After a restart: re-publish the last download and status, re-offer kept uploads."""
        for payload in (restored.last_download, restored.last_status):
            if payload is not None:
                header = wire.peek_header(payload)
                self._publish_payload(TOPIC_BY_KIND[header.kind], payload, header.round)
        self._last_download = restored.last_download
        self._last_status = restored.last_status
        republished = [
            name
            for name, payload in (
                ("the last download", restored.last_download),
                ("the last round status", restored.last_status),
            )
            if payload is not None
        ]
        self.get_logger().info(
            f"resumed from {restored.name}: collecting round {restored.next_round}; "
            f"re-published {' and '.join(republished) or 'nothing'}; "
            f"{restored.recovered_charges} charge(s) and "
            f"{restored.recovered_rejections} rejection(s) after the checkpoint taken from the "
            f"journals; offering {len(restored.pending)} kept upload(s) again; ledger "
            f"{self.ledger.spent()} B, rejected {sum(self.rejected().values())} so far"
        )
        now = time.monotonic()
        collector = self.strategy.collector
        for kept in restored.pending:
            message = kept.message
            before = self.rejected()
            # Straight to the collector: the upload was checked and accepted before, and its
            # charge is in the journal already unless a crash came in between.
            verdict = collector.offer(message.robot_id, message.round, message, now)
            if verdict is not Verdict.ACCEPTED:
                assert self.checkpointer is not None
                self.checkpointer.discard_pending(message.round, message.robot_id)
                self._log_new_rejections(before, TOPIC_BY_KIND[message.KIND], message, 0)
            else:
                # The robot may still be repeating it: a repeat, not a duplicate to journal.
                self._held.accepted(
                    redelivery.digest(kept.payload), message.robot_id, message.round
                )
            if verdict is Verdict.ACCEPTED and not kept.charged:
                self.ledger.charge(
                    message.robot_id, "up", self.strategy.name, message, encoding=self.encoding
                )
        self._append_ledger_rows()
        self._on_poll()

    def _startup_line(self) -> str:
        fed = self.config.federated
        if self.strategy.name == "iddpg":
            return (
                f"iddpg: no communication between robots and server; every message that "
                f"arrives on {', '.join(UPLOAD_TOPICS)} is counted as rejected"
            )
        budget = f"{fed.budget_bytes} B {fed.budget_scope}" if fed.budget_bytes else "unlimited"
        files = self.params.run_dir or "no files"
        return (
            f"{self.strategy.name} for robots {list(self.strategy.robot_ids)}: quorum "
            f"{self.strategy.collector.quorum}, round timeout {fed.round_timeout_s:g} s, "
            f"encoding {self.encoding.value}, budget {budget}, run_dir {files}"
            + (", federated messages authenticated" if self.auth_key else "")
            + (", chunked transport" if self._download_senders else "")
        )

    def _idle_text(self) -> str:
        if self.strategy.name == "iddpg":
            return "iddpg: no communication"
        return f"{self.strategy.name}: waiting for uploads"

    # ------------------------------------------------------------------ uploads
    def _on_upload(self, topic: str, msg: UInt8MultiArray) -> None:
        self._on_upload_payload(topic, from_ros(msg))

    def _on_upload_payload(self, topic: str, payload: bytes) -> None:
        """A whole upload, from a DDS sample or reassembled from chunks."""
        self.rx_bytes[topic] += len(payload)
        self.received[topic] += 1
        self._process_upload(topic, payload, time.monotonic())

    def _process_upload(self, topic: str, payload: bytes, now: float) -> None:
        payload_digest = redelivery.digest(payload)
        if (held := self._held.repeat_of(payload_digest)) is not None:
            self.repeats[topic] += 1
            self._answer_repeat(*held, now)
            return
        if self._held.refused_repeat_of(payload_digest) is not None:
            self.repeats[topic] += 1  # refused once, journaled once; the close will tell it
            return
        try:
            message = wire.decode(
                payload,
                expected_kind=wire.KIND_BY_TOPIC[topic],
                auth_key=self.auth_key,
                max_bytes=self.params.max_payload_bytes,
            )
        except wire.WireFormatError as exc:
            self._reject(
                WIRE_REJECT_PREFIX + exc.reason.value,
                f"{topic}: {len(payload)} B: {exc}",
                topic=topic,
                nbytes=len(payload),
            )
            return
        strategy = self.strategy
        collector = strategy.collector
        kept = False
        if self.checkpointer is not None and strategy.will_accept(message):
            # Kept before the strategy sees it: a crash while the round closes loses nothing.
            try:
                self.checkpointer.save_pending(message.round, _robot_id(message), payload)
                kept = True
            except OSError as exc:
                self._fail("pending", f"could not keep an upload of the open round: {exc}")
        rejected_before = self.rejected()
        accepted_before = collector.counts[Verdict.ACCEPTED.value]
        closed_before = len(strategy.history)
        out: list[wire.Message] = []
        try:
            out = strategy.handle(message, now)
        except Exception as exc:  # the strategy counts bad input; anything else is a bug
            strategy.counts[SERVER_ERROR] += 1
            self._fail(SERVER_ERROR, f"strategy raised on {self._describe(message)}: {exc!r}")
        accepted = collector.counts[Verdict.ACCEPTED.value] > accepted_before
        if accepted:
            self._held.accepted(payload_digest, _robot_id(message), message.round)
        elif self.rejected().get(OVER_BUDGET, 0) > rejected_before.get(OVER_BUDGET, 0):
            self._held.refused_for_budget(payload_digest, _robot_id(message), message.round)
        if kept and not accepted and self.checkpointer is not None:
            self.checkpointer.discard_pending(message.round, _robot_id(message))
        self._log_new_rejections(rejected_before, topic, message, len(payload))
        self._after_strategy(out, closed_before)

    def _answer_repeat(self, robot: int, round_: int, now: float) -> None:
        """A robot sent an upload again that a round accepted: it has heard neither that its
        round is open nor that round's download (``fl_swarm_msgs_py.redelivery``)."""
        if not self._held.may_answer(robot, now, self.config.federated.resend_period_s / 2):
            return
        if round_ == self.strategy.collector.current_round:
            if self._last_status is not None:
                self._publish_payload(topics.ROUND_STATUS, self._last_status, round_)
                self.answered_repeats["status"] += 1
            return
        last = self.strategy.history[-1] if self.strategy.history else None
        download = self._last_download
        if last is None or last.round != round_ or robot not in last.contributors:
            return  # an older round: its download has been superseded
        if download is None:
            return
        header = wire.peek_header(download)
        if header.round != round_:
            return
        topic = TOPIC_BY_KIND[header.kind]
        if topic not in self._download_pubs:
            return  # chunked downloads are acknowledged and retransmitted by their transfer
        self._publish_payload(topic, download, round_)
        self.answered_repeats["download"] += 1
        self.get_logger().info(
            f"robot {robot} repeated its round-{round_} upload: download published again",
            throttle_duration_sec=REJECT_LOG_PERIOD_S,
        )

    def _repeat_status(self) -> None:
        if self._last_status is not None:
            self._publish_payload(topics.ROUND_STATUS, self._last_status, 0)

    def _warn_exhausted_once(self, message: wire.Message) -> None:
        robot = _robot_id(message)
        if robot in self._exhausted:
            return
        self._exhausted.add(robot)
        self.get_logger().warning(
            f"robot {robot} has exhausted its budget ({self.ledger.spent(robot)} B charged; "
            f"{self.strategy.last_refusal}): its uploads are refused and it is charged and sent "
            "no more downloads"
        )

    # ------------------------------------------------------------------ rounds and downloads
    def _on_poll(self) -> None:
        closed_before = len(self.strategy.history)
        out: list[wire.Message] = []
        try:
            out = self.strategy.poll(time.monotonic())
        except Exception as exc:  # e.g. an aggregation that cannot be computed
            self.strategy.counts[SERVER_ERROR] += 1
            self._fail(SERVER_ERROR, f"closing round failed: {exc!r}")
        if out or len(self.strategy.history) > closed_before:
            self._after_strategy(out, closed_before)

    def _after_strategy(self, out: Sequence[wire.Message], closed_before: int) -> None:
        """Encode ``out``, log the ledger, checkpoint a closed round, then publish."""
        encoded: list[tuple[str, bytes, int]] = []
        for message in out:
            try:
                payload = wire.encode(message, self.encoding, auth_key=self.auth_key)
            except ValueError as exc:  # e.g. a diverged network with non-finite weights
                self._fail("encode", f"not publishing {type(message).__name__}: {exc}")
                continue
            topic = TOPIC_BY_KIND[message.KIND]
            encoded.append((topic, payload, message.round))
            if topic == topics.ROUND_STATUS:
                self._last_status = payload
            else:
                self._last_download = payload
        self._append_ledger_rows()
        closed = self.strategy.history[closed_before:]
        if closed:
            self._held.closed(closed[-1].round)
            self._checkpoint()
            self._append_round_rows(closed)
        for topic, payload, round_number in encoded:
            self._publish_payload(topic, payload, round_number)
        for round_ in closed:
            sent = ", ".join(
                self._sent_text(topic, payload, number)
                for topic, payload, number in encoded
                if topic != topics.ROUND_STATUS
            )
            self.get_logger().info(
                f"round {round_.round} closed by {round_.reason.value} with "
                f"{list(round_.contributors)}, missing {list(round_.missing)}; published {sent}"
            )

    def _sent_text(self, topic: str, payload: bytes, round_: int) -> str:
        text = f"{topic} {len(payload)} B"
        if topic in self._download_pubs:
            return text
        return f"{text} to robots {list(self._download_recipients(round_))}"

    def _publish(self, messages: Sequence[wire.Message]) -> None:
        self._after_strategy(messages, len(self.strategy.history))

    def _publish_payload(self, topic: str, payload: bytes, round_: int) -> None:
        if topic in self._download_pubs:
            self._download_pubs[topic].publish(to_ros(payload))
            self.tx_bytes[topic] += len(payload)
            return
        for robot in self._download_recipients(round_):
            self._download_senders[topic, robot].send(
                payload,
                deadline_s=self.params.transfer_deadline_s,
                on_result=partial(self._on_download_result, topic, robot, round_),
            )
            self.tx_bytes[topic] += len(payload)

    def _download_recipients(self, round_: int) -> tuple[int, ...]:
        """Who a chunked download of ``round_`` goes to: the round's contributors (any other
        robot refuses it), or every robot if this run has not closed it (re-sent on resume)."""
        for closed in reversed(self.strategy.history):
            if closed.round == round_:
                return closed.contributors
        return self.strategy.robot_ids

    def _on_download_result(
        self, topic: str, robot: int, round_: int, outcome: transfer.Outcome
    ) -> None:
        self.downloads[outcome.value] += 1
        if outcome is transfer.Outcome.FAILED:
            self.get_logger().warning(
                f"download of round {round_} on {topic} to robot {robot} failed within "
                f"{self.params.transfer_deadline_s:g} s; that robot will stop waiting for it "
                f"(chunked downloads so far: {dict(self.downloads)})"
            )

    def _append_ledger_rows(self) -> None:
        if self.ledger_csv is None or len(self.ledger) == self._csv_rows:
            return
        try:
            self.ledger_csv.append(self.ledger.rows_since(self._csv_rows))
        except OSError as exc:
            self._fail("ledger_csv", f"could not append to {self.ledger_csv.path}: {exc}")
        self._csv_rows = len(self.ledger)

    def _checkpoint(self) -> None:
        if self.checkpointer is None:
            return
        try:
            self.checkpointer.save(
                self.strategy, last_download=self._last_download, last_status=self._last_status
            )
        except (OSError, CheckpointError) as exc:
            self._fail("checkpoint", f"checkpoint not written: {exc}")

    # ------------------------------------------------------------------ bookkeeping and logs
    def rejected(self) -> dict[str, int]:
        """Rejections per reason since the run started (restored counts included)."""
        return self.strategy.rejected()

    def _reject(
        self,
        reason: str,
        detail: str,
        *,
        topic: str,
        message: wire.Message | None = None,
        nbytes: int = 0,
    ) -> None:
        """Count a rejection the node decided itself (the strategy counts its own)."""
        self.strategy.counts[reason] += 1
        self._record_rejection(reason, detail, topic, message, nbytes)

    def _log_new_rejections(
        self, before: dict[str, int], topic: str, message: wire.Message, nbytes: int
    ) -> None:
        after = self.rejected()
        verdicts = {verdict.value for verdict in Verdict}
        for reason, count in after.items():
            for _ in range(count - before.get(reason, 0)):
                if reason in verdicts:
                    detail = self.strategy.collector.last_problem
                elif reason == OVER_BUDGET:
                    detail = self.strategy.last_refusal
                    self._warn_exhausted_once(message)
                elif self.strategy.name == "iddpg":
                    detail = f"iddpg has no communication: {self._describe(message)} on {topic}"
                else:
                    detail = f"{self._describe(message)} on {topic}"
                self._record_rejection(reason, detail, topic, message, nbytes)

    def _record_rejection(
        self, reason: str, detail: str, topic: str, message: wire.Message | None, nbytes: int
    ) -> None:
        total = sum(self.rejected().values())
        self.get_logger().warning(
            f"rejected ({reason}): {detail} [{total} rejected so far]",
            throttle_duration_sec=REJECT_LOG_PERIOD_S,
        )
        if self.rejections_csv is None:
            return
        row = {
            "seq": total,
            "unix_time_s": round(time.time(), 3),
            "topic": topic,
            "reason": reason,
            "robot_id": _robot_id(message) if message is not None else -1,
            "round": message.round if message is not None else -1,
            "bytes": nbytes,
            "detail": detail,
        }
        try:
            self.rejections_csv.append([row])
        except OSError as exc:
            self._fail("rejections_csv", f"could not append to {self.rejections_csv.path}: {exc}")

    def _fail(self, what: str, detail: str) -> None:
        self.failures[what] += 1
        self.get_logger().error(detail, throttle_duration_sec=ERROR_LOG_PERIOD_S)

    @staticmethod
    def _describe(message: wire.Message) -> str:
        robot = getattr(message, "robot_id", None)
        source = f" from robot {robot}" if robot is not None else ""
        return f"{message.KIND.value}{source} round {message.round}"

    def status_line(self) -> str:
        """One line: round, who uploaded, rejections, bytes."""
        collector = self.strategy.collector
        rejected = self.rejected()
        reasons = ", ".join(f"{k}={v}" for k, v in sorted(rejected.items()) if v)
        prefix = "iddpg (no communication): " if self.strategy.name == "iddpg" else ""
        age = ""
        if collector.opened_at is not None:
            age = f", open {time.monotonic() - collector.opened_at:.1f}/{collector.timeout_s:g} s"
        up = sum(int(str(row["bytes"])) for row in self.ledger.totals() if row["direction"] == "up")
        down = self.ledger.spent() - up
        failures = f"; failures {dict(self.failures)}" if self.failures else ""
        chunked = ""
        if self._download_senders:
            delivered = self.downloads[transfer.Outcome.DELIVERED.value]
            failed = self.downloads[transfer.Outcome.FAILED.value]
            chunked = f"; chunked downloads delivered {delivered}, failed {failed}"
        repeats = ""
        if self.repeats:
            repeats = (
                f"; repeated uploads {self.repeats.total()}, answered with "
                f"{dict(self.answered_repeats) or 'nothing'}"
            )
        return (
            f"{prefix}round {collector.current_round}: uploaded {sorted(collector.payloads)} "
            f"of {list(collector.expected)} (quorum {collector.quorum}{age}); closed "
            f"{collector.current_round - 1}; rejected {sum(rejected.values())} "
            f"({reasons or 'none'}); ledger up {up} B, down {down} B; "
            f"received {self.rx_bytes.total()} B, published {self.tx_bytes.total()} B{failures}"
            f"{chunked}{repeats}"
        )

    def _on_status(self) -> None:
        self.get_logger().info(self.status_line())

    def _kept_round_rows(self, run_dir: Path, restored: Restored | None) -> list[dict[str, str]]:
        """Rows of a resumed run's rounds journal for rounds its checkpoint has closed."""
        if restored is None:
            return []
        try:
            rows = read_journal(run_dir / ROUNDS_CSV, ROUND_FIELDS)
        except CheckpointError as exc:
            self.get_logger().warning(f"rounds journal not kept: {exc}")
            return []
        return [r for r in rows if r["round"].isdigit() and int(r["round"]) < restored.next_round]

    def _append_round_rows(self, closed: Sequence[Any]) -> None:
        if self.rounds_csv is None:
            return
        try:
            self.rounds_csv.append(round_row(c, self._monotonic_to_unix) for c in closed)
        except OSError as exc:
            self._fail("rounds_csv", f"could not append to {self.rounds_csv.path}: {exc}")

    def destroy_node(self) -> None:
        # After Ctrl-C the context is shut down and the node's logger cannot publish to /rosout;
        # a logger outside the node's tree still writes to the console.
        if self.context.ok():
            logger = self.get_logger()
        else:
            logger = rclpy.logging.get_logger(f"{NODE_NAME}_summary")
        logger.info(f"stopped: {self.status_line()}")
        for journal in (self.ledger_csv, self.rejections_csv, self.rounds_csv):
            if journal is not None:
                journal.close()
        super().destroy_node()


def _robot_id(message: wire.Message) -> int:
    robot = getattr(message, "robot_id", None)
    return int(robot) if robot is not None else -1


def main(args: list[str] | None = None) -> int:
    return run_node(
        AggregatorNode,
        name=NODE_NAME,
        startup_errors=(AggregatorConfigError, CheckpointError),
        args=args,
        events_executor=True,  # its 10 Hz poll timer and the uploads: cheaper wake-ups
    )


if __name__ == "__main__":
    sys.exit(main())
