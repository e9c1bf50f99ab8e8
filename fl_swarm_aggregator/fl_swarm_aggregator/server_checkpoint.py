"""Checkpoints of the aggregator's server state: atomic, pickle-free, resumable.

What the server needs to go on after a restart, as of its last closed round:

- the round it collects next, the collector's verdict counts and the strategy's own rejection
  counts (wire errors, wrong kinds, refused over-budget uploads);
- the byte ledger, every charged row, so totals and the budget carry on;
- SNDDPG: the server learner (networks, targets, optimisers, counters, RNG states) with the
  shared memory it samples from (its replay), through ``DDPGAgent.save`` / ``DDPGAgent.load``;
- SEDDPG: the shared memory and the sampling RNG;
- the last download and the last round status as the exact wire bytes that went out, so a
  restarted node re-publishes them (transient local) to robots still waiting for them.

Uploads accepted for the round being collected are kept in ``pending/`` as their wire bytes
(written before the strategy sees them, dropped once their round is checkpointed), so a restart
in the middle of a round offers them again instead of losing them.

What happened after the checkpoint is recovered from two journals in the run directory, CSV
files flushed row by row (a crash loses at most the line being written, which is skipped):
``server_ledger.csv`` (every charge, the columns of ``CommLedger.write_csv``) and
``rejections.csv`` (every rejection, numbered). :meth:`ServerCheckpointer.load` takes the rows
after the checkpoint's own: charges of uploads refused or kept since, and the rejections
counted since. A kept upload whose charge never reached the journal is marked uncharged.

Layout of a checkpoint directory (the node uses ``<run_dir>/aggregator``)::

    latest.json                          {"format", "version", "checkpoint": "round_000007"}
    round_000007/state.json              JSON: all of the above except tensors and payloads
    round_000007/shared_memory.safetensors    SEDDPG only
    round_000007/learner/                SNDDPG only (fl_swarm_agent.checkpoint format)
    round_000007/download.flsw           wire payload (framed JSON header + safetensors)
    round_000007/status.flsw             wire payload
    pending/round_000008_robot_2.flsw    wire payload

A checkpoint is written into ``round_000007.partial/``, renamed to ``round_000007/``, and
committed by replacing ``latest.json`` (``os.replace``), every file fsync'ed first
(:class:`fl_swarm_agent.durable.CommittedDirectories`): a crash at any moment leaves the
previous or the new checkpoint, never a torn one. Tensors are stored with
safetensors and everything else as JSON; nothing is ever unpickled. The newest ``keep``
checkpoints stay on disk.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import json
import re
import time
from collections import Counter, defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final, TextIO

import safetensors.numpy

from fl_swarm_agent.budget import CommLedger, LedgerRow
from fl_swarm_agent.config import to_dict
from fl_swarm_agent.durable import CommittedDirectories, write_atomic
from fl_swarm_aggregator.rounds import ClosedRound, Verdict
from fl_swarm_aggregator.strategies import SEDDPGServer, ServerStrategy, SNDDPGServer
from fl_swarm_msgs_py.wire import ExperienceUpload, ModelUpload, WireFormatError, decode

FORMAT_NAME: Final = "fl_swarm_aggregator.server_checkpoint"
FORMAT_VERSION: Final = 1
STATE_FILE: Final = "state.json"
SHARED_MEMORY_FILE: Final = "shared_memory.safetensors"
LEARNER_DIR: Final = "learner"
DOWNLOAD_FILE: Final = "download.flsw"
STATUS_FILE: Final = "status.flsw"
PENDING_DIR: Final = "pending"

_CHECKPOINT_PATTERN = re.compile(r"round_(\d{6,})")
_PENDING_PATTERN = re.compile(r"round_(\d{6,})_robot_(\d+)\.flsw")


class CheckpointError(ValueError):
    """A server checkpoint is missing, of another format, torn, or does not fit this server."""


def checkpoint_name(last_closed_round: int) -> str:
    """The name of the checkpoint taken after ``last_closed_round``: ``round_000007``."""
    return f"round_{last_closed_round:06d}"


def pending_name(round_: int, robot_id: int) -> str:
    """The file of robot ``robot_id``'s accepted upload for the open round ``round_``."""
    return f"round_{round_:06d}_robot_{robot_id}.flsw"


# ---------------------------------------------------------------------------------------------
# The ledger: restorable from its rows, and written to CSV row by row.


def _typed_row(row: Mapping[str, object]) -> LedgerRow:
    values: dict[str, Any] = {}
    for f in dataclasses.fields(LedgerRow):
        value = row.get(f.name)
        wanted = str if f.name in ("direction", "strategy", "kind", "encoding") else int
        if isinstance(value, bool) or not isinstance(value, wanted):
            raise CheckpointError(f"ledger row {dict(row)}: {f.name} is not a {wanted.__name__}")
        values[f.name] = value
    if values["direction"] not in ("up", "down"):
        raise CheckpointError(f"ledger row {dict(row)}: direction must be 'up' or 'down'")
    return LedgerRow(**values)


class ServerLedger(CommLedger):
    """A :class:`CommLedger` that a checkpoint can restore and that says which rows are new."""

    def __len__(self) -> int:
        return len(self._rows)

    def rows_since(self, start: int) -> list[dict[str, object]]:
        """The rows charged after the first ``start`` (as :meth:`rows` gives them)."""
        return [dataclasses.asdict(row) for row in self._rows[start:]]

    def load_rows(self, rows: Iterable[Mapping[str, object]]) -> None:
        """Replace the content with ``rows`` (from :meth:`rows`); cumulative columns must add up."""
        restored = [_typed_row(row) for row in rows]
        per_robot: defaultdict[int, int] = defaultdict(int)
        total = 0
        for index, row in enumerate(restored):
            per_robot[row.robot_id] += row.bytes
            total += row.bytes
            if (row.seq, row.robot_cumulative, row.total_cumulative) != (
                index,
                per_robot[row.robot_id],
                total,
            ):
                raise CheckpointError(f"ledger row {index} does not add up: {row}")
        self._rows = restored
        self._per_robot = per_robot
        self._total = total


class CsvJournal:
    """An append-only CSV journal: every :meth:`append` is flushed, so a crash loses at most the
    line being written.

    Opening writes the file anew (atomically) with ``rows``, what is kept of it (the journal as
    recovered, or nothing for a fresh run), so a torn last line never prefixes a new one.
    """

    def __init__(
        self, path: Path, fields: Sequence[str], rows: Iterable[Mapping[str, object]] = ()
    ) -> None:
        self.path = path
        self.fields = tuple(fields)
        path.parent.mkdir(parents=True, exist_ok=True)
        text = io.StringIO()
        writer = csv.DictWriter(text, fieldnames=self.fields)
        writer.writeheader()
        writer.writerows(rows)
        write_atomic(path, text.getvalue().encode("utf-8"))
        self._file: TextIO = open(path, "a", newline="", encoding="utf-8")  # noqa: SIM115
        self._writer = csv.DictWriter(self._file, fieldnames=self.fields)

    def append(self, rows: Iterable[Mapping[str, object]]) -> None:
        for row in rows:
            self._writer.writerow(row)
        self._file.flush()

    def close(self) -> None:
        self._file.close()


def read_journal(path: Path, fields: Sequence[str]) -> list[dict[str, str]]:
    """The rows of a :class:`CsvJournal` (strings); a torn last line is left out; [] if none."""
    try:
        with open(path, newline="", encoding="utf-8") as stream:
            reader = csv.DictReader(stream)
            if reader.fieldnames is None:
                return []
            if tuple(reader.fieldnames) != tuple(fields):
                raise CheckpointError(f"{path} has columns {reader.fieldnames}, not {list(fields)}")
            rows = list(reader)
    except FileNotFoundError:
        return []
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise CheckpointError(f"{path} is unreadable: {exc}") from exc
    if rows and (None in rows[-1] or None in rows[-1].values()):
        rows.pop()  # the line a crash tore
    return rows


LEDGER_CSV: Final = "server_ledger.csv"
"""Journal of the server's ledger in the run directory: one row per charged message."""
LEDGER_FIELDS: Final = tuple(f.name for f in dataclasses.fields(LedgerRow))
"""Columns of :data:`LEDGER_CSV`, the same as ``CommLedger.write_csv``."""
REJECTIONS_CSV: Final = "rejections.csv"
"""Journal of rejections in the run directory: one row per rejected message."""
REJECTION_FIELDS: Final = (
    "seq",
    "unix_time_s",
    "topic",
    "reason",
    "robot_id",
    "round",
    "bytes",
    "detail",
)
"""Columns of :data:`REJECTIONS_CSV`; ``seq`` counts every rejection since the run started, and
``robot_id`` / ``round`` are -1 when the payload did not say."""

ROUNDS_CSV: Final = "rounds.csv"
"""Journal of closed rounds in the run directory: who made each round and how long it took."""
ROUND_FIELDS: Final = (
    "round",
    "reason",
    "contributors",
    "missing",
    "opened_unix_s",
    "closed_unix_s",
    "open_s",
    "arrivals_s",
)
"""Columns of :data:`ROUNDS_CSV`: robot lists are space-separated ids; ``open_s`` is from the
first accepted upload to the close; ``arrivals_s`` is ``robot:seconds`` after the first
accepted upload, space-separated, in arrival order."""


def round_row(closed: ClosedRound[Any], to_unix: float) -> dict[str, object]:
    """The :data:`ROUNDS_CSV` row of ``closed``; ``to_unix`` turns its clock into Unix time."""
    opened = closed.opened_at if closed.opened_at is not None else closed.closed_at
    arrivals = sorted(closed.arrived_at.items(), key=lambda item: item[1])
    return {
        "round": closed.round,
        "reason": closed.reason.value,
        "contributors": " ".join(str(r) for r in closed.contributors),
        "missing": " ".join(str(r) for r in closed.missing),
        "opened_unix_s": round(opened + to_unix, 3),
        "closed_unix_s": round(closed.closed_at + to_unix, 3),
        "open_s": round(closed.closed_at - opened, 3),
        "arrivals_s": " ".join(f"{robot}:{at - opened:.3f}" for robot, at in arrivals),
    }


_LEDGER_TEXT_FIELDS: Final = frozenset({"direction", "strategy", "kind", "encoding"})


def ledger_row_from_text(row: Mapping[str, str]) -> dict[str, object]:
    """A :data:`LEDGER_CSV` row (strings) as :meth:`CommLedger.rows` gives it (ints)."""
    try:
        return {
            name: row[name] if name in _LEDGER_TEXT_FIELDS else int(row[name])
            for name in LEDGER_FIELDS
        }
    except (KeyError, ValueError) as exc:
        raise CheckpointError(f"ledger journal row {dict(row)} is malformed: {exc}") from exc


# ---------------------------------------------------------------------------------------------
# Checkpoints.


@dataclass(frozen=True)
class PendingUpload:
    """An upload accepted for the open round before a restart, to be offered again."""

    message: ModelUpload | ExperienceUpload
    payload: bytes
    """Its wire bytes, as received."""
    charged: bool
    """Whether the ledger journal holds its charge (a crash may have come in between)."""


@dataclass(frozen=True)
class Restored:
    """What :meth:`ServerCheckpointer.load` gives back besides the restored strategy."""

    name: str
    """The checkpoint loaded, e.g. ``round_000007``."""
    next_round: int
    """The round the server collects now."""
    last_download: bytes | None
    """Wire bytes of the last download published before the checkpoint (None if none)."""
    last_status: bytes | None
    """Wire bytes of the last round status published before the checkpoint."""
    pending: tuple[PendingUpload, ...]
    """Uploads accepted for ``next_round`` before the restart, by robot id."""
    ledger_rows: tuple[dict[str, object], ...]
    """The ledger's rows as restored (checkpoint and journal), to rewrite the journal with."""
    recovered_charges: int
    """Ledger rows taken from the journal after the checkpoint's own."""
    recovered_rejections: int
    """Rejections taken from the journal after the checkpoint's count."""
    journal_problems: tuple[str, ...] = ()
    """Why (part of) a journal was not used, for a warning; empty if all went well."""


def _counts(value: object, what: str) -> Counter[str]:
    if not isinstance(value, Mapping) or not all(
        isinstance(k, str) and isinstance(v, int) and not isinstance(v, bool)
        for k, v in value.items()
    ):
        raise CheckpointError(f"{what} must map str to int, got {value!r}")
    return Counter(value)


class ServerCheckpointer:
    """Saves and restores a :class:`ServerStrategy` in ``directory`` (see the module docstring).

    ``keep``: how many committed checkpoints stay on disk (the newest; at least 1).
    """

    def __init__(self, directory: Path, *, keep: int = 2) -> None:
        if keep < 1:
            raise ValueError(f"keep must be >= 1, got {keep}")
        self.directory = Path(directory)
        self.keep = keep
        self._committed = CommittedDirectories(
            self.directory,
            format_name=FORMAT_NAME,
            version=FORMAT_VERSION,
            key="checkpoint",
            pattern=_CHECKPOINT_PATTERN,
            error=CheckpointError,
        )

    # -- committed checkpoints -----------------------------------------------------------------

    def latest(self) -> str | None:
        """The name of the committed checkpoint, or None if there is none."""
        return self._committed.latest()

    def save(
        self,
        strategy: ServerStrategy,
        *,
        last_download: bytes | None = None,
        last_status: bytes | None = None,
    ) -> Path:
        """Checkpoint ``strategy`` between rounds and commit it; returns its directory.

        Call it right after a round closed (the collector holds no payloads then). Pending
        uploads of rounds up to the closed one are removed after the commit.
        """
        collector = strategy.collector
        if collector.payloads:
            raise CheckpointError(
                f"round {collector.current_round} is open with uploads from "
                f"{sorted(collector.payloads)}: checkpoint between rounds"
            )
        closed = collector.current_round - 1
        name = checkpoint_name(closed)
        if name == self.latest():
            raise CheckpointError(
                f"{self.directory / name} is the committed checkpoint; refusing to overwrite it"
            )
        final = self._committed.commit(
            name, lambda staging: self._write(staging, strategy, last_download, last_status)
        )
        self._committed.prune(self.keep)
        self._drop_pending(lambda round_: round_ <= closed)
        return final

    @staticmethod
    def _write(
        staging: Path,
        strategy: ServerStrategy,
        last_download: bytes | None,
        last_status: bytes | None,
    ) -> None:
        """Everything of a checkpoint of ``strategy`` into the new directory ``staging``."""
        ledger = strategy.ledger
        state: dict[str, Any] = {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "saved_at_unix_s": time.time(),
            "strategy": strategy.name,
            "robot_ids": list(strategy.robot_ids),
            "config": to_dict(strategy.config),
            "collector": strategy.collector.state_dict(),
            "counts": dict(strategy.counts),
            "rejections_total": sum(strategy.rejected().values()),
            "ledger": None if ledger is None else ledger.rows(),
            "shared_memory": None,
            "rng": None,
            "files": {
                "download": DOWNLOAD_FILE if last_download is not None else None,
                "status": STATUS_FILE if last_status is not None else None,
            },
        }
        if isinstance(strategy, SEDDPGServer):
            safetensors.numpy.save_file(  # type: ignore[no-untyped-call]
                strategy.shared_memory.state_arrays(), str(staging / SHARED_MEMORY_FILE)
            )
            state["shared_memory"] = strategy.shared_memory.state_counters()
            state["rng"] = strategy.rng.bit_generator.state
        if isinstance(strategy, SNDDPGServer):
            strategy.learner.save(str(staging / LEARNER_DIR), include_replay=True)
        if last_download is not None:
            (staging / DOWNLOAD_FILE).write_bytes(last_download)
        if last_status is not None:
            (staging / STATUS_FILE).write_bytes(last_status)
        (staging / STATE_FILE).write_text(json.dumps(state, indent=1), encoding="utf-8")

    def load(
        self,
        strategy: ServerStrategy,
        *,
        ledger_journal: Sequence[Mapping[str, str]] = (),
        rejection_journal: Sequence[Mapping[str, str]] = (),
    ) -> Restored:
        """Restore ``strategy`` (freshly built from the same configuration) from the committed
        checkpoint and the journals' rows after it (:func:`read_journal` of :data:`LEDGER_CSV`
        and :data:`REJECTIONS_CSV`); raises :class:`CheckpointError` if there is no checkpoint
        or it does not fit. A journal that disagrees with the checkpoint is not used (see
        :attr:`Restored.journal_problems`)."""
        name = self.latest()
        if name is None:
            raise CheckpointError(f"no committed checkpoint in {self.directory}")
        path = self.directory / name
        try:
            state = json.loads((path / STATE_FILE).read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise CheckpointError(f"{path / STATE_FILE} is unreadable: {exc}") from exc
        try:
            self._restore(strategy, path, state)
            files = state["files"]
            total = state["rejections_total"]
        except CheckpointError:
            raise
        except (KeyError, TypeError, ValueError, OSError) as exc:
            raise CheckpointError(f"{path} does not restore: {exc!r}") from exc
        last_download = self._payload(path, files.get("download"))
        last_status = self._payload(path, files.get("status"))
        problems: list[str] = []
        tail = self._ledger_tail(strategy, state["ledger"] or [], ledger_journal, problems)
        recovered = self._replay_rejections(strategy, total, rejection_journal, problems)
        current = strategy.collector.current_round
        self._drop_pending(lambda round_: round_ != current)
        pending = []
        for _, robot_id, payload in self._pending():
            try:
                message = decode(payload)
            except WireFormatError as exc:
                problems.append(f"kept upload of robot {robot_id} dropped: {exc}")
                self.discard_pending(current, robot_id)
                continue
            if not isinstance(message, ModelUpload | ExperienceUpload):
                problems.append(f"kept upload of robot {robot_id} is a {message.KIND.value}")
                self.discard_pending(current, robot_id)
                continue
            charged = any(
                row["robot_id"] == message.robot_id
                and row["direction"] == "up"
                and row["round"] == message.round
                and row["kind"] == message.KIND.value
                for row in tail
            )
            pending.append(PendingUpload(message=message, payload=payload, charged=charged))
        ledger = strategy.ledger
        return Restored(
            name=name,
            next_round=current,
            last_download=last_download,
            last_status=last_status,
            pending=tuple(pending),
            ledger_rows=tuple(ledger.rows()) if ledger is not None else (),
            recovered_charges=len(tail),
            recovered_rejections=recovered,
            journal_problems=tuple(problems),
        )

    @staticmethod
    def _ledger_tail(
        strategy: ServerStrategy,
        saved: Sequence[Mapping[str, object]],
        journal: Sequence[Mapping[str, str]],
        problems: list[str],
    ) -> list[dict[str, object]]:
        """Load the journal's rows after the checkpoint's into the ledger; returns them."""
        ledger = strategy.ledger
        if ledger is None or not journal:
            return []
        assert isinstance(ledger, ServerLedger)
        try:
            rows = [ledger_row_from_text(row) for row in journal]
        except CheckpointError as exc:
            problems.append(str(exc))
            return []
        if rows[: len(saved)] != [dict(row) for row in saved]:
            problems.append(
                f"the ledger journal ({len(rows)} rows) does not start with the checkpoint's "
                f"{len(saved)} rows; using the checkpoint's only"
            )
            return []
        tail = rows[len(saved) :]
        try:
            ledger.load_rows([*saved, *tail])
        except CheckpointError as exc:
            ledger.load_rows(saved)
            problems.append(f"the ledger journal after the checkpoint is not used: {exc}")
            return []
        return tail

    @staticmethod
    def _replay_rejections(
        strategy: ServerStrategy,
        total: int,
        journal: Sequence[Mapping[str, str]],
        problems: list[str],
    ) -> int:
        """Count the journal's rejections numbered after ``total``; returns how many."""
        try:
            later = [row for row in journal if int(row["seq"]) > total]
        except (KeyError, ValueError) as exc:
            problems.append(f"the rejection journal is not used: {exc!r}")
            return 0
        verdicts = {verdict.value for verdict in Verdict}
        for row in later:
            reason = row["reason"]
            counter = strategy.collector.counts if reason in verdicts else strategy.counts
            counter[reason] += 1
        return len(later)

    def _restore(self, strategy: ServerStrategy, path: Path, state: Mapping[str, Any]) -> None:
        if state.get("format") != FORMAT_NAME or state.get("version") != FORMAT_VERSION:
            raise CheckpointError(
                f"{path}: format {state.get('format')!r} v{state.get('version')}, "
                f"expected {FORMAT_NAME!r} v{FORMAT_VERSION}"
            )
        mismatches = []
        if state["strategy"] != strategy.name:
            mismatches.append(f"strategy {state['strategy']!r}, this server {strategy.name!r}")
        if tuple(state["robot_ids"]) != tuple(strategy.robot_ids):
            ours = list(strategy.robot_ids)
            mismatches.append(f"robots {state['robot_ids']}, this server {ours}")
        network = to_dict(strategy.config.network)
        if state["config"]["network"] != network:
            mismatches.append(f"network {state['config']['network']}, this server {network}")
        if mismatches:
            raise CheckpointError(f"{path} was written by another setup: {'; '.join(mismatches)}")
        strategy.collector.load_state_dict(state["collector"])
        strategy.counts = _counts(state["counts"], "counts")
        rows = state["ledger"]
        if strategy.ledger is not None:
            if not isinstance(strategy.ledger, ServerLedger):
                raise CheckpointError("restoring a ledger needs a ServerLedger")
            strategy.ledger.load_rows(rows or [])
        if isinstance(strategy, SEDDPGServer):
            arrays = safetensors.numpy.load_file(str(path / SHARED_MEMORY_FILE))  # type: ignore[no-untyped-call]
            strategy.shared_memory.load_state(arrays, state["shared_memory"])
            strategy.rng.bit_generator.state = state["rng"]
        if isinstance(strategy, SNDDPGServer):
            strategy.learner.load(str(path / LEARNER_DIR))

    @staticmethod
    def _payload(path: Path, file_name: object) -> bytes | None:
        if file_name is None:
            return None
        if file_name not in (DOWNLOAD_FILE, STATUS_FILE):
            raise CheckpointError(f"{path}: unexpected payload file {file_name!r}")
        try:
            data = (path / str(file_name)).read_bytes()
            decode(data)
        except (OSError, WireFormatError) as exc:
            raise CheckpointError(f"{path / str(file_name)}: {exc}") from exc
        return data

    # -- uploads of the open round -------------------------------------------------------------

    def save_pending(self, round_: int, robot_id: int, payload: bytes) -> Path:
        """Keep robot ``robot_id``'s upload for the open round ``round_`` until it closes."""
        directory = self.directory / PENDING_DIR
        directory.mkdir(parents=True, exist_ok=True)
        path = directory / pending_name(round_, robot_id)
        write_atomic(path, payload)
        return path

    def discard_pending(self, round_: int, robot_id: int) -> None:
        """Forget an upload :meth:`save_pending` kept (the strategy refused it after all)."""
        (self.directory / PENDING_DIR / pending_name(round_, robot_id)).unlink(missing_ok=True)

    def _pending(self) -> list[tuple[int, int, bytes]]:
        directory = self.directory / PENDING_DIR
        if not directory.is_dir():
            return []
        found = []
        for path in sorted(directory.iterdir()):
            match = _PENDING_PATTERN.fullmatch(path.name)
            if match:
                found.append((int(match[1]), int(match[2]), path.read_bytes()))
        return sorted(found, key=lambda item: (item[0], item[1]))

    def _drop_pending(self, condition: Callable[[int], bool]) -> None:
        directory = self.directory / PENDING_DIR
        if not directory.is_dir():
            return
        for path in directory.iterdir():
            match = _PENDING_PATTERN.fullmatch(path.name)
            if match is None or condition(int(match[1])):
                path.unlink(missing_ok=True)
