"""A spent budget refuses the same uploads in one process and through the ROS graph.

Both runs serve the robots with the same server strategy and ledger
(:mod:`fl_swarm_aggregator.strategies`, ``ServerLedger.for_run``), so the aggregator node and the
in-process runner apply one acceptance rule to the same bytes.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import pytest

from fl_swarm_agent.budget import cycle_bytes
from fl_swarm_aggregator.server_checkpoint import LEDGER_CSV, REJECTIONS_CSV
from fl_swarm_aggregator.strategies import OVER_BUDGET
from fl_swarm_bringup import cli
from fl_swarm_bringup.in_process import InProcessSwarm
from fl_swarm_bringup.reports import load_transfers
from fl_swarm_bringup.run_config import resolve_config
from fl_swarm_msgs_py.wire import Encoding

pytestmark = [pytest.mark.ros, pytest.mark.slow]

sys.path.insert(0, str(Path(__file__).resolve().parent))

from swarm_runs import run_config, train_argv  # noqa: E402

ROBOTS, EPISODES, STEPS = 2, 2, 20
SHARED = ("federated.budget_scope=total", "federated.round_timeout_s=4.0")
"""One budget for the swarm: a robot sees only its own bytes, the server everyone's. A round
waits 4 s for its last upload; a refused robot gives up on its round after 8 s."""


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as stream:
        return list(csv.DictReader(stream))


def _charges(rows: list[dict[str, object]]) -> list[tuple[int, str, int, str, int]]:
    """(robot, direction, round, kind, bytes) per charge, in an order arrival does not set (two
    robots' uploads of one lockstep step reach the aggregator in either order)."""
    return sorted(
        (
            int(str(r["robot_id"])),
            str(r["direction"]),
            int(str(r["round"])),
            str(r["kind"]),
            int(str(r["bytes"])),
        )
        for r in rows
    )


def test_a_spent_shared_budget_refuses_the_same_uploads_both_ways(tmp_path):
    # Prepare: a shared budget of 2.5 FLDDPG cycles. Round 1 (two cycles) fits; in round 2
    # neither robot's cycle does any more, though each, by its own count (one cycle spent),
    # uploads.
    probe = resolve_config(
        cli.build_parser().parse_args(train_argv(tmp_path, "probe", ROBOTS, EPISODES, STEPS))
    )
    encoding = Encoding(probe.learning.federated.encoding)
    cycle = cycle_bytes("flddpg", 1, probe.learning, encoding).total
    extra = (*SHARED, f"federated.budget_bytes={5 * cycle // 2}")
    argv = train_argv(tmp_path, "graph", ROBOTS, EPISODES, STEPS, *extra)
    graph = resolve_config(cli.build_parser().parse_args(argv))
    inproc = run_config(tmp_path, "inproc", ROBOTS, EPISODES, STEPS, *extra)

    # Execute
    assert cli.main(argv) == 0
    swarm = InProcessSwarm(inproc.learning, inproc.sim.to_arena_config(), tensorboard=False)
    result = swarm.run()

    # Assert: the aggregator refused both round-2 uploads for the budget, and nothing else.
    server_dir = graph.run_dir / "aggregator"
    rejections = _rows(server_dir / REJECTIONS_CSV)
    refused = sorted((int(r["robot_id"]), int(r["round"])) for r in rejections)
    assert [r["reason"] for r in rejections] == [OVER_BUDGET, OVER_BUDGET]
    assert refused == [(0, 2), (1, 2)]
    # The in-process server refused the same: the same counts, the same charges (the refused
    # uploads are in the robots' ledgers, not in the server's), the same robot-side bytes.
    server = result.server
    assert server is not None and server.ledger is not None
    assert server.rejected() == {OVER_BUDGET: 2}
    assert _charges(server.ledger.rows()) == _charges(_rows(server_dir / LEDGER_CSV))
    robot_rows = [row for c in result.controllers for row in c.ledger.rows()]
    graph_robot = sorted(
        (t.robot_id, t.direction, t.round, t.bytes) for t in load_transfers(graph.run_dir)
    )
    assert sorted((r[0], r[1], r[2], r[4]) for r in _charges(robot_rows)) == graph_robot
    server_ups = {(r[0], r[2]) for r in _charges(server.ledger.rows()) if r[1] == "up"}
    robot_ups = {(r[0], r[2]) for r in _charges(robot_rows) if r[1] == "up"}
    assert sorted(robot_ups - server_ups) == refused
    assert server.ledger.spent() <= 5 * cycle // 2
