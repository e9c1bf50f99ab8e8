"""Whole FLDDPG swarms over real shaped radio links, one network namespace per robot.

Each test builds ``tests/netns.py``'s star: the aggregator in a hub namespace, the sim node in a
world namespace, each agent in its own namespace with a radio to the hub (1 Mbit/s, 5 % frame
loss both ways, shaped with tbf and nftables) and an unshaped sensor bus to the world. The
swarm is started by ``fl_swarm_bringup.training.train_graph`` itself, each node placed in its
namespace, with ``transport=chunked``. Paper-size networks (26-512-512-2 actor) encoded int8
(0.56 MB per model) keep a round to ~15 s of air time; the networks only act (too few steps
to reach ``ddpg.learning_starts``): these tests are about the links, the rounds and the
restarts, not learning speed. ``benchmarks/bench_radio.py`` runs the float32 version.

Skips where namespaces cannot be made (not root, no ``ip``/``tc``/``nft``).
"""

from __future__ import annotations

import csv
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))

import netns

from fl_swarm_agent.run_artifacts import LATEST
from fl_swarm_bringup import cli, training
from fl_swarm_bringup.run_config import RunConfig, prepare_run_dir, resolve_config

import capabilities

pytestmark = [pytest.mark.slow, pytest.mark.ros]

ROBOTS = 2
STEPS = 20
RADIO = {"rate_mbit": 1.0, "loss_percent": 5}
LINK_TEST = [
    "federated.strategy=flddpg",
    "federated.encoding=int8",
    "federated.sync_period=1",
    "federated.budget_bytes=0",
    "federated.min_participants=1",
    "federated.round_timeout_s=25.0",
]
"""A round after every episode; a robot that misses 25 s after the first upload is left out."""


@pytest.fixture
def star() -> Iterator[netns.SwarmNet]:
    reason = netns.unavailable_reason()
    if reason is not None:
        capabilities.missing(reason)
    with netns.swarm_star(ROBOTS) as net:
        for robot in range(ROBOTS):
            net.shape_radio(robot, **RADIO)
        yield net
    listed = netns._run(["ip", "netns", "list"])
    assert not any(ns in listed for ns in net.namespaces), "namespaces left behind"


def run_config(tmp_path: Path, name: str, episodes: int) -> RunConfig:
    argv = ["train", "--robots", str(ROBOTS), "--episodes", str(episodes), "--steps", str(STEPS)]
    argv += ["--seed", "3", "--runs-dir", str(tmp_path), "--name", name]
    argv += [item for override in LINK_TEST for item in ("--set", override)]
    run = resolve_config(cli.build_parser().parse_args(argv))
    prepare_run_dir(run, resume=False)
    return run


class Background:
    """``train_graph`` in a thread, so the test can change links and kill nodes meanwhile."""

    def __init__(self, run: RunConfig, net: netns.SwarmNet, **kw: Any) -> None:
        self.run = run
        self.summary: dict[str, Any] | None = None
        self.error: BaseException | None = None
        self._thread = threading.Thread(
            target=self._main, args=(run, net, kw), name="train_graph", daemon=True
        )
        self._thread.start()

    def _main(self, run: RunConfig, net: netns.SwarmNet, kw: dict[str, Any]) -> None:
        try:
            self.summary = training.train_graph(
                run, resume=False, transport="chunked", place=net.place, **kw
            )
        except BaseException as exc:  # re-raised in the test's thread by join()
            self.error = exc

    @property
    def alive(self) -> bool:
        return self._thread.is_alive()

    def join(self, timeout_s: float) -> dict[str, Any]:
        self._thread.join(timeout_s)
        assert not self._thread.is_alive(), f"the run did not finish in {timeout_s} s"
        if self.error is not None:
            raise self.error
        assert self.summary is not None
        return self.summary

    def wait_until(self, condition: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if self.error is not None:
                raise self.error
            assert self.alive, f"the run ended before {what}"
            assert time.monotonic() < deadline, f"timed out after {timeout_s} s: {what}"
            time.sleep(0.2)


def rounds(run_dir: Path) -> list[dict[str, str]]:
    path = run_dir / "aggregator" / "rounds.csv"
    if not path.exists():
        return []
    with open(path, newline="") as stream:
        rows = list(csv.DictReader(stream))
    return [r for r in rows if r.get("arrivals_s") is not None]  # not a torn last line


def merged_rounds(run_dir: Path, robot: int) -> list[int]:
    log = run_dir / "logs" / f"agent_node_{robot}.log"
    text = log.read_text() if log.exists() else ""  # not started yet
    return [int(r) for r in re.findall(r"merged GlobalModel of round (\d+)", text)]


def payload_bytes(run_dir: Path, robot: int) -> dict[str, int]:
    """Bytes the server's ledger charged robot ``robot``, by direction."""
    out = {"up": 0, "down": 0}
    with open(run_dir / "aggregator" / "server_ledger.csv", newline="") as stream:
        for row in csv.DictReader(stream):
            if int(row["robot_id"]) == robot:
                out[row["direction"]] += int(row["bytes"])
    return out


def charged_uploads(run_dir: Path, robot: int) -> int:
    with open(run_dir / "aggregator" / "server_ledger.csv", newline="") as stream:
        rows = csv.DictReader(stream)
        return sum(1 for r in rows if int(r["robot_id"]) == robot and r["direction"] == "up")


def pid_of(*node_args: str) -> int:
    """The pid of the one process whose command line contains every one of ``node_args``."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as stream:
                cmdline = stream.read().replace(b"\0", b" ").decode(errors="replace")
        except OSError:
            continue
        if all(a in cmdline for a in node_args) and "ip netns exec" not in cmdline:
            found.append(int(entry))
    assert len(found) == 1, f"{len(found)} processes match {node_args!r}"
    return found[0]


def test_flddpg_over_lossy_1_mbit_radios_completes_with_every_round_accounted(star, tmp_path):
    # Execute
    run = run_config(tmp_path, "radio", episodes=3)
    before = [star.radio_bytes(r) for r in range(ROBOTS)]
    summary = Background(run, star).join(timeout_s=420)
    wire = [
        {d: star.radio_bytes(r)[d] - before[r][d] for d in ("up", "down")} for r in range(ROBOTS)
    ]
    drops = [star.radio_drops(r) for r in range(ROBOTS)]

    # Assert: three rounds, every robot in each, each robot merged each.
    print(summary, wire, drops, rounds(run.run_dir), sep="\n")
    table = rounds(run.run_dir)
    assert [(r["round"], r["contributors"], r["missing"]) for r in table] == [
        (str(n), "0 1", "") for n in (1, 2, 3)
    ]
    assert all(r["reason"] == "quorum" for r in table)
    for robot in range(ROBOTS):
        assert merged_rounds(run.run_dir, robot) == [1, 2, 3]
    # The radios really lost frames, and carried every payload at least once (int8 models:
    # ~0.56 MB each way per round) at a cost below twice the payload.
    assert all(d["loss"] > 0 for d in drops)
    for robot in range(ROBOTS):
        payload = payload_bytes(run.run_dir, robot)
        assert payload["up"] >= 3 * 500_000 and payload["down"] >= 3 * 500_000
        for direction in ("up", "down"):
            assert payload[direction] <= wire[robot][direction] < 2 * payload[direction] + 2e6


def test_a_radio_that_drops_for_a_round_rejoins_at_the_next(star, tmp_path):
    # Prepare
    run = run_config(tmp_path, "drop", episodes=4)
    swarm = Background(run, star, transfer_deadline_s=40.0)

    # Execute: robot 1 goes out of range once it has merged round 1, and back once round 2 is
    # closed.
    swarm.wait_until(lambda: 1 in merged_rounds(run.run_dir, 1), 240, "robot 1 merged round 1")
    star.radio_loss(1, 100)
    swarm.wait_until(lambda: len(rounds(run.run_dir)) >= 2, 240, "round 2")
    star.radio_loss(1, RADIO["loss_percent"])
    summary = swarm.join(timeout_s=420)

    # Assert: round 2 closed on its timeout without robot 1; robot 1 merged the rounds before
    # and after, never round 2 (its upload arrived late, refused and not charged).
    table = rounds(run.run_dir)
    print(summary, table, sep="\n")
    assert [(r["round"], r["contributors"], r["missing"], r["reason"]) for r in table[:2]] == [
        ("1", "0 1", "", "quorum"),
        ("2", "0", "1", "timeout"),
    ]
    assert float(table[1]["open_s"]) >= 25.0
    assert [r["contributors"] for r in table[2:]] == ["0 1"] * (len(table) - 2)
    assert len(table) >= 3
    assert merged_rounds(run.run_dir, 0) == [int(r["round"]) for r in table]
    assert merged_rounds(run.run_dir, 1) == [1, *(int(r["round"]) for r in table[2:])]
    assert charged_uploads(run.run_dir, 1) == len(table) - 1  # not the late one
    assert charged_uploads(run.run_dir, 0) == len(table)


def test_nodes_killed_hard_inside_their_namespaces_resume_without_losing_a_round(star, tmp_path):
    # Prepare
    run = run_config(tmp_path, "kill", episodes=4)
    swarm = Background(run, star, restarts=2, checkpoint_every=1)
    aggregator = f"run_dir:={run.run_dir / 'aggregator'}"
    checkpoints = run.run_dir / "robot_1" / "checkpoints"

    # Execute: kill -9 the aggregator once round 1 is closed (round 2 open, often holding a kept
    # upload: rounds close seconds apart, so waiting for one is a race), then robot 1's agent
    # once it has checkpointed its second episode: once the "latest" pointer names it (the
    # checkpoint's folder exists while it is still being written; a CI run killed it then).
    swarm.wait_until(lambda: len(rounds(run.run_dir)) == 1, 300, "round 1 closed")
    os.kill(pid_of(aggregator), signal.SIGKILL)

    def latest_episode() -> int:
        pointer = checkpoints / LATEST
        found = re.search(r"_ep(\d+)_", pointer.read_text()) if pointer.is_file() else None
        return int(found.group(1)) if found else 0

    swarm.wait_until(lambda: latest_episode() >= 2, 300, "robot 1's checkpoint of episode 2")
    killed_after = latest_episode()
    os.kill(pid_of("__ns:=/robot_1 ", f"run_dir:={run.run_dir} "), signal.SIGKILL)
    summary = swarm.join(timeout_s=600)

    # Assert: both came back once; no round lost or applied twice, by server or robots.
    table = rounds(run.run_dir)
    print(summary, table, sep="\n")
    assert [(name, code) for name, code in summary["restarts"]] == [
        ("aggregator_node", -signal.SIGKILL),
        ("agent_node_1", -signal.SIGKILL),
    ]
    numbers = [int(r["round"]) for r in table]
    assert numbers == list(range(1, len(numbers) + 1)) and len(numbers) >= 3
    for robot in range(ROBOTS):
        merged = merged_rounds(run.run_dir, robot)
        assert merged == sorted(set(merged)), f"robot {robot} merged a round twice: {merged}"
    agent_log = (run.run_dir / "logs" / "agent_node_1.log").read_text()
    resumed = re.search(r"resumed from \S+_ep(\d+)_\S+ after episode (\d+)", agent_log)
    assert resumed, "robot 1 did not resume from a checkpoint"
    # From the one the pointer named at the kill (or one written in the instant before it).
    assert int(resumed.group(1)) == int(resumed.group(2)) >= killed_after
    for robot in range(ROBOTS):
        # Across the restarts each robot merges rounds of the table, each once, in order (one
        # whose upload was in flight when the aggregator died may miss that round's download).
        merged = merged_rounds(run.run_dir, robot)
        assert set(merged) <= set(numbers) and merged[-1] == numbers[-1], merged
    log = (run.run_dir / "logs" / "aggregator_node.log").read_text()
    assert "resumed from round_000001" in log
    assert re.search(r"offering \d kept upload\(s\) again", log)
