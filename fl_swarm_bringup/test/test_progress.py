"""Progress displays: the experiment's status block and the training bar, on and off a terminal."""

from __future__ import annotations

import io
import types

import pytest

from fl_swarm_bringup import progress
from fl_swarm_bringup.progress import ExperimentProgress, Progress, RunStatus, status_lines


class Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_status_lines_show_every_run_with_episodes_and_elapsed_time():
    # Prepare
    statuses = [
        RunStatus("iddpg-s0", "done", 8, 8, started=0.0, finished=65.0),
        RunStatus("flddpg-s0", "running", 3, 8, started=60.0),
        RunStatus("seddpg-s0", "pending", 0, 8),
        RunStatus("snddpg-s0", "skipped", 8, 8),
    ]

    # Execute
    lines = status_lines(statuses, now=100.0, started=0.0)

    # Assert
    assert lines[0].startswith("experiment: 2/4 done, 1 running, 0 failed, 01:40 elapsed")
    assert "iddpg-s0" in lines[1] and "8/8" in lines[1] and "01:05" in lines[1]
    assert "running" in lines[2] and "3/8" in lines[2] and "00:40" in lines[2]
    assert "pending" in lines[3] and "--:--" in lines[3]
    assert progress.clock(6000.0) == "1:40:00" and progress.clock(float("nan")) == "--:--"


def test_off_a_terminal_the_status_block_comes_again_after_plain_every_s_unchanged():
    # Prepare: a log file, and a run that stays in the same state throughout.
    log = io.StringIO()
    display = ExperimentProgress(log, plain_every_s=5.0)
    statuses = [RunStatus("flddpg-s0", "running", 3, 8, started=0.0)]

    # Execute
    blocks = []
    for now in (0.0, 2.0, 4.9, 5.0, 9.0, 10.0):
        display.show(statuses, now, started=0.0)
        blocks.append(log.getvalue().count("experiment: 0/1 done"))
    statuses[0].state = "done"
    display.show(statuses, 10.5, started=0.0)
    display.note("a note")
    display.close()

    # Assert: first at once, then at 5 s and 10 s with no change, and at once on a change.
    assert blocks == [1, 1, 1, 2, 2, 3]
    text = log.getvalue()
    assert text.count("experiment: 1/1 done") == 1
    assert "\r" not in text and "\x1b" not in text
    assert text.endswith("experiment: a note\n")


def test_on_a_terminal_the_experiment_draws_one_bar_and_a_line_per_state_change():
    # Prepare
    screen = Terminal()
    display = ExperimentProgress(screen, plain_every_s=5.0)
    statuses = [RunStatus("flddpg-s0", "running", 3, 8, started=0.0)]

    # Execute
    display.show(statuses, 1.0, started=0.0)
    display.show(statuses, 2.0, started=0.0)
    display.close()

    # Assert: the run's line once (one state change), the bar over its episodes.
    text = screen.getvalue()
    assert text.count("flddpg-s0  running") == 1
    assert "experiment:" in text and "3/8" in text


@pytest.fixture
def clock_at(monkeypatch):
    """Progress's monotonic clock, set by the test (``clock_at.now = ...``)."""
    fake = types.SimpleNamespace(now=0.0)
    monkeypatch.setattr(progress, "time", types.SimpleNamespace(monotonic=lambda: fake.now))
    return fake


def test_off_a_terminal_the_training_bar_prints_plain_lines_when_due(clock_at):
    # Prepare
    log = io.StringIO()
    bar = Progress(10, stream=log, plain_every_s=30.0)

    # Execute: (time, episodes done) as a run goes.
    printed = []
    for now, done in ((0.0, 1), (5.0, 1), (5.0, 2), (11.0, 2), (20.0, 2), (41.0, 2), (42.0, 3)):
        clock_at.now = now
        bar.update(done, -12.5, 0.5, 1.25)
        printed.append(len(log.getvalue().splitlines()))
    clock_at.now = 43.0
    bar.update(4, -12.5, 0.5, 1.25, force=True)
    bar.close()

    # Assert: at once; a change after a third of the period (11 s); 30 s of silence with no
    # change (41 s); not sooner; and always when forced.
    assert printed == [1, 1, 1, 2, 2, 3, 3]
    lines = log.getvalue().splitlines()
    assert len(lines) == 4 and all(line.startswith("fl-swarm: episodes") for line in lines)
    assert "2/10" in lines[1] and "4/10" in lines[3]
    assert "avg reward -12.5, success 50%, 1.25 MB" in lines[0]
    assert "\r" not in log.getvalue()
