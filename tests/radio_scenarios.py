"""The swarms of ``tests/test_radio_swarm.py``, one process each, so that the three run at once.

    python tests/radio_scenarios.py radio|drop|kill <runs_dir> <result.json>

Each scenario builds ``tests/netns.py``'s star: the aggregator in a hub namespace, the sim node
in a world namespace, each agent in its own namespace with a radio to the hub (1 Mbit/s, 5 %
frame loss both ways, shaped with tbf and nftables) and an unshaped sensor bus to the world. The
swarm is started by ``fl_swarm_bringup.training.train_graph`` itself, each node placed in its
namespace, with ``transport=chunked``, while the scenario changes links and kills nodes. Much of
a scenario's time is air time and a round timeout, not CPU, so three at once take far less than
three one after another; a process each keeps their ``os.environ`` (the ROS domain each claims)
and their plots apart.

It writes what the test asserts on to ``result.json``: the run directory, the run's summary,
what it measured on the way (the radios' byte and drop counters, the episode robot 1 was killed
after) and the star's namespaces still listed once the star was taken down. A failure is a
traceback and a non-zero exit. The source tree's packages are imported, as the tests do; the
nodes are the installed ones, as ``train_graph`` starts them.
"""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

if __name__ == "__main__":
    _ROOT = Path(__file__).resolve().parents[1]
    for _package in (
        "fl_swarm_msgs_py",
        "fl_swarm_agent",
        "fl_swarm_aggregator",
        "fl_swarm_sim",
        "whycode_localiser",
        "fl_swarm_bringup",
    ):
        sys.path.insert(0, str(_ROOT / _package))

import netns

from fl_swarm_agent.run_artifacts import LATEST
from fl_swarm_bringup import cli, training
from fl_swarm_bringup.run_config import RunConfig, prepare_run_dir, resolve_config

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


def run_config(runs_dir: Path, name: str, episodes: int) -> RunConfig:
    argv = ["train", "--robots", str(ROBOTS), "--episodes", str(episodes), "--steps", str(STEPS)]
    argv += ["--seed", "3", "--runs-dir", str(runs_dir), "--name", name]
    argv += [item for override in LINK_TEST for item in ("--set", override)]
    run = resolve_config(cli.build_parser().parse_args(argv))
    prepare_run_dir(run, resume=False)
    return run


class Background:
    """``train_graph`` in a thread, so the scenario can change links and kill nodes meanwhile."""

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
        except BaseException as exc:  # re-raised in the scenario's thread by join()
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


# -- reading a run's journals (the scenarios and the tests) ------------------------------------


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


# -- the scenarios -----------------------------------------------------------------------------


def radio(net: netns.SwarmNet, runs_dir: Path) -> dict[str, Any]:
    """Three episodes, nothing changed: the radios' byte and drop counters around the run."""
    run = run_config(runs_dir, "radio", episodes=3)
    before = [net.radio_bytes(r) for r in range(ROBOTS)]
    summary = Background(run, net).join(timeout_s=420)
    wire = [
        {d: net.radio_bytes(r)[d] - before[r][d] for d in ("up", "down")} for r in range(ROBOTS)
    ]
    drops = [net.radio_drops(r) for r in range(ROBOTS)]
    return {"run_dir": str(run.run_dir), "summary": summary, "wire": wire, "drops": drops}


def drop(net: netns.SwarmNet, runs_dir: Path) -> dict[str, Any]:
    """Robot 1 goes out of range once it has merged round 1, and back once round 2 is closed;
    three episodes: round 3 is the one it rejoins."""
    run = run_config(runs_dir, "drop", episodes=3)
    swarm = Background(run, net, transfer_deadline_s=40.0)
    swarm.wait_until(lambda: 1 in merged_rounds(run.run_dir, 1), 240, "robot 1 merged round 1")
    net.radio_loss(1, 100)
    swarm.wait_until(lambda: len(rounds(run.run_dir)) >= 2, 240, "round 2")
    net.radio_loss(1, RADIO["loss_percent"])
    summary = swarm.join(timeout_s=420)
    return {"run_dir": str(run.run_dir), "summary": summary}


def kill(net: netns.SwarmNet, runs_dir: Path) -> dict[str, Any]:
    """``kill -9`` of the aggregator once round 1 is closed (round 2 open, often holding a kept
    upload: rounds close seconds apart, so waiting for one is a race), then of robot 1's agent
    once it has checkpointed its second episode: once the "latest" pointer names it (the
    checkpoint's folder exists while it is still being written; a CI run killed it then). Three
    episodes: after both restarts, round 3 runs with every node back."""
    run = run_config(runs_dir, "kill", episodes=3)
    swarm = Background(run, net, restarts=2, checkpoint_every=1)
    aggregator = f"run_dir:={run.run_dir / 'aggregator'}"
    checkpoints = run.run_dir / "robot_1" / "checkpoints"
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
    return {"run_dir": str(run.run_dir), "summary": summary, "killed_after": killed_after}


SCENARIOS: dict[str, Callable[[netns.SwarmNet, Path], dict[str, Any]]] = {
    "radio": radio,
    "drop": drop,
    "kill": kill,
}


def main(argv: list[str]) -> int:
    name, runs_dir, result_path = argv
    with netns.swarm_star(ROBOTS) as net:
        for robot in range(ROBOTS):
            net.shape_radio(robot, **RADIO)
        result = SCENARIOS[name](net, Path(runs_dir))
    listed = netns._run(["ip", "netns", "list"])
    result["namespaces_left"] = [ns for ns in net.namespaces if ns in listed]
    Path(result_path).write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
