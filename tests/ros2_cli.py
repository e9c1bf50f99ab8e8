"""The real ROS 2 command line in tests: find it (or skip, or fail in CI), run it, clean up.

``ros2`` comes from the PATH: an apt-installed ROS 2 Jazzy, or the upstream sources
``../shared/ros2-tools/install.sh`` installs beside the PyPI-wheel ROS (.ci/run does that).
Without it the tests that need it skip and say how to get it; in CI they fail instead
(:mod:`capabilities`).

:class:`Command` runs one ``ros2`` command in its own session, as a terminal runs it, with its
output in a file, and finds every process it started through ``/proc`` (session id and parent
chain), so a test can show that none is left after Ctrl-C.
"""

from __future__ import annotations

import contextlib
import importlib.util
import os
import shutil
import signal
import subprocess
import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

import pytest

import capabilities

INSTALL_HINT = (
    "install the real ROS 2 command line with `../shared/ros2-tools/install.sh .venv/bin/python "
    ".ros2-tools` and `export PATH=$PWD/.ros2-tools/bin:$PATH "
    "PYTHONPATH=$PWD/.ros2-tools:$PYTHONPATH` (../shared/ros2-tools/README.md), or source an "
    "apt-installed ROS 2 Jazzy"
)


def _missing(problem: str) -> None:
    capabilities.missing(f"{problem}: {INSTALL_HINT}")


def require_launch_packages() -> None:
    """Skip (fail in CI) unless the ``launch`` and ``launch_ros`` Python packages import."""
    for package in ("launch", "launch_ros"):
        spec = importlib.util.find_spec(package)
        # fl_swarm_bringup/launch/ on the test path reads as a namespace package `launch`.
        if spec is None or spec.origin is None:
            _missing(f"the Python package {package!r} is not importable")


def require_ros2() -> str:
    """The path of ``ros2``; skip (fail in CI) without it or without ``launch_ros``."""
    path = shutil.which("ros2")
    if path is None:
        _missing("no `ros2` command on the PATH")
    require_launch_packages()
    assert path is not None
    return path


def ros2_environment(tmp_path: Path) -> dict[str, str]:
    """This test's environment (its isolated domain, localhost discovery) with ROS logs and
    temporary files (launch_ros' parameter files) under ``tmp_path``, and unbuffered Python."""
    return {
        **os.environ,
        "ROS_LOG_DIR": str(tmp_path / "ros_log"),
        "TMPDIR": str(tmp_path),
        "PYTHONUNBUFFERED": "1",
    }


# ------------------------------------------------------------------------------ processes
def _stat(pid: int) -> tuple[int, int, str, int] | None:
    """(parent pid, session id, state, start time) of ``pid`` from ``/proc``, None if gone."""
    try:
        text = Path(f"/proc/{pid}/stat").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    fields = text[text.rindex(")") + 2 :].split()  # after "pid (comm) "
    return int(fields[1]), int(fields[3]), fields[0], int(fields[19])


def _all_pids() -> list[int]:
    return [int(name) for name in os.listdir("/proc") if name.isdigit()]


def _command_line(pid: int) -> str:
    try:
        raw = Path(f"/proc/{pid}/cmdline").read_bytes()
    except OSError:
        return "?"
    return raw.replace(b"\0", b" ").decode(errors="replace").strip()


class Command:
    """One ``ros2 ...`` command running in its own session, its output in ``log_path``."""

    def __init__(
        self,
        argv: Sequence[str],
        log_path: Path,
        env: Mapping[str, str],
        cwd: Path | None = None,
    ) -> None:
        self.argv = list(argv)
        self.log_path = log_path
        log_path.parent.mkdir(parents=True, exist_ok=True)
        with open(log_path, "wb") as out:
            self.process = subprocess.Popen(
                self.argv, stdout=out, stderr=subprocess.STDOUT, env=dict(env),
                start_new_session=True, cwd=cwd,
            )  # fmt: skip
        self.pid = self.process.pid
        self.seen: dict[int, int] = {}
        """Every process of this command seen so far: pid → start time (pids get reused)."""

    def output(self) -> str:
        return self.log_path.read_text(errors="replace")

    def processes(self) -> dict[int, int]:
        """The live processes of this command now (its session, and descendants that left it),
        remembered in :attr:`seen`."""
        stats = {pid: stat for pid in _all_pids() if (stat := _stat(pid)) is not None}
        live = {pid for pid, (_, sid, state, _) in stats.items() if sid == self.pid}
        live = {pid for pid in live if stats[pid][2] != "Z"}
        grew = True
        while grew:  # descendants that started a session of their own
            more = {
                pid
                for pid, (ppid, _, state, _) in stats.items()
                if ppid in live and pid not in live and state != "Z"
            }
            live |= more
            grew = bool(more)
        found = {pid: stats[pid][3] for pid in live}
        self.seen.update(found)
        return found

    def left_over(self) -> list[str]:
        """Processes of this command still alive: its session's and any seen before."""
        now = self.processes()
        alive = {
            pid
            for pid, started in self.seen.items()
            if (stat := _stat(pid)) is not None and stat[3] == started and stat[2] != "Z"
        }
        return [f"{pid}: {_command_line(pid)}" for pid in sorted(alive | set(now))]

    def wait_for(self, condition: Callable[[], bool], what: str, timeout_s: float) -> None:
        """Until ``condition()`` holds; fail naming ``what`` if the command exits first or
        ``timeout_s`` (a guard against a hang, not a measurement) runs out."""
        deadline = time.monotonic() + timeout_s
        while not condition():
            self.processes()
            if self.process.poll() is not None:
                pytest.fail(
                    f"{' '.join(self.argv[:4])} exited ({self.process.returncode}) before "
                    f"{what}:\n{self.tail()}"
                )
            if time.monotonic() > deadline:
                pytest.fail(f"no {what} within {timeout_s:.0f} s:\n{self.tail()}")
            time.sleep(0.1)

    def wait_for_output(self, text: str, timeout_s: float) -> None:
        self.wait_for(lambda: text in self.output(), f"{text!r} in the output", timeout_s)

    def interrupt(self, *, whole_session: bool) -> None:
        """SIGINT: to the whole session (Ctrl-C in a terminal), or to the ``ros2`` process
        alone (``kill -INT``), which must then stop what it started."""
        self.processes()
        if whole_session:
            os.killpg(self.pid, signal.SIGINT)
        else:
            self.process.send_signal(signal.SIGINT)

    def wait(self, timeout_s: float) -> int:
        try:
            return self.process.wait(timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{' '.join(self.argv[:4])} still running {timeout_s:.0f} s after SIGINT")

    def tail(self, lines: int = 40) -> str:
        return "\n".join(self.output().splitlines()[-lines:])

    def kill(self) -> None:
        """Cleanup after a failure: SIGKILL every process of this command still alive."""
        for pid, started in {**self.seen, **self.processes()}.items():
            stat = _stat(pid)
            if stat is not None and stat[3] == started:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait()
