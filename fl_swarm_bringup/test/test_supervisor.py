import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from fl_swarm_bringup.supervisor import ChildFailedError, ProcessSpec, Supervisor

SLEEPER = [sys.executable, "-c", "import time; print('up', flush=True); time.sleep(600)"]
IGNORES_SIGINT = [
    sys.executable,
    "-c",
    "import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); print('up', flush=True);"
    " time.sleep(600)",
]


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie still answers kill(0); read its state.
    with open(f"/proc/{pid}/stat") as stat:
        return stat.read().split()[2] != "Z"


def wait_for(condition, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while not condition():
        assert time.monotonic() < deadline, "condition not reached in time"
        time.sleep(0.02)


def test_stop_all_escalates_to_a_child_that_ignores_sigint(tmp_path):
    with Supervisor(stop_timeout_s=0.5) as supervisor:
        supervisor.start(ProcessSpec("polite", SLEEPER, tmp_path / "polite.log"))
        supervisor.start(ProcessSpec("stubborn", IGNORES_SIGINT, tmp_path / "stubborn.log"))
        pids = [supervisor.pid("polite"), supervisor.pid("stubborn")]
        for name in ("polite", "stubborn"):
            wait_for(lambda name=name: (tmp_path / f"{name}.log").read_text().startswith("up"))
        codes = supervisor.stop_all()
    assert codes["polite"] != 0  # KeyboardInterrupt from SIGINT
    assert codes["stubborn"] == -signal.SIGTERM
    assert not any(alive(pid) for pid in pids)


def test_a_crashed_child_is_reported_with_its_log(tmp_path):
    crash = [sys.executable, "-c", "import sys; print('boom'); sys.exit(3)"]
    with Supervisor() as supervisor:
        supervisor.start(ProcessSpec("sleeper", SLEEPER, tmp_path / "sleeper.log"))
        supervisor.start(ProcessSpec("crasher", crash, tmp_path / "crasher.log"))
        supervisor.wait("crasher", timeout_s=30)
        with pytest.raises(ChildFailedError) as failure:
            supervisor.check()
        sleeper_pid = supervisor.pid("sleeper")
    assert failure.value.name == "crasher" and failure.value.returncode == 3
    assert "boom" in failure.value.log_path.read_text()
    assert not alive(sleeper_pid)


def test_children_die_when_the_launcher_is_killed_hard(tmp_path):
    # Prepare: a launcher process that supervises one sleeper and reports the sleeper's pid.
    launcher_code = textwrap.dedent(
        f"""
        import time
        from pathlib import Path
        from fl_swarm_bringup.supervisor import ProcessSpec, Supervisor
        supervisor = Supervisor()
        log = Path({str(tmp_path / "s.log")!r})
        supervisor.start(ProcessSpec("sleeper", {SLEEPER!r}, log))
        print(supervisor.pid("sleeper"), flush=True)
        time.sleep(600)
        """
    )
    launcher = subprocess.Popen(
        [sys.executable, "-c", launcher_code],
        stdout=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)},
    )
    child_pid = int(launcher.stdout.readline())
    assert alive(child_pid)
    # Execute: SIGKILL gives the launcher no chance to clean up.
    launcher.kill()
    launcher.wait()
    # Assert: the kernel's parent-death signal ended the child.
    wait_for(lambda: not alive(child_pid))


def test_duplicate_names_are_refused(tmp_path):
    with Supervisor() as supervisor:
        supervisor.start(ProcessSpec("a", SLEEPER, tmp_path / "a.log"))
        with pytest.raises(ValueError, match="already running"):
            supervisor.start(ProcessSpec("a", SLEEPER, tmp_path / "a2.log"))


def test_a_killed_child_with_a_restart_command_is_restarted_within_the_limit(tmp_path):
    # Prepare: the restart command says so in the child's log.
    resumed = [sys.executable, "-c", "import time; print('resumed', flush=True); time.sleep(600)"]
    log = tmp_path / "agent.log"
    with Supervisor(stop_timeout_s=0.5, max_restarts=1) as supervisor:
        supervisor.start(ProcessSpec("agent", SLEEPER, log, restart_argv=resumed))
        wait_for(lambda: log.read_text().startswith("up"))

        # Execute: kill -9 twice; only one restart is allowed.
        os.kill(supervisor.pid("agent"), signal.SIGKILL)
        supervisor.wait("agent", timeout_s=10)
        supervisor.check()
        wait_for(lambda: "resumed" in log.read_text())
        restarted_pid = supervisor.pid("agent")
        os.kill(restarted_pid, signal.SIGKILL)
        supervisor.wait("agent", timeout_s=10)
        with pytest.raises(ChildFailedError) as failure:
            supervisor.check()

    # Assert
    assert supervisor.restarts == [("agent", -signal.SIGKILL)]
    assert failure.value.returncode == -signal.SIGKILL
    text = log.read_text()
    assert text.index("up") < text.index("restarting it") < text.index("resumed")
