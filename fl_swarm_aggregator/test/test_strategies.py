from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from fl_swarm_agent.budget import CommLedger, cycle_bytes
from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.replay_buffer import Transition
from fl_swarm_agent.strategies import RobotStrategy, make_robot_strategy
from fl_swarm_aggregator.strategies import ServerStrategy, make_server_strategy
from fl_swarm_msgs_py.wire import (
    Encoding,
    ExperienceDownload,
    GlobalModel,
    Message,
    ModelUpload,
    encode,
)

MakeConfig = Callable[..., AgentConfig]


def _episode(robot: RobotStrategy, stream: np.random.Generator) -> float:
    """One synthetic episode of ``steps_per_episode`` steps, ending by time limit."""
    agent = robot.agent
    steps = agent.config.training.steps_per_episode
    obs = stream.uniform(size=agent.config.network.obs_dim)
    total = 0.0
    for t in range(steps):
        action = agent.act(obs)
        next_obs = stream.uniform(size=obs.shape)
        reward = float(next_obs[0] - action[0])
        agent.observe(Transition(obs, action, reward, next_obs, False, t == steps - 1))
        if robot.trains_locally:
            agent.update()
        total += reward
        obs = next_obs
    return total


class Swarm:
    """A minimal in-process runner: robots and server share the strategy classes."""

    def __init__(self, config: AgentConfig, *, budget: int = 0, period: int = 1) -> None:
        n = config.training.num_robots
        self.ledgers = [CommLedger(budget_bytes=budget) for _ in range(n)]
        self.robots = [
            make_robot_strategy(
                DDPGAgent(config, robot_id=i), period=period, ledger=self.ledgers[i]
            )
            for i in range(n)
        ]
        self.server_ledger = CommLedger()
        self.server: ServerStrategy = make_server_strategy(config, ledger=self.server_ledger)
        self.streams = [np.random.default_rng(100 + i) for i in range(n)]
        self.episodes = 0
        self.uploads: list[Message] = []
        self.downloads: list[Message] = []

    def run_episode(self, now: float = 0.0, skip: tuple[int, ...] = ()) -> None:
        self.episodes += 1
        uploads = []
        for i, robot in enumerate(self.robots):
            ret = _episode(robot, self.streams[i])
            if i not in skip:
                uploads += robot.end_of_episode(self.episodes, {"episodic_return": ret})
        self.uploads += uploads
        out: list[Message] = []
        for message in uploads:
            out += self.server.handle(message, now)
        out += self.server.poll(now)
        self.deliver(out)

    def deliver(self, out: list[Message]) -> None:
        for message in out:
            if isinstance(message, GlobalModel | ExperienceDownload):
                self.downloads.append(message)
                for robot in self.robots:
                    robot.receive(message)


def test_flddpg_soft_weight_update_against_hand_computed_average(make_config: MakeConfig) -> None:
    # Prepare
    swarm = Swarm(make_config(federated={"strategy": "flddpg"}))

    # Execute
    swarm.run_episode()

    # Assert: θ_i ← 0.5 θ_i + 0.5 mean_k θ_k for every tensor of every robot.
    uploads = [u for u in swarm.uploads if isinstance(u, ModelUpload)]
    assert sorted(u.robot_id for u in uploads) == [0, 1, 2, 3]
    (global_model,) = swarm.downloads
    assert isinstance(global_model, GlobalModel) and global_model.contributors == (0, 1, 2, 3)
    for robot in swarm.robots:
        mine = next(u for u in uploads if u.robot_id == robot.robot_id).tensors
        merged = robot.agent.get_weights()
        for name in ("actor.fc1.weight", "critic.fc_out.bias"):
            average = np.mean([u.tensors[name] for u in uploads], axis=0)
            np.testing.assert_allclose(merged[name], 0.5 * mine[name] + 0.5 * average, atol=1e-6)


def test_hard_fedavg_makes_robots_identical(make_config: MakeConfig) -> None:
    swarm = Swarm(make_config(federated={"strategy": "flddpg", "soft_update_tau": 0.0}))
    swarm.run_episode()
    first = swarm.robots[0].agent.get_weights()
    for robot in swarm.robots[1:]:
        other = robot.agent.get_weights()
        assert all(np.allclose(first[k], other[k], atol=1e-6) for k in first)


def test_snddpg_robots_act_with_the_server_network(make_config: MakeConfig) -> None:
    # Prepare
    swarm = Swarm(make_config(federated={"strategy": "snddpg"}))
    before = [robot.agent.updates for robot in swarm.robots]

    # Execute
    swarm.run_episode()
    swarm.run_episode()

    # Assert
    server_weights = swarm.server.learner.get_weights()  # type: ignore[attr-defined]
    assert swarm.server.learner.updates > 0  # type: ignore[attr-defined]
    assert len(swarm.server.shared_memory) == 2 * 4 * 10  # type: ignore[attr-defined]
    for robot, updates in zip(swarm.robots, before, strict=True):
        assert not robot.trains_locally and robot.agent.updates == updates
        weights = robot.agent.get_weights()
        assert all(np.array_equal(weights[k], server_weights[k]) for k in weights)


def test_seddpg_pooled_experience_reaches_every_replay(make_config: MakeConfig) -> None:
    # Execute
    swarm = Swarm(make_config(federated={"strategy": "seddpg"}))
    swarm.run_episode()

    # Assert: each robot holds its own 10 transitions plus a 10-transition pooled sample.
    (download,) = swarm.downloads
    assert isinstance(download, ExperienceDownload) and download.tensors["obs"].shape == (10, 26)
    assert all(len(robot.agent.replay) == 20 for robot in swarm.robots)
    assert all(robot.agent.steps == 10 for robot in swarm.robots)


def test_iddpg_never_communicates(make_config: MakeConfig) -> None:
    swarm = Swarm(make_config(federated={"strategy": "iddpg"}))
    swarm.run_episode()
    assert swarm.uploads == [] and swarm.downloads == []
    assert all(ledger.spent() == 0 for ledger in swarm.ledgers)


@pytest.mark.parametrize("strategy", ["flddpg", "snddpg", "seddpg"])
def test_ledger_charges_exact_encoded_sizes_both_sides(
    make_config: MakeConfig, strategy: str
) -> None:
    # Execute
    swarm = Swarm(make_config(federated={"strategy": strategy}))
    swarm.run_episode()

    # Assert
    up = len(encode(swarm.uploads[0], Encoding.FLOAT32))
    down = len(encode(swarm.downloads[0], Encoding.FLOAT32))
    rows = swarm.ledgers[0].rows()
    assert [(r["direction"], r["bytes"]) for r in rows] == [("up", up), ("down", down)]
    assert swarm.server_ledger.spent(0) == up + down
    assert swarm.server_ledger.spent() == sum(ledger.spent() for ledger in swarm.ledgers)


def test_budget_exhaustion_stops_syncing_and_training_goes_on(make_config: MakeConfig) -> None:
    # Prepare: room for one and a half FLDDPG cycles per robot.
    config = make_config(federated={"strategy": "flddpg"})
    cycle = cycle_bytes("flddpg", 1, config, Encoding.FLOAT32).total
    swarm = Swarm(config, budget=int(1.5 * cycle))

    # Execute
    for _ in range(3):
        swarm.run_episode()

    # Assert
    assert len(swarm.downloads) == 1
    assert all(robot.budget_exhausted and robot.trains_locally for robot in swarm.robots)
    assert all(ledger.spent(r) <= 1.5 * cycle for r, ledger in enumerate(swarm.ledgers))
    assert all(robot.agent.updates == 5 for robot in swarm.robots)  # steps 10, 15, ..., 30


def test_snddpg_robot_trains_locally_after_the_budget(make_config: MakeConfig) -> None:
    config = make_config(federated={"strategy": "snddpg"})
    cycle = cycle_bytes("snddpg", 1, config, Encoding.FLOAT32).total
    swarm = Swarm(config, budget=int(1.5 * cycle))
    swarm.run_episode()
    updates = swarm.robots[0].agent.updates
    swarm.run_episode()
    assert swarm.robots[0].trains_locally and swarm.robots[0].agent.updates > updates


def test_partial_participation_on_timeout(make_config: MakeConfig) -> None:
    # Prepare: robots 1 and 3 miss the round; the quorum of 4 is never reached.
    swarm = Swarm(make_config(federated={"strategy": "flddpg", "round_timeout_s": 5.0}))

    # Execute
    swarm.run_episode(now=0.0, skip=(1, 3))
    before_timeout = list(swarm.downloads)
    swarm.deliver(swarm.server.poll(now=5.0))

    # Assert
    assert before_timeout == []
    (global_model,) = swarm.downloads
    assert isinstance(global_model, GlobalModel) and global_model.contributors == (0, 2)
    assert swarm.server.history[0].missing == (1, 3)


def test_server_survives_garbage_and_bad_uploads(make_config: MakeConfig) -> None:
    # Prepare
    config = make_config(federated={"strategy": "flddpg"})
    server = make_server_strategy(config)
    agent = DDPGAgent(config)
    weights = agent.get_weights()
    weights["actor.fc1.weight"] = np.zeros((3, 3), np.float32)
    bad_shape = ModelUpload(
        robot_id=0, round=1, strategy="flddpg", tensors=weights, num_samples=1, metrics={}
    )
    unknown = ModelUpload(
        robot_id=42,
        round=1,
        strategy="flddpg",
        tensors=agent.get_weights(),
        num_samples=1,
        metrics={},
    )

    # Execute
    out = server.handle_bytes(b"not a payload", 0.0)
    out += server.handle_bytes(encode(bad_shape), 0.0)
    out += server.handle(unknown, 0.0)

    # Assert
    assert out == []
    assert server.rejected() == {"wire_bad_magic": 1, "bad_tensors": 1, "unknown_robot": 1}


def test_replayed_and_duplicate_uploads_do_not_spend_the_robots_budget(
    make_config: MakeConfig,
) -> None:
    # Prepare: one round closed; an eavesdropper kept robot 0's genuine round-1 upload.
    swarm = Swarm(make_config(federated={"strategy": "flddpg"}))
    swarm.run_episode()
    replay = next(u for u in swarm.uploads if isinstance(u, ModelUpload) and u.robot_id == 0)
    spent = swarm.server_ledger.spent(0)

    # Execute: it is replayed into the closed round and, relabelled, twice into the open one.
    out = swarm.server.handle(replay, 1.0)
    current = ModelUpload(
        robot_id=0,
        round=2,
        strategy=replay.strategy,
        tensors=replay.tensors,
        num_samples=replay.num_samples,
        metrics={},
    )
    out += swarm.server.handle(current, 1.0)
    out += swarm.server.handle(current, 1.0)

    # Assert: only the one upload the open round took is charged.
    assert swarm.server.rejected() == {"late": 1, "duplicate": 1}
    up = len(encode(current, Encoding.FLOAT32))
    assert swarm.server_ledger.spent(0) == spent + up
    assert len(out) == 1  # the status naming robot 0 in round 2


def test_robot_rejects_downloads_of_the_wrong_round_or_shape(make_config: MakeConfig) -> None:
    # Prepare
    config = make_config(federated={"strategy": "flddpg"})
    robot = make_robot_strategy(DDPGAgent(config))
    robot.end_of_episode(1)
    before = robot.agent.get_weights()
    wrong_round = GlobalModel(round=7, strategy="flddpg", tensors=before, contributors=(0,))
    other = DDPGAgent(make_config(network={"hidden_sizes": [8, 8]})).get_weights()
    wrong_shape = GlobalModel(round=1, strategy="flddpg", tensors=other, contributors=(0,))

    # Execute
    applied = [
        robot.receive(wrong_round),
        robot.receive(wrong_shape),
        robot.receive_bytes(encode(wrong_shape)[:-10]),
    ]

    # Assert
    assert applied == [False, False, False]
    assert dict(robot.rejected) == {"wrong_round": 1, "bad_tensors": 1, "wire_truncated": 1}
    after = robot.agent.get_weights()
    assert all(np.array_equal(before[k], after[k]) for k in before)


def test_the_server_refuses_an_upload_a_shared_budget_no_longer_covers(
    make_config: MakeConfig,
) -> None:
    # Prepare: two robots share one budget (scope 'total') of 1.25 cycles. Robot 0's cycle fits;
    # robot 1's, on top of robot 0's upload, does not, though robot 1, which sees only its own
    # bytes, uploads: only the server, which sees every robot's, can refuse it.
    sections = {"training": {"num_robots": 2}, "federated": {"strategy": "flddpg"}}
    cycle = cycle_bytes("flddpg", 1, make_config(**sections), Encoding.FLOAT32).total
    config = make_config(
        training={"num_robots": 2},
        federated={
            "strategy": "flddpg",
            "sync_period": 1,
            "budget_scope": "total",
            "budget_bytes": int(1.25 * cycle),
        },
    )
    robots = [
        make_robot_strategy(DDPGAgent(config, robot_id=i), ledger=CommLedger.for_run(config))
        for i in range(2)
    ]
    server = make_server_strategy(config, ledger=CommLedger.for_run(config))
    first, second = (robot.end_of_episode(1, {"reward": 0.0, "steps": 1.0}) for robot in robots)

    # Execute
    takes = [server.will_accept(first[0])]
    server.handle(first[0], now=0.0)
    takes.append(server.will_accept(second[0]))
    refused = server.handle(second[0], now=0.0)

    # Assert: robot 1 is refused before the collector sees it, and charged nothing.
    assert takes == [True, False] and refused == []
    assert server.rejected() == {"over_budget": 1}
    assert server.last_refusal.startswith("robot 1 round 1: needs ")
    assert set(server.collector.payloads) == {0}
    assert server.ledger is not None and server.ledger.spent(1) == 0
    assert server.ledger.spent() == len(encode(first[0], Encoding.FLOAT32))
