"""Progress of long work, drawn by tqdm: a bar on a terminal, plain lines in a log file.

On a terminal tqdm redraws one line in place. When the output is not a terminal (a log file,
CI), a bar redrawn with carriage returns is unreadable, so the same numbers go out as plain
lines: whenever something changed and at least ``PLAIN_EVERY_S`` passed, and every
``PLAIN_EVERY_S`` even when nothing changed, so a log shows that the work is alive.
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TextIO

from tqdm import tqdm

from fl_swarm_agent.run_log import EpisodeRecord

PLAIN_EVERY_S = 30.0
"""Longest silence of a progress display whose output is not a terminal."""


def clock(seconds: float) -> str:
    """``mm:ss`` or ``h:mm:ss``; ``--:--`` for an unknown (non-finite) duration."""
    if not math.isfinite(seconds):
        return "--:--"
    return str(tqdm.format_interval(seconds))


def _is_terminal(stream: TextIO) -> bool:
    return bool(getattr(stream, "isatty", lambda: False)())


class LiveMetrics:
    """Rolling numbers for the progress bar, fed one finished episode at a time."""

    def __init__(self, window: int = 20) -> None:
        self.window = window
        self.rewards: list[float] = []
        self.successes: list[bool] = []
        self._bytes_by_robot: dict[int, int] = {}

    def add(self, record: EpisodeRecord) -> None:
        self.rewards.append(record.reward)
        self.successes.append(record.outcome == "goal")
        # Each record carries its robot's cumulative federated bytes.
        self._bytes_by_robot[record.robot_id] = record.bytes_sent + record.bytes_received

    @property
    def megabytes(self) -> float:
        return sum(self._bytes_by_robot.values()) / 1e6

    @property
    def average_reward(self) -> float:
        tail = self.rewards[-self.window :]
        return sum(tail) / len(tail) if tail else math.nan

    @property
    def success(self) -> float:
        tail = self.successes[-self.window :]
        return sum(tail) / len(tail) if tail else 0.0


class Progress:
    """All robots' episodes of a training run: done/total, reward, success, MB and ETA."""

    def __init__(
        self, total: int, *, stream: TextIO | None = None, plain_every_s: float = PLAIN_EVERY_S
    ) -> None:
        self.stream = stream or sys.stderr
        self.tty = _is_terminal(self.stream)
        self.plain_every_s = plain_every_s
        self.total = max(1, total)
        self._bar = tqdm(
            total=self.total,
            unit="ep",
            desc="episodes",
            file=self.stream,
            dynamic_ncols=True,
            disable=not self.tty,
            mininterval=0.5,
        )
        self._started = time.monotonic()
        self._last_plain = -math.inf
        self._last_done = -1

    def update(
        self,
        done: int,
        average_reward: float,
        success: float,
        megabytes: float,
        force: bool = False,
    ) -> None:
        postfix = (
            f"avg reward {average_reward:.1f}, success {100 * success:.0f}%, {megabytes:.2f} MB"
        )
        if self.tty:
            self._bar.n = min(done, self.total)
            self._bar.set_postfix_str(postfix, refresh=False)
            if force:
                self._bar.refresh()
            else:
                self._bar.update(0)  # redraws at most every mininterval
            return
        now = time.monotonic()
        changed = done != self._last_done
        quiet = now - self._last_plain
        if force or quiet >= self.plain_every_s or (changed and quiet >= self.plain_every_s / 3):
            meter = tqdm.format_meter(
                min(done, self.total),
                self.total,
                now - self._started,
                unit="ep",
                prefix="episodes",
                postfix=postfix,
                ncols=100,
            )
            print(f"fl-swarm: {meter}", file=self.stream, flush=True)
            self._last_plain, self._last_done = now, done

    def note(self, text: str) -> None:
        """A line of its own (an event), without breaking the bar."""
        tqdm.write(f"fl-swarm: {text}", file=self.stream)

    def close(self) -> None:
        self._bar.close()


@dataclass
class RunStatus:
    """What the experiment's display shows of one run."""

    name: str
    state: str
    episodes_done: int = 0
    episodes_total: int = 0
    started: float | None = None
    finished: float | None = None
    note: str = ""

    def elapsed(self, now: float) -> float | None:
        if self.started is None:
            return None
        return (self.finished if self.finished is not None else now) - self.started


def status_lines(statuses: Sequence[RunStatus], now: float, started: float) -> list[str]:
    """One header line and one line per run: state, episodes done/total, elapsed."""
    counts = {s: sum(r.state == s for r in statuses) for s in ("done", "running", "failed")}
    finished = counts["done"] + sum(r.state == "skipped" for r in statuses)
    header = (
        f"experiment: {finished}/{len(statuses)} done, {counts['running']} running, "
        f"{counts['failed']} failed, {clock(now - started)} elapsed"
    )
    width = max((len(s.name) for s in statuses), default=4)
    lines = [header]
    for s in statuses:
        elapsed = s.elapsed(now)
        lines.append(
            f"  {s.name:<{width}}  {s.state:<10} {s.episodes_done:>5}/{s.episodes_total:<5} "
            f"episodes  {clock(elapsed) if elapsed is not None else '--:--':>8}"
            + (f"  {s.note}" if s.note else "")
        )
    return lines


class ExperimentProgress:
    """Every run of an experiment: one overall tqdm bar over all runs' episodes on a terminal,
    with a line per run whenever one changes state; without a terminal, the whole status block
    as plain lines when a run changes state and at least every ``plain_every_s``."""

    def __init__(self, stream: TextIO, *, plain_every_s: float = PLAIN_EVERY_S) -> None:
        self.stream = stream
        self.tty = _is_terminal(stream)
        self.plain_every_s = plain_every_s
        self._bar: tqdm[None] | None = None
        self._last_states: list[str] = []
        self._last_plain = -math.inf

    def show(self, statuses: Sequence[RunStatus], now: float, started: float) -> None:
        states = [s.state for s in statuses]
        if self.tty:
            if self._bar is None:
                total = sum(s.episodes_total for s in statuses)
                self._bar = tqdm(
                    total=max(1, total), unit="ep", desc="experiment", file=self.stream,
                    dynamic_ncols=True, mininterval=0.5,
                )  # fmt: skip
            for before, status in zip(
                self._last_states or [""] * len(states), statuses, strict=True
            ):
                if before != status.state:
                    self._bar.write(status_lines([status], now, started)[1], file=self.stream)
            running = [s.name for s in statuses if s.state == "running"]
            self._bar.n = sum(min(s.episodes_done, s.episodes_total) for s in statuses)
            self._bar.set_postfix_str(", ".join(running) or status_lines(statuses, now, started)[0])
        elif states != self._last_states or now - self._last_plain >= self.plain_every_s:
            self.stream.write("\n".join(status_lines(statuses, now, started)) + "\n")
            self.stream.flush()
            self._last_plain = now
        self._last_states = states

    def note(self, text: str) -> None:
        tqdm.write(f"experiment: {text}", file=self.stream)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
