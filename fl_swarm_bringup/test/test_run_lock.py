"""One process at a time per run: the lock, the commands that refuse a held run, and the
experiment that leaves one alone."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from fl_swarm_agent.run_log import EPISODES_CSV, CsvLog, EpisodeRecord
from fl_swarm_bringup import cli, run_lock
from fl_swarm_bringup.experiment import plan_experiment, run_experiment, runs_dir
from fl_swarm_bringup.run_lock import LOCK_FILE, RunBusyError, claim_run, run_holder

HOLD = """
import sys, time
from pathlib import Path
from fl_swarm_bringup.run_lock import claim_run
claim = claim_run(Path(sys.argv[1]))
print("held", flush=True)
time.sleep(600)
"""


def test_a_claimed_run_is_refused_to_a_second_claim_until_released(tmp_path):
    # Prepare
    run_dir = tmp_path / "run"

    # Execute
    claim = claim_run(run_dir)
    holder = run_holder(run_dir)
    with pytest.raises(RunBusyError, match=f"being written by process {os.getpid()}"):
        claim_run(run_dir)
    claim.release()

    # Assert
    assert holder == os.getpid()
    assert run_holder(run_dir) is None
    assert run_holder(tmp_path / "never") is None
    claim_run(run_dir).release()


def test_the_claim_ends_when_its_process_is_killed(tmp_path):
    # Prepare: another process holds the run.
    run_dir = tmp_path / "run"
    package_root = str(Path(run_lock.__file__).resolve().parents[1])  # this checkout's
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([package_root, os.environ.get("PYTHONPATH", "")]),
    }
    child = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(run_dir)], stdout=subprocess.PIPE, text=True, env=env
    )
    try:
        assert child.stdout is not None and child.stdout.readline().strip() == "held"
        held_by = run_holder(run_dir)

        # Execute
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=10)
    finally:
        child.kill()

    # Assert: SIGKILL gives no chance to clean up; the lock still ends with the process.
    assert held_by == child.pid
    assert run_holder(run_dir) is None


def test_train_and_evaluate_refuse_a_run_another_process_holds(tmp_path, capsys):
    # Prepare
    run_dir = tmp_path / "r"
    claim = claim_run(run_dir)
    (run_dir / "config.yaml").write_text("{}\n")
    train = ["train", "--in-process", "--robots", "2", "--episodes", "1", "--steps", "5"]
    train += ["--runs-dir", str(tmp_path), "--name", "r"]

    # Execute
    evaluate_code = cli.main(["evaluate", str(run_dir)])
    evaluate_error = capsys.readouterr().err
    (run_dir / "config.yaml").unlink()
    train_code = cli.main(train)
    train_error = capsys.readouterr().err
    claim.release()

    # Assert: both name the holder, and the held run is untouched.
    assert evaluate_code == train_code == 1
    assert f"being written by process {os.getpid()}" in evaluate_error
    assert f"being written by process {os.getpid()}" in train_error
    assert sorted(p.name for p in run_dir.iterdir()) == [LOCK_FILE]


def test_the_experiment_leaves_a_run_alone_while_another_process_trains_it(tmp_path):
    # Prepare: a half-finished run (no snapshot) that a live process holds; unheld, the
    # experiment would set it aside and train it again.
    plan = plan_experiment("smoke", seeds=1, only=["flddpg"])
    out = tmp_path / "out"
    run_dir = runs_dir(out) / plan.runs[0].name
    claim = claim_run(run_dir)
    with CsvLog(run_dir / "robot_0" / EPISODES_CSV, EpisodeRecord) as log:
        log.write(EpisodeRecord(0, 0, -1.0, 20, "timeout", 2.0, 1.0, 0, 0))
    before = sorted(str(p.relative_to(run_dir)) for p in run_dir.rglob("*"))

    # Execute
    statuses = run_experiment(plan, out, jobs=1, executable=Path("/bin/false"), poll_s=0.01)
    claim.release()

    # Assert
    assert [(s.name, s.state, s.episodes_done) for s in statuses] == [
        (plan.runs[0].name, "busy", 1)
    ]
    assert sorted(str(p.relative_to(run_dir)) for p in run_dir.rglob("*")) == before
    assert not (out / "interrupted").exists()
    assert not (out / "logs" / f"{plan.runs[0].name}.log").exists()  # no process started for it
