"""Whole FLDDPG swarms over real shaped radio links, one network namespace per robot.

Each test checks one swarm of ``tests/radio_scenarios.py``: the aggregator in a hub namespace,
the sim node in a world namespace, each agent in its own namespace with a radio to the hub
(1 Mbit/s, 5 % frame loss both ways, shaped with tbf and nftables) and an unshaped sensor bus to
the world, started by ``fl_swarm_bringup.training.train_graph`` itself with
``transport=chunked``. Paper-size networks (26-512-512-2 actor) encoded int8 (0.56 MB per model)
keep a round to ~15 s of air time; the networks only act (too few steps to reach
``ddpg.learning_starts``): these tests are about the links, the rounds and the restarts, not
learning speed. ``benchmarks/bench_radio.py`` runs the float32 version.

The module's fixture starts the swarms of the selected tests together, each in a process and a
star of its own: their time is mostly air time and a round timeout, which overlap. Each test
then waits for its own swarm and asserts on what it left.

Skips where namespaces cannot be made (not root, no ``ip``/``tc``/``nft``).
"""

from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import netns
import together
from radio_scenarios import ROBOTS, charged_uploads, merged_rounds, payload_bytes, rounds

import capabilities

pytestmark = [pytest.mark.slow, pytest.mark.ros]

SCRIPT = Path(__file__).resolve().parent / "radio_scenarios.py"
SCENARIO_TIMEOUT_S = 900.0
"""How long a test waits for its swarm: the scenario's own waits (at most 300 + 300 + 600 s,
the kill scenario's) end it first."""
STOP_TIMEOUT_S = 30.0


class Scenarios:
    """The selected tests' swarms, started at once: ``python radio_scenarios.py <name> ...``,
    each in a session of its own (its output in ``<runs_dir>/<name>/scenario.log``)."""

    def __init__(self, names: list[str], runs_dir: Path) -> None:
        self._dirs: dict[str, Path] = {}
        self._processes: dict[str, subprocess.Popen[bytes]] = {}
        for name in names:
            out = runs_dir / name
            out.mkdir()
            with open(out / "scenario.log", "wb") as log:
                self._processes[name] = subprocess.Popen(
                    [sys.executable, str(SCRIPT), name, str(out), str(out / "result.json")],
                    stdin=subprocess.DEVNULL,
                    stdout=log,
                    stderr=subprocess.STDOUT,
                    start_new_session=True,
                )
            self._dirs[name] = out

    def result(self, name: str) -> dict[str, Any]:
        """Swarm ``name``'s result, once it has finished (its log goes to the test's output)."""
        process = self._processes[name]
        try:
            process.wait(timeout=SCENARIO_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pytest.fail(f"the {name} swarm is still running after {SCENARIO_TIMEOUT_S:g} s")
        log = (self._dirs[name] / "scenario.log").read_text(errors="replace")
        print(log)
        assert process.returncode == 0, f"the {name} swarm failed:\n{log[-4000:]}"
        result: dict[str, Any] = json.loads((self._dirs[name] / "result.json").read_text())
        assert not result["namespaces_left"], "namespaces left behind"
        return result

    def stop(self) -> None:
        """Stop swarms still running (a test failed or was interrupted): SIGINT, as Ctrl-C
        would (the scenario then removes its namespaces), SIGKILL if it does not end."""
        for process in self._processes.values():
            if process.poll() is None:
                os.killpg(process.pid, signal.SIGINT)
        for process in self._processes.values():
            try:
                process.wait(timeout=STOP_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                process.wait()


@pytest.fixture(scope="module")
def scenarios(
    request: pytest.FixtureRequest, tmp_path_factory: pytest.TempPathFactory
) -> Iterator[Scenarios]:
    reason = netns.unavailable_reason()
    if reason is not None:
        capabilities.missing(reason)
    started = Scenarios(together.selected(request), tmp_path_factory.mktemp("radio"))
    try:
        yield started
    finally:
        started.stop()


@together.checks("radio")
def test_flddpg_over_lossy_1_mbit_radios_completes_with_every_round_accounted(scenarios):
    # Execute: three episodes, nothing changed.
    result = scenarios.result("radio")
    run_dir, summary = Path(result["run_dir"]), result["summary"]
    wire, drops = result["wire"], result["drops"]

    # Assert: three rounds, every robot in each, each robot merged each.
    print(summary, wire, drops, rounds(run_dir), sep="\n")
    table = rounds(run_dir)
    assert [(r["round"], r["contributors"], r["missing"]) for r in table] == [
        (str(n), "0 1", "") for n in (1, 2, 3)
    ]
    assert all(r["reason"] == "quorum" for r in table)
    for robot in range(ROBOTS):
        assert merged_rounds(run_dir, robot) == [1, 2, 3]
    # The radios really lost frames, and carried every payload at least once (int8 models:
    # ~0.56 MB each way per round) at a cost below twice the payload.
    assert all(d["loss"] > 0 for d in drops)
    for robot in range(ROBOTS):
        payload = payload_bytes(run_dir, robot)
        assert payload["up"] >= 3 * 500_000 and payload["down"] >= 3 * 500_000
        for direction in ("up", "down"):
            assert payload[direction] <= wire[robot][direction] < 2 * payload[direction] + 2e6


@together.checks("drop")
def test_a_radio_that_drops_for_a_round_rejoins_at_the_next(scenarios):
    # Execute: robot 1 goes out of range once it has merged round 1, and back once round 2 is
    # closed.
    result = scenarios.result("drop")
    run_dir, summary = Path(result["run_dir"]), result["summary"]

    # Assert: round 2 closed on its timeout without robot 1; robot 1 merged the rounds before
    # and after, never round 2 (its upload arrived late, refused and not charged).
    table = rounds(run_dir)
    print(summary, table, sep="\n")
    assert [(r["round"], r["contributors"], r["missing"], r["reason"]) for r in table[:2]] == [
        ("1", "0 1", "", "quorum"),
        ("2", "0", "1", "timeout"),
    ]
    assert float(table[1]["open_s"]) >= 25.0
    assert [r["contributors"] for r in table[2:]] == ["0 1"] * (len(table) - 2)
    assert len(table) >= 3
    assert merged_rounds(run_dir, 0) == [int(r["round"]) for r in table]
    assert merged_rounds(run_dir, 1) == [1, *(int(r["round"]) for r in table[2:])]
    assert charged_uploads(run_dir, 1) == len(table) - 1  # not the late one
    assert charged_uploads(run_dir, 0) == len(table)


@together.checks("kill")
def test_nodes_killed_hard_inside_their_namespaces_resume_without_losing_a_round(scenarios):
    # Execute: kill -9 the aggregator once round 1 is closed, then robot 1's agent once it has
    # checkpointed its second episode.
    result = scenarios.result("kill")
    run_dir, summary, killed_after = (
        Path(result["run_dir"]), result["summary"], result["killed_after"]
    )  # fmt: skip

    # Assert: both came back once; no round lost or applied twice, by server or robots.
    table = rounds(run_dir)
    print(summary, table, sep="\n")
    assert [(name, code) for name, code in summary["restarts"]] == [
        ("aggregator_node", -signal.SIGKILL),
        ("agent_node_1", -signal.SIGKILL),
    ]
    numbers = [int(r["round"]) for r in table]
    assert numbers == list(range(1, len(numbers) + 1)) and len(numbers) >= 3
    for robot in range(ROBOTS):
        merged = merged_rounds(run_dir, robot)
        assert merged == sorted(set(merged)), f"robot {robot} merged a round twice: {merged}"
    agent_log = (run_dir / "logs" / "agent_node_1.log").read_text()
    resumed = re.search(r"resumed from \S+_ep(\d+)_\S+ after episode (\d+)", agent_log)
    assert resumed, "robot 1 did not resume from a checkpoint"
    # From the one the pointer named at the kill (or one written in the instant before it).
    assert int(resumed.group(1)) == int(resumed.group(2)) >= killed_after
    for robot in range(ROBOTS):
        # Across the restarts each robot merges rounds of the table, each once, in order (one
        # whose upload was in flight when the aggregator died may miss that round's download).
        merged = merged_rounds(run_dir, robot)
        assert set(merged) <= set(numbers) and merged[-1] == numbers[-1], merged
    log = (run_dir / "logs" / "aggregator_node.log").read_text()
    assert "resumed from round_000001" in log
    assert re.search(r"offering \d kept upload\(s\) again", log)
