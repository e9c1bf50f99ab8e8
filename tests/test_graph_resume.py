"""``kill -9`` of an agent mid-training, then a restart with ``resume:=true``.

The graph's processes run under the test's own supervisor with the launcher's specs
(``training.graph_specs``). One agent is killed right after it wrote a checkpoint, while its
next episode runs, and the supervisor starts it again with its restart command
(``resume:=true``), as ``fl-swarm train --restarts`` does. The rounds wait for it
(the quorum is the whole swarm), so it must rejoin them: every round merged once, in order,
the episode counter going on from the checkpoint, and the learner's state carried across.
"""

from __future__ import annotations

import json
import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest
from safetensors.numpy import load_file

from fl_swarm_agent.checkpoint import STATE_FILE, TENSORS_FILE
from fl_swarm_agent.robot import CONTROLLER_STATE_FILE
from fl_swarm_agent.run_artifacts import LOST_SUFFIX, latest_checkpoint, robot_dir
from fl_swarm_agent.run_log import (
    COMMUNICATION_CSV,
    EPISODES_CSV,
    EpisodeRecord,
    TransferRecord,
    read_records,
)
from fl_swarm_aggregator.server_checkpoint import REJECTIONS_CSV
from fl_swarm_bringup.reports import episodes_done
from fl_swarm_bringup.supervisor import Supervisor
from fl_swarm_msgs_py import topics

sys.path.insert(0, str(Path(__file__).resolve().parent))

from swarm_runs import graph_specs, latest_episodes_done, run_config

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROBOTS, EPISODES, STEPS = 2, 4, 30
KILLED = 1
KILL_AFTER = 1
"""The agent is killed once its checkpoint after this many episodes is written."""


def checkpoints(run_dir: Path, robot: int) -> dict[int, dict]:
    """Every checkpoint of ``robot`` by ``episodes_done``: controller state, learner state and
    the optimisers' Adam step counts."""
    found: dict[int, dict] = {}
    for directory in sorted((robot_dir(run_dir, robot) / "checkpoints").glob("robot_*")):
        controller = json.loads((directory / CONTROLLER_STATE_FILE).read_text())
        learner = json.loads((directory / STATE_FILE).read_text())
        tensors = load_file(str(directory / TENSORS_FILE))
        steps = {
            name: {
                int(v)
                for k, v in tensors.items()
                if k.startswith(f"optim.{name}.state.") and k.endswith(".step")
            }
            for name in ("actor", "critic")
        }
        episodes = controller["episodes_done"]
        assert episodes not in found, f"two checkpoints after episode {episodes}"
        found[episodes] = {
            "controller": controller,
            "counters": learner["counters"],
            "replay": learner["replay"],
            "adam_steps": steps,
        }
    return found


def processes(log: Path) -> list[str]:
    """The log of each process that wrote to ``log``: the supervisor marks each restart."""
    content = log.read_text() if log.is_file() else ""
    return re.split(r"\n\[supervisor\] \S+ exited with code -?\d+; restarting it: .*\n", content)


def merged_rounds(log: str) -> list[int]:
    return [int(r) for r in re.findall(r"merged GlobalModel of round (\d+)", log)]


def rejection_summary(log: str) -> str:
    found = re.findall(r"rejected federated messages: (\{.*\})", log)
    return found[-1] if found else "{}"


def test_an_agent_killed_after_a_checkpoint_resumes_from_it_and_rejoins_the_rounds(tmp_path):
    # Prepare: 2 robots, 4 episodes, a checkpoint after every episode, a round after every
    # episode that only both robots close (the survivor waits up to 2 × 20 s for the other).
    run = run_config(
        tmp_path,
        "resume",
        ROBOTS,
        EPISODES,
        STEPS,
        f"federated.min_participants={ROBOTS}",
    )
    log = run.run_dir / "logs" / f"agent_node_{KILLED}.log"
    deadline = time.monotonic() + 110
    with Supervisor(max_restarts=1) as supervisor:
        for spec in graph_specs(run, checkpoint_every=1):
            supervisor.start(spec)
        # Execute: kill -9 as soon as the checkpoint is on disk (its next episode is running).
        while latest_episodes_done(run.run_dir, KILLED) < KILL_AFTER:
            assert time.monotonic() < deadline, f"no checkpoint: {episodes_done(run.run_dir)}"
            supervisor.check()
            time.sleep(0.02)
        os.kill(supervisor.pid(f"agent_node_{KILLED}"), signal.SIGKILL)
        assert supervisor.wait(f"agent_node_{KILLED}", timeout_s=10) == -signal.SIGKILL
        checkpoint = latest_checkpoint(run.run_dir, KILLED)
        assert checkpoint is not None
        at_kill = json.loads((checkpoint / CONTROLLER_STATE_FILE).read_text())["episodes_done"]
        logged_at_kill = episodes_done(run.run_dir)[KILLED]
        # The supervisor starts it again with its restart command (resume:=true). The
        # simulator is held meanwhile: an upload published before the aggregator has matched
        # the new process is lost (fl_swarm_agent/test/test_agent_restart.py), and with such
        # short episodes its first one would be. It hears the aggregator once the latched
        # model of round N has arrived (and was refused: it merged that round before).
        os.kill(supervisor.pid("sim_node"), signal.SIGSTOP)
        try:
            supervisor.check()
            assert supervisor.restarts == [(f"agent_node_{KILLED}", -signal.SIGKILL)]
            heard = f"rejected a message on {topics.GLOBAL_MODEL} (wrong_round)"
            while heard not in processes(log)[-1]:
                assert time.monotonic() < deadline, "the resumed process never heard the server"
                supervisor.check()
                time.sleep(0.05)
        finally:
            os.kill(supervisor.pid("sim_node"), signal.SIGCONT)
        while not all(latest_episodes_done(run.run_dir, r) >= EPISODES for r in range(ROBOTS)):
            assert time.monotonic() < deadline, f"not finished: {episodes_done(run.run_dir)}"
            supervisor.check()
            time.sleep(0.2)
    killed, resumed = processes(log)
    # Assert: it resumed from the checkpoint it had written, which was that of its last
    # logged episode (the kill came while the next one ran).
    assert logged_at_kill == at_kill == KILL_AFTER
    assert f"resumed from {checkpoint} after episode {at_kill}" in resumed
    # Its episode log: episodes 0 .. N-1 of the first process, then N .. M-1 of the second,
    # each once (none was lost: the killed episode was never logged).
    directory = robot_dir(run.run_dir, KILLED)
    episodes = list(read_records(directory / EPISODES_CSV, EpisodeRecord))
    assert [e.episode for e in episodes] == list(range(EPISODES))
    assert not list(directory.glob(f"*{LOST_SUFFIX}"))
    # Every checkpoint continues the one before, across the restart too: the replay buffer
    # holds one more transition per step, the step counter went on, both Adam optimisers have
    # taken exactly one step per update (not restarted from zero), and the ledger is the
    # previous one plus this episode's round.
    saved = checkpoints(run.run_dir, KILLED)
    assert sorted(saved) == list(range(1, EPISODES + 1))
    for done in range(1, EPISODES + 1):
        state = saved[done]
        updates = state["counters"]["updates"]
        assert state["adam_steps"] == {"actor": {updates}, "critic": {updates}}
        assert state["controller"]["strategy"]["last_applied_round"] == done
        if done == 1:
            continue
        before, steps = saved[done - 1], episodes[done - 1].steps
        assert state["counters"]["steps"] == before["counters"]["steps"] + steps
        assert state["replay"]["total_added"] == before["replay"]["total_added"] + steps
        assert state["replay"]["size"] == before["replay"]["size"] + steps
        assert updates > before["counters"]["updates"]
        rows = state["controller"]["ledger_rows"]
        assert rows[:-2] == before["controller"]["ledger_rows"]
        assert [(r["direction"], r["round"]) for r in rows[-2:]] == [("up", done), ("down", done)]
    # Its episodes' byte counters continue the ledger; its communication log has each round
    # once up and once down, in order.
    transfers = list(read_records(directory / COMMUNICATION_CSV, TransferRecord))
    assert [(t.direction, t.round) for t in transfers] == [
        (direction, r) for r in range(1, EPISODES + 1) for direction in ("up", "down")
    ]
    # (an episode's record counts the upload that ended it)
    cumulative = [sum(t.bytes for t in transfers[: 2 * e + 1]) for e in range(EPISODES)]
    assert [e.bytes_sent + e.bytes_received for e in episodes] == cumulative
    # It merged every later global model, each round once and in order: rounds 1 .. N before
    # the kill, N + 1 .. M after; the latched model of round N, which the new process got on
    # start, was refused as merged already.
    assert merged_rounds(killed) == list(range(1, at_kill + 1))
    assert merged_rounds(resumed) == list(range(at_kill + 1, EPISODES + 1))
    assert rejection_summary(resumed) == "{'wrong_round': 1}"
    # The swarm: the survivor went through every episode and round, every round closed with
    # both robots, and the aggregator refused nothing.
    assert [
        e.episode for e in read_records(robot_dir(run.run_dir, 0) / EPISODES_CSV, EpisodeRecord)
    ] == list(range(EPISODES))
    logs = run.run_dir / "logs"
    assert merged_rounds((logs / "agent_node_0.log").read_text()) == list(range(1, EPISODES + 1))
    aggregator_log = (logs / "aggregator_node.log").read_text()
    for round_ in range(1, EPISODES + 1):
        assert f"round {round_} closed by quorum with [0, 1]" in aggregator_log
    rejections = (run.run_dir / "aggregator" / REJECTIONS_CSV).read_text().splitlines()
    assert rejections[1:] == []
