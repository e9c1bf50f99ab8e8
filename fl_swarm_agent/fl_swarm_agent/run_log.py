"""Append-only CSV logs of a run: one row per robot episode, one row per federated transfer.

Every row is flushed as it is written, so a crash or a ``kill -9`` loses at most the row being
written, and a resumed run appends to the same files without repeating the header.
"""

from __future__ import annotations

import csv
import dataclasses
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any, ClassVar, Generic, Protocol, TextIO, TypeVar

EPISODES_CSV = "episodes.csv"
COMMUNICATION_CSV = "communication.csv"


@dataclass(frozen=True)
class EpisodeRecord:
    """One robot's finished episode."""

    robot_id: int
    episode: int
    """0-based episode index of this robot."""
    reward: float
    """Sum of the step rewards of the episode."""
    steps: int
    """Control steps taken."""
    outcome: str
    """``goal``, ``collision`` or ``timeout``."""
    sim_time_s: float
    """Simulated (or, on hardware, wall) seconds the episode lasted."""
    wall_time_s: float
    """Wall-clock seconds since the run started, when the episode ended."""
    bytes_sent: int
    """Cumulative federated bytes this robot has sent, at the end of the episode."""
    bytes_received: int
    """Cumulative federated bytes this robot has received, at the end of the episode."""


@dataclass(frozen=True)
class TransferRecord:
    """One federated message, charged its exact encoded size."""

    wall_time_s: float
    robot_id: int
    """The robot that sent (direction ``up``) or received (``down``) it."""
    direction: str
    """``up`` (robot → server) or ``down`` (server → robot)."""
    kind: str
    """Wire message kind, e.g. ``model_upload``."""
    round: int
    bytes: int


class _Dataclass(Protocol):
    __dataclass_fields__: ClassVar[dict[str, dataclasses.Field[Any]]]


RecordT = TypeVar("RecordT", bound=_Dataclass)
"""Any flat dataclass of int, float and str fields is a CSV record."""


class CsvLog(Generic[RecordT]):
    """An append-only CSV of one record type; the header is written once per file."""

    def __init__(self, path: Path, record_type: type[RecordT]) -> None:
        self.path = path
        self._fields = [f.name for f in dataclasses.fields(record_type)]
        path.parent.mkdir(parents=True, exist_ok=True)
        is_new = not path.exists() or path.stat().st_size == 0
        self._file: TextIO = open(path, "a", newline="")  # noqa: SIM115 - closed in close()
        self._writer = csv.DictWriter(self._file, fieldnames=self._fields)
        if is_new:
            self._writer.writeheader()
            self._file.flush()

    def write(self, record: RecordT) -> None:
        self._writer.writerow(dataclasses.asdict(record))
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> CsvLog[RecordT]:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.close()


def _convert(record_type: type[RecordT], row: dict[str, str]) -> RecordT:
    values: dict[str, Any] = {}
    for f in dataclasses.fields(record_type):
        raw = row[f.name]
        values[f.name] = int(raw) if f.type == "int" else float(raw) if f.type == "float" else raw
    return record_type(**values)


def read_records(path: Path, record_type: type[RecordT]) -> Iterator[RecordT]:
    """The records of one CSV log, typed; a torn last line (a crash mid-write) is skipped."""
    with open(path, newline="") as file:
        for row in csv.DictReader(file):
            if None in row.values() or None in row:
                continue
            yield _convert(record_type, row)
