from __future__ import annotations

import csv
import dataclasses
import json
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from fl_swarm_agent.budget import (
    UPLOAD_METRICS,
    WIDEST_FLOAT,
    CommLedger,
    cycle_bytes,
    experience_tensors,
    model_tensors,
    plan,
    sync_period,
)
from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.strategies import make_robot_strategy
from fl_swarm_msgs_py.wire import (
    Encoding,
    ExperienceUpload,
    GlobalModel,
    ModelUpload,
    encode,
)

MB = 1_000_000
MakeConfig = Callable[..., AgentConfig]


@pytest.mark.parametrize(
    ("cycle_mb", "expected"),
    [(1.1, 1), (2.95, 3), (4.8, 5)],
    ids=["FLDDPG 1.1 MB", "SNDDPG 2.95 MB", "SEDDPG 4.8 MB"],
)
def test_paper_sizes_give_the_paper_periods(cycle_mb: float, expected: int) -> None:
    # 120 × 1.1 = 132 ≤ 132; 40 × 2.95 = 118 (p = 2: 177); 24 × 4.8 = 115.2 (p = 4: 144)
    assert sync_period(132 * MB, 120, lambda p: round(cycle_mb * MB)) == expected


def test_unaffordable_and_unlimited() -> None:
    assert sync_period(1000, 120, lambda p: 10**9) is None
    assert sync_period(0, 120, lambda p: 10**9) == 1


@pytest.mark.parametrize("encoding", list(Encoding))
def test_cycle_sizes_are_the_encoded_lengths_of_the_largest_headers(encoding: Encoding) -> None:
    # Prepare: 4 robots × 120 episodes; at period 1 the last round is 120.
    config = AgentConfig()
    model = model_tensors(config)
    widest = dict.fromkeys(UPLOAD_METRICS, WIDEST_FLOAT)
    up = ModelUpload(
        robot_id=3,
        round=120,
        strategy="flddpg",
        tensors=model,
        num_samples=config.replay.capacity,
        metrics=widest,
    )
    down = GlobalModel(round=120, strategy="flddpg", tensors=model, contributors=(0, 1, 2, 3))
    experience = ExperienceUpload(robot_id=3, round=60, tensors=experience_tensors(2048, 26, 2))

    # Execute
    fl = cycle_bytes("flddpg", 1, config, encoding)
    sn = cycle_bytes("snddpg", 2, config, encoding)

    # Assert
    assert fl.up == len(encode(up, encoding)) and fl.down == len(encode(down, encoding))
    assert sn.up == len(encode(experience, encoding))
    assert sn.down == len(encode(dataclasses.replace(down, round=60, strategy="snddpg"), encoding))
    assert cycle_bytes("iddpg", 1, config, encoding).total == 0
    assert len(json.dumps(WIDEST_FLOAT)) == 24 == len(repr(-1.2345678901234567e-100))


def test_a_budget_of_exactly_the_planned_total_affords_every_planned_round(
    make_config: MakeConfig,
) -> None:
    # Prepare: robot 3 of 4 syncing every episode for 12 episodes, under exactly the bytes
    # the plan says that takes. Rounds 10-12, all four contributors and real metrics make
    # the messages larger than robot 0's first round; the plan was sized with those and the
    # twelfth round used to be refused (11 rounds), and a download could overshoot the budget.
    base = make_config(training={"episodes": 12, "num_robots": 4})
    budget = plan("flddpg", apply_overrides(base, ["federated.budget_bytes=0"]), Encoding.FLOAT32)
    exact = 12 * budget.cycle.total
    config = apply_overrides(base, [f"federated.budget_bytes={exact}"])
    ledger = CommLedger(budget_bytes=exact)
    robot = make_robot_strategy(DDPGAgent(config, robot_id=3), ledger=ledger)

    # Execute
    rounds = 0
    for episode in range(1, 13):
        metrics = {"reward": -87.12345678901234, "steps": 1024.0}
        for upload in robot.end_of_episode(episode, metrics):
            assert isinstance(upload, ModelUpload)
            download = GlobalModel(
                round=upload.round,
                strategy="flddpg",
                tensors=upload.tensors,
                contributors=(0, 1, 2, 3),
            )
            rounds += robot.receive(download)

    # Assert
    assert plan("flddpg", config, Encoding.FLOAT32).period == 1
    assert rounds == 12
    assert ledger.spent(3) <= exact


def test_a_robot_uploads_only_the_metrics_the_plan_sizes(make_config: MakeConfig) -> None:
    # Prepare: one 3-step FLDDPG episode of a robot that does not move.
    from fl_swarm_agent.observation import ScanGeometry
    from fl_swarm_agent.robot import RobotController

    config = make_config(
        training={"steps_per_episode": 3, "episodes": 2}, federated={"sync_period": 1}
    )
    robot = RobotController(1, config, clock=lambda: 0.0)
    geometry = ScanGeometry(
        angle_min=0.0, angle_increment=2 * np.pi / 360, range_min=0.12, range_max=3.5
    )
    scan = np.full(360, np.inf, np.float32)

    # Execute
    decisions = [
        robot.on_observation(scan, geometry, (0.0, 0.0, 0.0), (2.0, 0.0), 0.1 * k) for k in range(4)
    ]

    # Assert
    (upload,) = decisions[-1].outgoing
    assert isinstance(upload, ModelUpload)
    assert set(upload.metrics) == set(UPLOAD_METRICS)
    assert len(encode(upload)) <= cycle_bytes("flddpg", 1, config, Encoding.FLOAT32).up


def test_float32_model_is_four_bytes_per_parameter() -> None:
    parameters = sum(v.size for v in model_tensors(AgentConfig()).values())
    size = cycle_bytes("flddpg", 1, AgentConfig(), Encoding.FLOAT32).down
    assert parameters == 555_523  # actor + critic; the action bounds are settings, not sent
    assert 4 * parameters < size < 4 * parameters + 10_000


def test_plan_under_132_mb_float32() -> None:
    # Our float32 actor + critic (2.22 MB one way) cannot sync every episode under 132 MB.
    config = AgentConfig()
    fl = plan("flddpg", config, Encoding.FLOAT32)
    assert fl.period == 5 and fl.total_bytes <= 132 * MB
    assert (120 // 4) * cycle_bytes("flddpg", 4, config, Encoding.FLOAT32).total > 132 * MB


def test_ledger_budget_rows_and_csv(tmp_path: Path) -> None:
    # Prepare
    ledger = CommLedger(budget_bytes=10_000)
    small = GlobalModel(
        round=1, strategy="flddpg", tensors={"w": np.zeros(100, np.float32)}, contributors=(0, 1)
    )
    size = len(encode(small))

    # Execute
    ledger.charge(0, "down", "flddpg", small)
    ledger.charge(1, "down", "flddpg", small)
    ledger.charge(0, "down", "flddpg", small)
    ledger.write_csv(tmp_path / "ledger.csv")

    # Assert
    assert ledger.spent(0) == 2 * size and ledger.spent() == 3 * size
    assert ledger.remaining(0) == 10_000 - 2 * size
    assert ledger.can_afford(1, 10_000 - size) and not ledger.can_afford(1, 10_001 - size)
    assert ledger.totals()[0] == {
        "robot_id": 0,
        "direction": "down",
        "strategy": "flddpg",
        "bytes": 2 * size,
        "messages": 2,
    }
    with open(tmp_path / "ledger.csv", encoding="utf-8") as stream:
        rows = list(csv.DictReader(stream))
    assert [int(r["robot_cumulative"]) for r in rows] == [size, size, 2 * size]
    assert rows[-1]["total_cumulative"] == str(3 * size)


def test_total_scope_shares_one_budget() -> None:
    ledger = CommLedger(budget_bytes=5000, scope="total")
    msg = GlobalModel(
        round=1, strategy="x", tensors={"w": np.zeros(10, np.float32)}, contributors=()
    )
    ledger.charge(0, "up", "x", msg)
    assert ledger.remaining(1) == 5000 - len(encode(msg))


@pytest.mark.parametrize(
    ("strategy", "period"), [("flddpg", 5), ("snddpg", 3), ("seddpg", 1), ("iddpg", 0)]
)
def test_default_robot_strategy_takes_the_budget_period(strategy: str, period: int) -> None:
    # Prepare: paper defaults, float32, 132 MB per robot, sync_period 0 = derive.
    from fl_swarm_agent.config import apply_overrides
    from fl_swarm_agent.ddpg import DDPGAgent
    from fl_swarm_agent.strategies import make_robot_strategy

    config = apply_overrides(AgentConfig(), {"federated.strategy": strategy, "replay.capacity": 8})

    # Execute
    robot = make_robot_strategy(DDPGAgent(config))

    # Assert
    assert robot.period == period
