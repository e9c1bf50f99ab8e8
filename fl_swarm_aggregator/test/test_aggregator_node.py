"""The aggregator node on the test's isolated domain: real topics, real payloads, no sleeps.

Most tests run the node in the test's process, next to a robot-side test node, both spun by one
executor; the parameter test starts it as its own process. Every wait is on a condition.
"""

from __future__ import annotations

import csv
import dataclasses
import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from fl_swarm_agent.budget import model_tensors
from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.wire import (
    ExperienceDownload,
    ExperienceUpload,
    GlobalModel,
    Message,
    ModelUpload,
    RoundStatus,
    decode,
    encode,
)

from graph_wait import wait_for_subscribers, wait_until

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
PACKAGES = (
    "fl_swarm_msgs_py",
    "fl_swarm_agent",
    "fl_swarm_aggregator",
    "fl_swarm_sim",
    "whycode_localiser",
)
TWO_ROBOTS = [
    "network.hidden_sizes=[16, 16]",
    "training.num_robots=2",
    "federated.min_participants=2",
    "federated.strategy=flddpg",
    "federated.budget_bytes=0",
]
WAIT_S = 20.0
RESTART_WAIT_S = 120.0
"""How long a restarted node process may take to start, resume and republish."""


def small_config(overrides: list[str]) -> AgentConfig:
    return apply_overrides(AgentConfig(), overrides)


def model_upload(
    config: AgentConfig, robot_id: int, round_: int, fill: float, first: Any = None
) -> ModelUpload:
    """Every tensor ``fill``; the first tensor ``first`` if given."""
    tensors = {
        name: np.full(a.shape, fill, np.float32) for name, a in model_tensors(config).items()
    }
    if first is not None:
        name = next(iter(tensors))
        tensors[name] = np.asarray(first, np.float32).reshape(tensors[name].shape)
    return ModelUpload(
        robot_id=robot_id,
        round=round_,
        strategy="flddpg",
        tensors=tensors,
        num_samples=10,
        metrics={"reward": 1.0},
    )


class Robots:
    """The robot side of the federated topics in one test node: publishers and collectors."""

    def __init__(self, make_node: Any, context: Any) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from std_msgs.msg import UInt8MultiArray

        from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS

        self.context = context
        self.node = make_node("test_robots")
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.pubs = {
            topic: self.node.create_publisher(UInt8MultiArray, topic, FEDERATED_TOPIC_QOS[topic])
            for topic in (topics.MODEL_UPLOAD, topics.EXPERIENCE_UPLOAD)
        }
        self.received: dict[str, list[tuple[Message, int]]] = {}
        for topic in (topics.GLOBAL_MODEL, topics.EXPERIENCE_DOWNLOAD, topics.ROUND_STATUS):
            self.listen(topic)
        self.aggregators: list[Any] = []

    def listen(self, topic: str, key: str | None = None) -> None:
        from std_msgs.msg import UInt8MultiArray

        from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS
        from fl_swarm_msgs_py.ros_bridge import from_ros

        store = self.received.setdefault(key or topic, [])

        def callback(msg: UInt8MultiArray) -> None:
            payload = from_ros(msg)
            store.append((decode(payload), len(payload)))

        self.node.create_subscription(UInt8MultiArray, topic, callback, FEDERATED_TOPIC_QOS[topic])

    def start(self, **params: Any) -> Any:
        """An aggregator node with ``params``, spun by this executor, its upload topics matched."""
        from rclpy.parameter import Parameter

        from fl_swarm_aggregator.aggregator_node import AggregatorNode

        overrides = [
            Parameter(name, Parameter.Type.STRING_ARRAY, value)
            if name == "overrides"
            else Parameter(name, value=value)
            for name, value in params.items()
        ]
        node = AggregatorNode(context=self.context, parameter_overrides=overrides)
        self.aggregators.append(node)
        self.executor.add_node(node)
        for publisher in self.pubs.values():
            wait_for_subscribers(publisher)
        return node

    def stop(self, node: Any) -> None:
        self.executor.remove_node(node)
        node.destroy_node()
        self.aggregators.remove(node)

    def send(self, payload: bytes, topic: str = topics.MODEL_UPLOAD) -> None:
        from fl_swarm_msgs_py.ros_bridge import to_ros

        self.pubs[topic].publish(to_ros(payload))

    def spin_until(
        self, condition: Callable[[], bool], what: str, timeout_s: float = WAIT_S
    ) -> None:
        wait_until(condition, timeout_s, what, lambda t: self.executor.spin_once(timeout_sec=t))

    def messages(self, key: str, kind: type | None = None) -> list[Any]:
        return [m for m, _ in self.received.get(key, []) if kind is None or isinstance(m, kind)]

    def wait_for(self, key: str, kind: type, round_: int, timeout_s: float = WAIT_S) -> Any:
        self.spin_until(
            lambda: any(m.round == round_ for m in self.messages(key, kind)),
            f"{kind.__name__} of round {round_} on {key}",
            timeout_s,
        )
        return next(m for m in self.messages(key, kind) if m.round == round_)

    def close(self) -> None:
        for node in list(self.aggregators):
            self.stop(node)
        self.executor.shutdown()


@pytest.fixture
def robots(make_node: Any, rclpy_context: Any) -> Iterator[Robots]:
    harness = Robots(make_node, rclpy_context)
    try:
        yield harness
    finally:
        harness.close()


def aggregated(robots: Robots, round_: int) -> RoundStatus:
    """The 'aggregated' status that announced the close of ``round_``."""
    text = f"round {round_} closed"
    robots.spin_until(
        lambda: any(text in s.message for s in robots.messages(topics.ROUND_STATUS, RoundStatus)),
        f"status of round {round_} closing",
    )
    return next(s for s in robots.messages(topics.ROUND_STATUS) if text in s.message)


def ledger_rows(run_dir: Path) -> list[dict[str, str]]:
    return read_rows(run_dir / "server_ledger.csv")


# ---------------------------------------------------------------------------------------------


def test_flddpg_round_publishes_the_average(robots: Robots, tmp_path: Path) -> None:
    # Prepare: robot 0 sends ones and 0..n-1 in its first tensor, robot 1 -0.5 and 3 × that.
    config = small_config(TWO_ROBOTS)
    node = robots.start(overrides=TWO_ROBOTS, run_dir=str(tmp_path))
    first_name, first = next(iter(model_tensors(config).items()))
    ramp = np.arange(first.size, dtype=np.float32)
    uploads = [
        encode(model_upload(config, 0, 1, 1.0, first=ramp)),
        encode(model_upload(config, 1, 1, -0.5, first=3.0 * ramp)),
    ]

    # Execute
    for payload in uploads:
        robots.send(payload)
    model = robots.wait_for(topics.GLOBAL_MODEL, GlobalModel, 1)
    status = aggregated(robots, 1)

    # Assert: (1 + -0.5) / 2 = 0.25 everywhere, (k + 3k) / 2 = 2k in the first tensor.
    assert model.contributors == (0, 1) and model.strategy == "flddpg"
    assert model.tensors.keys() == model_tensors(config).keys()
    for name, tensor in model.tensors.items():
        if name == first_name:
            np.testing.assert_array_equal(tensor.reshape(-1), 2.0 * ramp)
        else:
            np.testing.assert_array_equal(tensor, np.full(tensor.shape, 0.25, np.float32))
    assert status.state == "aggregated"
    assert "closed by quorum with [0, 1], missing []" in status.message
    model_bytes = next(n for m, n in robots.received[topics.GLOBAL_MODEL] if m.round == 1)
    rows = ledger_rows(tmp_path)
    assert [(r["robot_id"], r["direction"], int(r["bytes"])) for r in rows] == [
        ("0", "up", len(uploads[0])),
        ("1", "up", len(uploads[1])),
        ("0", "down", model_bytes),
        ("1", "down", model_bytes),
    ]
    assert (tmp_path / "aggregator" / "round_000001" / "state.json").exists()
    assert node.rejected() == {}


def test_bad_input_is_counted_and_the_next_rounds_still_aggregate(robots: Robots) -> None:
    # Prepare
    config = small_config(TWO_ROBOTS)
    node = robots.start(overrides=TWO_ROBOTS)
    good = [encode(model_upload(config, robot, 1, float(robot))) for robot in (0, 1)]
    tensors = dict(model_upload(config, 1, 1, 0.0).tensors)
    name = next(iter(tensors))
    tensors[name] = np.zeros((3, 3), np.float32)
    wrong_shape = ModelUpload(
        robot_id=1, round=1, strategy="flddpg", tensors=tensors, num_samples=1, metrics={}
    )

    # Execute: five bad payloads, a valid round, a repeat of it, the next round, a replay.
    robots.send(b"\x00garbage, not a payload")
    robots.send(good[0][: len(good[0]) // 2])
    robots.send(encode(model_upload(config, 7, 1, 0.0)))
    robots.send(encode(wrong_shape))
    robots.send(good[0], topic=topics.EXPERIENCE_UPLOAD)
    robots.spin_until(lambda: sum(node.rejected().values()) == 5, "five rejections")
    for payload in good:
        robots.send(payload)
    first = robots.wait_for(topics.GLOBAL_MODEL, GlobalModel, 1)
    # The same upload once its round has closed: a robot that lost the download asks again.
    robots.send(good[1])
    robots.spin_until(
        lambda: node.answered_repeats["download"] == 1, "the download published again"
    )
    for robot in (0, 1):
        robots.send(encode(model_upload(config, robot, 2, 2.0)))
    second = robots.wait_for(topics.GLOBAL_MODEL, GlobalModel, 2)
    # Round 1 is two rounds old now: the same bytes are a replay, refused as late.
    robots.send(good[1])
    robots.spin_until(lambda: node.rejected().get("late") == 1, "the replay rejected as late")
    assert node.repeats == {topics.MODEL_UPLOAD: 1}

    # Assert
    assert node.rejected() == {
        "wire_bad_magic": 1,
        "wire_truncated": 1,
        "wire_unexpected_kind": 1,
        "unknown_robot": 1,
        "bad_tensors": 1,
        "late": 1,
    }
    assert first.contributors == second.contributors == (0, 1)
    assert np.all(first.tensors[name] == 0.5) and np.all(second.tensors[name] == 2.0)
    assert node.strategy.collector.current_round == 3
    assert "rejected 6 (bad_tensors=1, late=1, unknown_robot=1" in node.status_line()


def test_uploads_above_max_payload_bytes_are_refused_as_oversize(robots: Robots) -> None:
    # Prepare: a cap of exactly the size of robot 0's upload; robot 1's is one byte longer.
    config = small_config(TWO_ROBOTS)
    small = encode(model_upload(config, 0, 1, 0.0))
    large = encode(dataclasses.replace(model_upload(config, 1, 1, 1.0), num_samples=100))
    assert len(large) == len(small) + 1  # "num_samples":100 instead of 10
    node = robots.start(overrides=TWO_ROBOTS, max_payload_bytes=len(small))

    # Execute
    robots.send(large)
    robots.send(small)
    robots.spin_until(lambda: node.rejected().get("wire_oversize") == 1, "the oversize upload")
    robots.spin_until(
        lambda: node.strategy.collector.payloads.keys() == {0}, "robot 0's upload accepted"
    )

    # Assert
    assert node.params.max_payload_bytes == len(small)
    assert node.rejected() == {"wire_oversize": 1}


def test_round_closes_by_timeout_with_the_robots_that_reported(robots: Robots) -> None:
    # Prepare: a round waits for both robots, or for one after the timeout; robot 1 never reports.
    config = small_config(TWO_ROBOTS)
    partial = [*TWO_ROBOTS, "federated.round_timeout_s=1.0", "federated.min_participants=1"]
    node = robots.start(overrides=partial, poll_period_s=0.05)

    # Execute
    sent_at = time.monotonic()
    robots.send(encode(model_upload(config, 0, 1, 0.75)))
    model = robots.wait_for(topics.GLOBAL_MODEL, GlobalModel, 1)
    waited = time.monotonic() - sent_at
    status = aggregated(robots, 1)

    # Assert
    assert waited >= 1.0
    assert model.contributors == (0,)
    assert all(np.all(t == 0.75) for t in model.tensors.values())
    assert "closed by timeout with [0], missing [1]" in status.message
    assert node.strategy.history[-1].reason.value == "timeout"


def test_restart_with_resume_republishes_and_collects_the_next_round(
    robots: Robots, tmp_path: Path
) -> None:
    # Prepare: round 1 closed, robot 0's round-2 upload accepted, one rejection; then a stop.
    config = small_config(TWO_ROBOTS)
    first = robots.start(overrides=TWO_ROBOTS, run_dir=str(tmp_path))
    for robot in (0, 1):
        robots.send(encode(model_upload(config, robot, 1, float(robot))))
    round_one = robots.wait_for(topics.GLOBAL_MODEL, GlobalModel, 1)
    robots.send(b"junk")
    robots.send(encode(model_upload(config, 0, 2, 4.0)))
    robots.spin_until(
        lambda: 0 in first.strategy.collector.payloads and first.rejected(), "round 2 open"
    )
    spent = first.ledger.spent()
    robots.stop(first)

    # Execute: a new node resumes; a late joiner subscribes after it started.
    second = robots.start(overrides=TWO_ROBOTS, run_dir=str(tmp_path), resume=True)
    resumed_round = second.strategy.collector.current_round
    resumed_payloads = sorted(second.strategy.collector.payloads)
    robots.listen(topics.GLOBAL_MODEL, key="late_joiner")
    republished = robots.wait_for("late_joiner", GlobalModel, 1)
    robots.send(encode(model_upload(config, 1, 1, 9.0)))
    robots.spin_until(lambda: second.rejected().get("late") == 1, "round 1 refused as late")
    robots.send(encode(model_upload(config, 1, 2, 6.0)))
    round_two = robots.wait_for(topics.GLOBAL_MODEL, GlobalModel, 2)

    # Assert
    assert resumed_round == 2 and resumed_payloads == [0]
    assert second.rejected() == {"wire_bad_magic": 1, "late": 1}
    assert republished.contributors == (0, 1)
    for name, tensor in round_one.tensors.items():
        np.testing.assert_array_equal(republished.tensors[name], tensor)
    assert round_two.contributors == (0, 1)
    assert all(np.all(t == 5.0) for t in round_two.tensors.values())
    rows = ledger_rows(tmp_path)
    assert [int(r["seq"]) for r in rows] == list(range(len(rows)))
    assert [(r["round"], r["direction"]) for r in rows] == [
        ("1", "up"),
        ("1", "up"),
        ("1", "down"),
        ("1", "down"),
        ("2", "up"),  # robot 0's upload before the restart, charged once
        ("2", "up"),  # (the late round-1 upload was refused and not charged)
        ("2", "down"),
        ("2", "down"),
    ]
    assert sum(int(r["bytes"]) for r in rows[:5]) == spent
    assert (tmp_path / "aggregator" / "latest.json").read_text().count("round_000002") == 1
    with open(tmp_path / "rounds.csv", newline="") as stream:
        rounds = list(csv.DictReader(stream))
    assert [(r["round"], r["reason"], r["contributors"], r["missing"]) for r in rounds] == [
        ("1", "quorum", "0 1", ""),
        ("2", "quorum", "0 1", ""),  # once, though the restart came in the middle of it
    ]
    assert [r["arrivals_s"].split()[0].split(":")[0] for r in rounds] == ["0", "0"]
    assert all(float(r["open_s"]) >= 0 for r in rounds)
    assert float(rounds[1]["opened_unix_s"]) >= float(rounds[0]["closed_unix_s"]) - 1e-3


def test_a_robot_over_its_budget_is_refused_and_charged_nothing_more(robots: Robots) -> None:
    # Prepare: a budget of one and a half cycles per robot.
    config = small_config(TWO_ROBOTS)
    up = len(encode(model_upload(config, 0, 1, 1.0)))
    tensors = model_tensors(config)
    model = GlobalModel(round=1, strategy="flddpg", tensors=tensors, contributors=(0, 1))
    down = len(encode(model))
    budget = (3 * (up + down)) // 2
    node = robots.start(
        overrides=[*TWO_ROBOTS, f"federated.budget_bytes={budget}", "federated.sync_period=1"]
    )

    # Execute
    for robot in (0, 1):
        robots.send(encode(model_upload(config, robot, 1, 1.0)))
    robots.wait_for(topics.GLOBAL_MODEL, GlobalModel, 1)
    for robot in (0, 1):
        robots.send(encode(model_upload(config, robot, 2, 1.0)))
    robots.spin_until(lambda: node.rejected().get("over_budget") == 2, "both refused")

    # Assert
    assert node.rejected() == {"over_budget": 2}
    assert node.ledger.spent(0) == node.ledger.spent(1) == up + down <= budget
    assert node.strategy.collector.payloads == {}
    assert [m.round for m in robots.messages(topics.GLOBAL_MODEL)] == [1]


def test_shared_experience_goes_down_the_experience_topic(robots: Robots) -> None:
    overrides = [
        *TWO_ROBOTS,
        "federated.strategy=seddpg",
        "federated.min_participants=1",
        "federated.round_timeout_s=0.5",
    ]
    robots.start(overrides=overrides, poll_period_s=0.05)
    rng = np.random.default_rng(0)
    n = 6
    upload = ExperienceUpload(
        robot_id=1,
        round=1,
        tensors={
            "obs": rng.uniform(size=(n, 26)).astype(np.float32),
            "action": rng.uniform(size=(n, 2)).astype(np.float32),
            "reward": rng.normal(size=n).astype(np.float32),
            "next_obs": rng.uniform(size=(n, 26)).astype(np.float32),
            "done": np.array([False, True, False, False, False, True]),
        },
    )
    robots.send(encode(upload), topic=topics.EXPERIENCE_UPLOAD)
    download = robots.wait_for(topics.EXPERIENCE_DOWNLOAD, ExperienceDownload, 1)
    sent = {tuple(row) for row in upload.tensors["obs"]}
    assert {tuple(row) for row in download.tensors["obs"]} == sent


def test_iddpg_runs_without_communication_and_rejects_everything(robots: Robots) -> None:
    config = small_config(TWO_ROBOTS)
    node = robots.start(overrides=[*TWO_ROBOTS, "federated.strategy=iddpg"])
    status = robots.wait_for(topics.ROUND_STATUS, RoundStatus, 1)
    robots.send(encode(model_upload(config, 0, 1, 1.0)))
    robots.spin_until(lambda: node.rejected() == {"wrong_kind": 1}, "the upload rejected")
    assert status.message == "iddpg: no communication"
    assert node.status_line().startswith("iddpg (no communication): round 1")
    assert robots.messages(topics.GLOBAL_MODEL) == []


def test_refuses_bad_parameters_and_an_existing_run(robots: Robots, tmp_path: Path) -> None:
    from fl_swarm_aggregator.aggregator_config import AggregatorConfigError

    with pytest.raises(AggregatorConfigError, match="'poll_period_s' must be a finite number"):
        robots.start(poll_period_s=0.0)
    with pytest.raises(AggregatorConfigError, match=r"'resume'.*run_dir"):
        robots.start(resume=True)
    (tmp_path / "aggregator").mkdir()
    (tmp_path / "aggregator" / "latest.json").write_text(
        '{"format": "fl_swarm_aggregator.server_checkpoint", "version": 1, '
        '"checkpoint": "round_000004"}'
    )
    with pytest.raises(AggregatorConfigError, match="holds checkpoint round_000004; set resume"):
        robots.start(run_dir=str(tmp_path))


def node_env(tmp_path: Path) -> dict[str, str]:
    env = dict(os.environ)  # the isolated domain, and the ros-wheels bootstrap pair
    source_dirs = [str(REPO / package) for package in PACKAGES]
    env["PYTHONPATH"] = os.pathsep.join([*source_dirs, env.get("PYTHONPATH", "")])
    env["ROS_LOG_DIR"] = str(tmp_path / "ros_log")
    env["PYTHONUNBUFFERED"] = "1"
    return env


NODE_COMMAND = [sys.executable, "-m", "fl_swarm_aggregator.aggregator_node", "--ros-args"]


@pytest.mark.slow
def test_a_killed_process_resumes_without_losing_what_it_had_received(
    robots: Robots, tmp_path: Path
) -> None:
    # Prepare: parameters in a file (the overrides hold brackets); node output in log files.
    import yaml

    config = small_config(TWO_ROBOTS)
    run_dir = tmp_path / "run"

    def start(resume: bool, log: Path) -> subprocess.Popen[bytes]:
        params = tmp_path / f"params_{resume}.yaml"
        values = {"overrides": TWO_ROBOTS, "run_dir": str(run_dir), "resume": resume}
        params.write_text(yaml.safe_dump({"/**": {"ros__parameters": values}}))
        with open(log, "wb") as out:
            return subprocess.Popen(
                [*NODE_COMMAND, "--params-file", str(params)],
                env=node_env(tmp_path),
                stdout=out,
                stderr=subprocess.STDOUT,
            )

    def readers() -> set[tuple[int, ...]]:
        infos = robots.node.get_subscriptions_info_by_topic(topics.MODEL_UPLOAD)
        return {tuple(info.endpoint_gid) for info in infos}

    first = start(False, tmp_path / "first.log")
    second: subprocess.Popen[bytes] | None = None
    try:
        wait_for_subscribers(robots.pubs[topics.MODEL_UPLOAD])
        for robot in (0, 1):
            robots.send(encode(model_upload(config, robot, 1, float(robot))))
        round_one = robots.wait_for(topics.GLOBAL_MODEL, GlobalModel, 1)
        robots.send(encode(model_upload(config, 0, 2, 4.0)))
        robots.send(b"junk")
        kept = run_dir / "aggregator" / "pending" / "round_000002_robot_0.flsw"
        wait_until(
            lambda: kept.exists() and len(read_rows(run_dir / "rejections.csv")) == 1,
            WAIT_S,
            "robot 0's round-2 upload kept and the junk journaled",
        )
        old_readers = readers()

        # Execute: kill -9, then a new process resumes; a late joiner listens.
        first.kill()
        first.wait(timeout=10)
        second = start(True, tmp_path / "second.log")
        robots.listen(topics.GLOBAL_MODEL, key="late_joiner")
        # The new process imports torch and discovers its peers first: on a machine loaded by
        # two CI runs and a loaded-machine check that took longer than WAIT_S.
        republished = robots.wait_for("late_joiner", GlobalModel, 1, timeout_s=RESTART_WAIT_S)
        robots.spin_until(lambda: bool(readers() - old_readers), "the new node's upload reader")
        robots.send(encode(model_upload(config, 1, 2, 6.0)))
        round_two = robots.wait_for(topics.GLOBAL_MODEL, GlobalModel, 2)
        second.send_signal(signal.SIGINT)
        returncode = second.wait(timeout=20)
    finally:
        for process in (first, second):
            if process is not None and process.poll() is None:
                process.kill()
                process.wait()

    # Assert
    log = (tmp_path / "second.log").read_text()
    assert returncode == 0, log
    assert "resumed from round_000001: collecting round 2" in log
    assert "1 rejection(s) after the checkpoint taken from the journals" in log
    assert "offering 1 kept upload(s) again" in log
    assert "rejected 1 (wire_bad_magic=1)" in log.split("stopped:")[-1]
    for name, tensor in round_one.tensors.items():
        np.testing.assert_array_equal(republished.tensors[name], tensor)
    assert round_two.contributors == (0, 1)
    assert all(np.all(t == 5.0) for t in round_two.tensors.values())
    rows = read_rows(run_dir / "server_ledger.csv")
    assert [(r["round"], r["robot_id"], r["direction"]) for r in rows] == [
        ("1", "0", "up"),
        ("1", "1", "up"),
        ("1", "0", "down"),
        ("1", "1", "down"),
        ("2", "0", "up"),
        ("2", "1", "up"),
        ("2", "0", "down"),
        ("2", "1", "down"),
    ]
    assert "Traceback" not in log


def read_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as stream:
        return list(csv.DictReader(stream))


@pytest.mark.slow
def test_process_exits_non_zero_with_a_clear_error_on_a_bad_override(tmp_path: Path) -> None:
    command = [*NODE_COMMAND, "-p", "overrides:=['training.num_robots=2', 'federated.nope=1']"]

    result = subprocess.run(
        command, env=node_env(tmp_path), capture_output=True, text=True, timeout=60
    )

    assert result.returncode == 2, result.stdout + result.stderr
    assert "unknown key 'federated.nope'" in result.stderr
    assert "Traceback" not in result.stderr
