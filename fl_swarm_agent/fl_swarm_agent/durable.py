"""Crash-safe files: atomic replacement, and directories committed through a pointer.

One writer for the server's checkpoints (:mod:`fl_swarm_aggregator.server_checkpoint`) and the
in-process runner's snapshots (:mod:`fl_swarm_bringup.snapshot`); it lives in the learning
library, the lowest layer that writes checkpoints, so both can import it.

A directory ``<name>`` of :class:`CommittedDirectories` is written into ``<name>.partial/``,
every file and directory in it fsync'ed, renamed to ``<name>/`` and committed by replacing
``latest.json`` (``{"format", "version", <key>: <name>}``) atomically: a crash at any moment
leaves the previous or the new directory committed, never a torn one.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Final

LATEST_FILE: Final = "latest.json"
"""The pointer naming the committed directory."""
PARTIAL_SUFFIX: Final = ".partial"
"""Suffix of a directory being written (or left by a crash before its commit)."""


def _fsync_directory(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_file(path: Path) -> None:
    with open(path, "rb") as stream:
        os.fsync(stream.fileno())


def fsync_tree(root: Path) -> None:
    """Flush every file and directory under ``root``, and ``root`` itself (before a pointer
    names it, so a power cut cannot leave a committed directory torn)."""
    for path in sorted(root.rglob("*")):
        if path.is_file():
            _fsync_file(path)
        else:
            _fsync_directory(path)
    _fsync_directory(root)


def write_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a fsync'ed temporary file and ``os.replace``."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as stream:
        stream.write(data)
        stream.flush()
        os.fsync(stream.fileno())
    os.replace(tmp, path)
    _fsync_directory(path.parent)


def read_pointer(
    path: Path,
    *,
    format_name: str,
    version: int,
    key: str,
    error: type[ValueError],
    pattern: re.Pattern[str] | None = None,
) -> str | None:
    """The name a ``latest.json`` pointer commits (``{"format", "version", key: name}``), or
    None if there is no pointer; ``error`` if it is unreadable or of another format."""
    try:
        pointer = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, ValueError) as exc:
        raise error(f"{path} is unreadable: {exc}") from exc
    if (
        not isinstance(pointer, dict)
        or pointer.get("format") != format_name
        or pointer.get("version") != version
        or not isinstance(pointer.get(key), str)
        or (pattern is not None and not pattern.fullmatch(pointer[key]))
    ):
        raise error(f"{path} is not a {format_name} v{version} pointer: {pointer!r}")
    name: str = pointer[key]
    return name


@dataclass(frozen=True)
class CommittedDirectories:
    """Directories of one format under ``root``, the committed one named by
    ``root/latest.json`` (see the module docstring)."""

    root: Path
    format_name: str
    version: int
    key: str
    """The pointer's field that names the committed directory, e.g. ``"checkpoint"``."""
    pattern: re.Pattern[str]
    """What the name of one of these directories looks like."""
    error: type[ValueError]
    """Raised for a pointer that is unreadable or of another format."""

    def latest(self) -> str | None:
        """The name of the committed directory, or None if none was committed."""
        return read_pointer(
            self.root / LATEST_FILE,
            format_name=self.format_name,
            version=self.version,
            key=self.key,
            error=self.error,
            pattern=self.pattern,
        )

    def commit(self, name: str, write: Callable[[Path], None]) -> Path:
        """Fill a new directory ``name`` with ``write(directory)``, flush it and commit it;
        returns it. A ``name`` left by an attempt that crashed before its commit is replaced;
        the caller never passes the committed name."""
        if not self.pattern.fullmatch(name):
            raise ValueError(f"{name!r} is not a name of {self.format_name}")
        self.root.mkdir(parents=True, exist_ok=True)
        staging = self.root / (name + PARTIAL_SUFFIX)
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
        write(staging)
        fsync_tree(staging)
        final = self.root / name
        if final.exists():  # a torn attempt from before a restart, never the committed one
            shutil.rmtree(final)
        os.replace(staging, final)
        _fsync_directory(self.root)
        pointer = {"format": self.format_name, "version": self.version, self.key: name}
        write_atomic(self.root / LATEST_FILE, json.dumps(pointer).encode("utf-8"))
        return final

    def prune(self, keep: int) -> None:
        """Keep the committed directory and the newest ``keep - 1`` others (by name); remove
        the rest and whatever attempts that crashed before their commit left."""
        if keep < 1:
            raise ValueError(f"keep must be >= 1, got {keep}")
        committed = self.latest()
        names = sorted(
            path.name
            for path in self.root.iterdir()
            if path.is_dir() and self.pattern.fullmatch(path.name) and path.name != committed
        )
        doomed = names[: max(len(names) - (keep - 1), 0)]
        doomed += [p.name for p in self.root.iterdir() if p.name.endswith(PARTIAL_SUFFIX)]
        for name in doomed:
            shutil.rmtree(self.root / name, ignore_errors=True)
