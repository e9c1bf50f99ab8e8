"""Start a swarm's nodes as separate OS processes and stop them all, cleanly, together.

The launcher starts the sim node, N agent nodes and the aggregator exactly as ``ros2 run`` would,
each in its own process group with its output in a log file. If any child dies, or the user
presses Ctrl-C, every child is asked to stop (SIGINT, the signal rclpy's shutdown idiom handles),
then terminated, then killed; the kernel's parent-death signal makes children exit even if the
launcher itself is killed with SIGKILL, so no orphan keeps a DDS domain busy.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import TracebackType
from typing import IO

_PR_SET_PDEATHSIG = 1
_LIBC = ctypes.CDLL(None, use_errno=True)


def _die_with_parent() -> None:
    """Runs in the child between fork and exec: exit on SIGTERM when the launcher dies."""
    _LIBC.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


@dataclass(frozen=True)
class ProcessSpec:
    """One child process: a name for logs and errors, its argv, extra environment, log file."""

    name: str
    argv: Sequence[str]
    log_path: Path
    env: Mapping[str, str] = field(default_factory=dict)
    restart_argv: Sequence[str] | None = None
    """What to run instead if the child dies (e.g. the node with ``resume:=true``); None: a
    death is a failure."""


@dataclass
class _Child:
    spec: ProcessSpec
    process: subprocess.Popen[bytes]
    log_file: IO[bytes]


class ChildFailedError(RuntimeError):
    """A supervised child exited while the run still needed it."""

    def __init__(self, name: str, returncode: int, log_path: Path) -> None:
        self.name = name
        self.returncode = returncode
        self.log_path = log_path
        super().__init__(f"{name} exited with code {returncode}; its log: {log_path}")


class Supervisor:
    """Owns a set of child processes; use as a context manager so they always get stopped."""

    def __init__(self, *, stop_timeout_s: float = 5.0, max_restarts: int = 0) -> None:
        """``max_restarts``: how many times in all children with a ``restart_argv`` may be
        restarted after dying (0: never; a death is a failure)."""
        self._children: dict[str, _Child] = {}
        self._stop_timeout_s = stop_timeout_s
        self.max_restarts = max_restarts
        self.restarts: list[tuple[str, int]] = []
        """(name, exit code) of every restart so far."""

    def start(self, spec: ProcessSpec) -> subprocess.Popen[bytes]:
        if spec.name in self._children:
            raise ValueError(f"a child named {spec.name!r} is already running")
        return self._spawn(spec, spec.argv)

    def _spawn(self, spec: ProcessSpec, argv: Sequence[str]) -> subprocess.Popen[bytes]:
        spec.log_path.parent.mkdir(parents=True, exist_ok=True)
        log_file = open(spec.log_path, "ab")  # noqa: SIM115 - closed in stop_all()
        process = subprocess.Popen(
            list(argv),
            stdin=subprocess.DEVNULL,
            stdout=log_file,
            stderr=subprocess.STDOUT,
            env={**os.environ, **spec.env},
            start_new_session=True,  # own process group: a terminal's Ctrl-C reaches us only
            preexec_fn=_die_with_parent,
        )
        self._children[spec.name] = _Child(spec, process, log_file)
        return process

    @property
    def names(self) -> list[str]:
        return list(self._children)

    def pid(self, name: str) -> int:
        return self._children[name].process.pid

    def exited(self) -> dict[str, int]:
        """Children that have exited so far, with their return codes."""
        return {
            name: code
            for name, child in self._children.items()
            if (code := child.process.poll()) is not None
        }

    def check(self, allowed_to_exit: Sequence[str] = ()) -> None:
        """Restart a dead child that may be restarted; raise ``ChildFailedError`` for the first
        other child that exited and was not allowed to."""
        for name, code in self.exited().items():
            if name in allowed_to_exit:
                continue
            child = self._children[name]
            if child.spec.restart_argv is not None and len(self.restarts) < self.max_restarts:
                child.log_file.write(
                    f"\n[supervisor] {name} exited with code {code}; restarting it: "
                    f"{' '.join(child.spec.restart_argv)}\n".encode()
                )
                child.log_file.close()
                self.restarts.append((name, code))
                del self._children[name]
                self._spawn(child.spec, child.spec.restart_argv)
                continue
            raise ChildFailedError(name, code, child.spec.log_path)

    def wait(self, name: str, timeout_s: float | None = None) -> int:
        return self._children[name].process.wait(timeout_s)

    def stop(self, name: str) -> int | None:
        """Stop one child: SIGINT, then SIGTERM, then SIGKILL, each after the stop timeout."""
        child = self._children[name]
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            if child.process.poll() is not None:
                break
            self._signal_group(child, sig)
            try:
                child.process.wait(self._stop_timeout_s)
            except subprocess.TimeoutExpired:
                continue
        child.log_file.close()
        return child.process.poll()

    def stop_all(self) -> dict[str, int | None]:
        """Stop every child, in parallel per escalation step, and return their exit codes."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            running = [c for c in self._children.values() if c.process.poll() is None]
            if not running:
                break
            for child in running:
                self._signal_group(child, sig)
            deadline = time.monotonic() + self._stop_timeout_s
            for child in running:
                with contextlib.suppress(subprocess.TimeoutExpired):
                    child.process.wait(max(0.0, deadline - time.monotonic()))
        for child in self._children.values():
            child.log_file.close()
        return {name: child.process.poll() for name, child in self._children.items()}

    @staticmethod
    def _signal_group(child: _Child, sig: signal.Signals) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(child.process.pid, sig)

    def __enter__(self) -> Supervisor:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        traceback: TracebackType | None,
    ) -> None:
        self.stop_all()
