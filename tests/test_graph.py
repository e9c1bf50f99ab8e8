"""The ROS graph is the real thing: separate processes, only topics and services between them.

These tests start the colcon-installed executables (sim node, agent nodes, aggregator) the way
``ros2 run`` would, on the session's isolated domain, and check them against the in-process
runner and against the federated traffic a test node records from the wire.
"""

from __future__ import annotations

import json
import os
import signal
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
from std_msgs.msg import UInt8MultiArray

from fl_swarm_agent.navigation import navigation_step, observe_task
from fl_swarm_agent.observation import ScanGeometry
from fl_swarm_bringup import cli, training
from fl_swarm_bringup.recording import read_recording, recorded_messages
from fl_swarm_bringup.reports import episodes_done, load_episodes, load_transfers
from fl_swarm_bringup.run_config import LaunchError, resolve_config
from fl_swarm_bringup.supervisor import Supervisor
from fl_swarm_msgs_py import topics, wire
from fl_swarm_msgs_py.planar import quaternion_to_yaw
from fl_swarm_msgs_py.qos import FEDERATED_READER_QOS
from fl_swarm_msgs_py.ros_bridge import from_ros

pytestmark = [pytest.mark.ros, pytest.mark.slow]

sys.path.insert(0, str(Path(__file__).resolve().parent))

from swarm_runs import (  # noqa: E402
    TINY,
    closed_rounds,
    final_weights,
    graph_specs,
    missing_run_files,
    run_config,
    train_argv,
    training_over,
)


def test_graph_and_in_process_take_identical_decisions(tmp_path):
    # Prepare: the same FLDDPG configuration, through ROS (`fl-swarm train --record`: a recorder
    # node listens too, which must change nothing) and in one process.
    argv = [*train_argv(tmp_path, "graph", 2, 2, 40), "--record"]
    graph = resolve_config(cli.build_parser().parse_args(argv))
    inproc = run_config(tmp_path, "inproc", 2, 2, 40)
    # Execute
    assert cli.main(argv) == 0
    training.train_in_process(inproc)
    # Assert: the graph run's directory is complete; same episodes, same rewards, same final
    # weights, same bytes.
    assert missing_run_files(graph.run_dir, 2, graph=True) == []
    graph_rewards = [(e.robot_id, e.episode, e.reward) for e in load_episodes(graph.run_dir)]
    inproc_rewards = [(e.robot_id, e.episode, e.reward) for e in load_episodes(inproc.run_dir)]
    assert len(graph_rewards) == 4
    assert graph_rewards == inproc_rewards
    for robot in range(2):
        a = final_weights(graph.run_dir, graph.learning, robot)
        b = final_weights(inproc.run_dir, inproc.learning, robot)
        assert all(np.array_equal(a[k], b[k]) for k in a), f"robot {robot} weights differ"
    graph_bytes = sorted(
        (t.robot_id, t.direction, t.round, t.bytes) for t in load_transfers(graph.run_dir)
    )
    inproc_bytes = sorted(
        (t.robot_id, t.direction, t.round, t.bytes) for t in load_transfers(inproc.run_dir)
    )
    assert graph_bytes == inproc_bytes and graph_bytes
    # The recording holds the graph run: each logged episode replayed from its bytes.
    assert_recording_holds_the_run(graph, robots=2)


def assert_recording_holds_the_run(run, *, robots: int) -> None:
    """Every robot's episodes, replayed from the recorded scans, poses and goals through the
    agent's own task code (:func:`navigation_step`), end as the run logged them, after as many
    steps, with the same reward; every step from 1 on is there once, every command answers a
    recorded scan; an independent reader (rosbags) counts the same messages."""
    run_dir, config = run.run_dir, run.learning
    path = run_dir / training.RECORDING_MCAP
    recording = read_recording(path)
    assert recording.metadata["source"] == "graph run" and "capped_at_ns" not in recording.metadata
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["recording_messages"] == sum(recording.counts.values())
    assert (run_dir / summary["recording_picture"]).stat().st_size > 10_000
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        assert {c.topic: c.msgcount for c in reader.connections} == recording.counts
    period_ns = run.sim.control_period_ns
    logged = {r: [] for r in range(robots)}
    for record in load_episodes(run_dir):
        logged[record.robot_id].append(record)
    for robot in range(robots):
        t = lambda name, robot=robot: topics.robot_topic(robot, name)  # noqa: E731
        scans = {ns: m for _, ns, m in recorded_messages(path, [t(topics.SCAN)])}
        poses = {ns: m for _, ns, m in recorded_messages(path, [t(topics.POSE)])}
        goals = [(ns, m) for _, ns, m in recorded_messages(path, [t(topics.GOAL)])]
        commands = [ns for _, ns, _ in recorded_messages(path, [t(topics.CMD_VEL_STAMPED)])]
        steps = sorted(scans)
        assert steps == [k * period_ns for k in range(1, len(steps) + 1)]  # from step 1, no gap
        assert sorted(poses) == steps and set(commands) <= set(steps)
        assert len(commands) == len(set(commands))  # one answer per step
        episodes = sorted(logged[robot], key=lambda r: r.episode)
        assert len(goals) == len(episodes)
        for (start_ns, goal), record in zip(goals, episodes, strict=True):
            replayed = replay_episode(scans, poses, goal, start_ns, period_ns, config)
            assert replayed[:2] == (record.steps, record.outcome), f"robot {robot} {record}"
            assert replayed[2] == pytest.approx(record.reward, rel=1e-9, abs=1e-9)


def replay_episode(scans, poses, goal, start_ns, period_ns, config) -> tuple[int, str, float]:
    """(steps, outcome, reward) of the episode whose goal came at ``start_ns``, from the
    recorded sensors after each of its steps."""

    def sensors(ns):
        scan, pose = scans[ns], poses[ns]
        geometry = ScanGeometry(
            scan.angle_min, scan.angle_increment, scan.range_min, scan.range_max
        )
        q = pose.pose.orientation
        yaw = quaternion_to_yaw(q.x, q.y, q.z, q.w)
        xy_yaw = (pose.pose.position.x, pose.pose.position.y, yaw)
        return np.asarray(scan.ranges), geometry, xy_yaw

    target = (goal.pose.position.x, goal.pose.position.y)
    distance = float(observe_task(*sensors(start_ns), target, config)[-2])
    reward, k = 0.0, 0
    while True:
        k += 1
        step = navigation_step(
            *sensors(start_ns + k * period_ns),
            target,
            previous_goal_distance=distance,
            steps_taken=k,
            config=config,
        )
        reward += step.reward.total
        distance = step.goal_distance
        if step.ending is not None:
            return k, str(step.ending), reward


class WireRecorder:
    """A test node that records every model upload and global model on the wire."""

    def __init__(self, context):
        self.node = rclpy.create_node("wire_recorder", context=context)
        self.payloads: dict[str, list[bytes]] = {topics.MODEL_UPLOAD: [], topics.GLOBAL_MODEL: []}
        self.subscriptions = {
            name: self.node.create_subscription(
                UInt8MultiArray,
                name,
                lambda msg, name=name: self.payloads[name].append(from_ros(msg)),
                FEDERATED_READER_QOS[name],
            )
            for name in self.payloads
        }
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)

    def matched(self, uploaders: int) -> bool:
        """Matched to every robot's upload writer and the aggregator's global-model writer."""
        return (
            self.subscriptions[topics.MODEL_UPLOAD].get_publisher_count() >= uploaders
            and self.subscriptions[topics.GLOBAL_MODEL].get_publisher_count() >= 1
        )


def test_four_agents_hard_round_average_the_pre_round_actors(tmp_path, rclpy_context):
    # Prepare: 4 robots, two short episodes each, a hard (τ = 0) FLDDPG round after each. The
    # upload topic keeps no history for a late joiner, so the recorder must hear every writer
    # before the first upload: the aggregator and the agents start first, and the sim (without
    # which no episode runs, so nothing is uploaded) only once the recorder has matched them all.
    run = run_config(tmp_path, "hard", 4, 2, 30, "federated.soft_update_tau=0.0")
    recorder = WireRecorder(rclpy_context)
    specs = graph_specs(run, step_timeout_s=training.DEFAULT_STEP_TIMEOUT_S)
    deadline = time.monotonic() + 300

    def spin_until(condition, what, supervisor):
        while not condition():
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            supervisor.check()
            recorder.executor.spin_once(timeout_sec=0.05)

    # Execute
    with Supervisor() as supervisor:
        for spec in specs:
            if spec.name != "sim_node":
                supervisor.start(spec)
        spin_until(lambda: recorder.matched(4), "the recorder matched to every writer", supervisor)
        (sim,) = [spec for spec in specs if spec.name == "sim_node"]
        supervisor.start(sim)
        spin_until(lambda: training_over(run), "every robot's final checkpoint", supervisor)
        spin_until(
            lambda: len(recorder.payloads[topics.GLOBAL_MODEL]) >= 2,
            "both rounds' global models",
            supervisor,
        )

    # Assert: every robot uploaded once per round, and the recorder heard every upload; after
    # the last (hard) round each robot holds exactly the average of that round's uploads.
    transfers = load_transfers(run.run_dir)
    rounds_and_robots = [(r, i) for r in (1, 2) for i in range(4)]
    assert sorted((t.round, t.robot_id) for t in transfers if t.direction == "up") == (
        rounds_and_robots
    )
    uploads = {
        (u.round, u.robot_id): (u, len(p))
        for p in recorder.payloads[topics.MODEL_UPLOAD]
        for u in [wire.decode(p)]
    }
    assert sorted(uploads) == rounds_and_robots
    assert len(recorder.payloads[topics.MODEL_UPLOAD]) == len(rounds_and_robots)
    last = [uploads[(2, i)][0] for i in range(4)]
    average = {
        name: np.mean([u.tensors[name].astype(np.float64) for u in last], axis=0)
        for name in last[0].tensors
    }
    for robot in range(4):
        weights = final_weights(run.run_dir, run.learning, robot)
        for name, value in weights.items():
            np.testing.assert_allclose(value, average[name], rtol=0, atol=2e-7)
    # The robots did train apart between the rounds: the uploads differ.
    assert any(not np.array_equal(last[0].tensors[name], last[1].tensors[name]) for name in average)
    # Bytes in the run's logs are the exact sizes of what went over the wire.
    ups = {(t.round, t.robot_id): t.bytes for t in transfers if t.direction == "up"}
    assert all(ups[key] == size for key, (_, size) in uploads.items())
    globals_by_round = {
        wire.decode(p).round: len(p) for p in recorder.payloads[topics.GLOBAL_MODEL]
    }
    assert sorted(globals_by_round) == [1, 2]
    downs = sorted((t.round, t.bytes) for t in transfers if t.direction == "down")
    assert downs == sorted((r, size) for r, size in globals_by_round.items() for _ in range(4))
    recorder.node.destroy_node()


KILLED = 2
KILL_AFTER_ROUND = 1
"""Robot ``KILLED`` is killed as soon as this round has closed, before it can upload the next."""


def test_a_killed_agent_does_not_stop_the_round(tmp_path):
    # Prepare: 3 robots, a round after every episode; a round may close by timeout (3 s after
    # its first upload) with 2 robots. Every lockstep step waits 0.25 s for the dead robot.
    episodes = KILL_AFTER_ROUND + 2
    run = run_config(
        tmp_path,
        "killed",
        3,
        episodes,
        15,
        "federated.min_participants=2",
        "federated.round_timeout_s=3.0",
    )
    name = f"agent_node_{KILLED}"
    deadline = time.monotonic() + 150
    survivors = [r for r in range(3) if r != KILLED]
    with Supervisor() as supervisor:
        for spec in graph_specs(run, step_timeout_s=0.25):
            supervisor.start(spec)
        # Execute: kill robot 2 right after round KILL_AFTER_ROUND closed: its next episode has
        # just begun, so it cannot upload round KILL_AFTER_ROUND + 1.
        while len(closed_rounds(run.run_dir)) < KILL_AFTER_ROUND:
            assert time.monotonic() < deadline, f"no round closed: {episodes_done(run.run_dir)}"
            supervisor.check()
            time.sleep(0.02)
        os.kill(supervisor.pid(name), signal.SIGKILL)
        assert supervisor.wait(name, timeout_s=10) == -signal.SIGKILL
        killed_after = episodes_done(run.run_dir)[KILLED]
        # The survivors finish every episode: the round without robot 2 closed and they went on.
        while not all(episodes_done(run.run_dir).get(r, 0) >= episodes for r in survivors):
            assert time.monotonic() < deadline, f"survivors stuck: {episodes_done(run.run_dir)}"
            supervisor.check(allowed_to_exit=[name])
            time.sleep(0.2)
    # Assert: the rounds before the kill had everyone; the next closed by timeout with the
    # survivors and named robot 2 missing; robot 2 did not go on.
    rounds = {int(row["round"]): row for row in closed_rounds(run.run_dir)}
    for number in range(1, KILL_AFTER_ROUND + 1):
        row = rounds[number]
        assert (row["reason"], row["contributors"], row["missing"]) == ("quorum", "0 1 2", ""), row
    after = rounds[KILL_AFTER_ROUND + 1]
    assert (after["reason"], after["contributors"], after["missing"]) == ("timeout", "0 1", "2")
    assert float(after["open_s"]) >= 3.0
    for robot in survivors:
        log = (run.run_dir / "logs" / f"agent_node_{robot}.log").read_text()
        assert f"merged GlobalModel of round {KILL_AFTER_ROUND + 1}" in log, robot
    assert killed_after == KILL_AFTER_ROUND
    assert episodes_done(run.run_dir)[KILLED] == KILL_AFTER_ROUND


def test_cli_rejects_a_bad_override_clearly(tmp_path, capsys):
    code = cli.main(
        ["train", "--in-process", "--runs-dir", str(tmp_path), "--set", "ddpg.no_such_key=1"]
    )
    assert code == 1
    assert "no_such_key" in capsys.readouterr().err


def test_in_process_cli_writes_the_whole_run_directory(tmp_path):
    code = cli.main(
        [
            "train", "--in-process", "--robots", "2", "--episodes", "2", "--steps", "30",
            "--runs-dir", str(tmp_path), "--name", "cli", "--evaluate", "1",
            *[item for override in TINY for item in ("--set", override)],
        ]
    )  # fmt: skip
    assert code == 0
    run_dir = tmp_path / "cli"
    assert missing_run_files(run_dir, 2, graph=False) == []
    for name in ("evaluation.json", "eval_train_4x4.png", "eval_eval_real_4x3-solo.png"):
        assert (run_dir / name).is_file(), name
    compare = cli.main(["compare", str(run_dir), str(run_dir), "--out", str(tmp_path / "cmp")])
    assert compare == 0
    for name in ("table.md", "reward_curves.png", "bytes.png", "evaluation.png"):
        assert (tmp_path / "cmp" / name).is_file(), name


def _processes_mentioning(text: str) -> list[int]:
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
            state = (entry / "stat").read_text().split()[2]
        except OSError:
            continue
        if text in cmdline and state != "Z":
            pids.append(int(entry.name))
    return pids


def _our_children_named(text: str) -> list[int]:
    import os

    def parent(pid: int) -> int:
        try:
            return int(Path(f"/proc/{pid}/stat").read_text().split()[3])
        except OSError:
            return -1

    return [pid for pid in _processes_mentioning(text) if parent(pid) == os.getpid()]


def test_a_crashed_child_stops_the_whole_run_with_a_clear_error(tmp_path):
    import os
    import signal
    import threading

    run = run_config(tmp_path, "crash", 2, 500, 30)  # far longer than the test waits
    outcome: list[BaseException | None] = []

    def train():
        try:
            training.train_graph(run, resume=False)
            outcome.append(None)
        except BaseException as error:
            outcome.append(error)

    thread = threading.Thread(target=train)
    thread.start()
    # Wait until the robots are learning, then kill the simulator hard.
    deadline = time.monotonic() + 240
    from fl_swarm_bringup.reports import episodes_done

    while time.monotonic() < deadline and sum(episodes_done(run.run_dir).values()) < 1:
        assert thread.is_alive(), f"the run ended early: {outcome}"
        time.sleep(0.2)
    sim_pids = _our_children_named("lib/fl_swarm_sim/sim_node")
    assert len(sim_pids) == 1, "this run's sim node is not running"
    for pid in sim_pids:
        os.kill(pid, signal.SIGKILL)
    thread.join(timeout=60)
    assert not thread.is_alive()
    (error,) = outcome
    assert isinstance(error, LaunchError)
    assert "sim_node exited" in str(error)
    # Every other process of the run is gone (its agents name the run directory): no orphan
    # keeps the domain busy.
    assert _processes_mentioning(str(run.run_dir)) == []
    assert _our_children_named("lib/fl_swarm_sim/sim_node") == []


def test_ctrl_c_on_fl_swarm_train_stops_every_process_and_exits_130(tmp_path):
    import subprocess

    from fl_swarm_msgs_py.executables import find_node_executable

    # Prepare: `fl-swarm train` through the graph, far longer than the test waits, in a
    # process group of its own as a terminal's foreground job is.
    argv = train_argv(tmp_path, "ctrl_c", 2, 500, 30)
    run_dir = tmp_path / "ctrl_c"
    with open(tmp_path / "fl-swarm.err", "wb") as err:
        process = subprocess.Popen(
            [str(find_node_executable("fl_swarm_bringup", "fl-swarm")), *argv],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            stderr=err,
            start_new_session=True,
        )
        try:
            # Wait until the robots are learning; note the launcher's children.
            deadline = time.monotonic() + 120
            while sum(episodes_done(run_dir).values()) < 1:
                assert process.poll() is None, (tmp_path / "fl-swarm.err").read_text()
                assert time.monotonic() < deadline, "no episode finished"
                time.sleep(0.2)
            children = _children_of(process.pid)
            assert len(children) == 4, children  # sim, aggregator, 2 agents
            # Execute: Ctrl-C, i.e. SIGINT to the foreground process group.
            os.killpg(process.pid, signal.SIGINT)
            code = process.wait(timeout=60)
        finally:
            if process.poll() is None:
                process.kill()
    # Assert: exit code 130, no child left, every child's log kept.
    assert code == 130, (tmp_path / "fl-swarm.err").read_text()
    assert "interrupted; every process was stopped" in (tmp_path / "fl-swarm.err").read_text()
    assert [pid for pid in children if _alive(pid)] == []
    assert _processes_mentioning(str(run_dir)) == []
    for name in ("sim_node", "aggregator_node", "agent_node_0", "agent_node_1"):
        log = run_dir / "logs" / f"{name}.log"
        assert log.is_file() and log.stat().st_size > 0, name


def _children_of(parent: int) -> list[int]:
    children = []
    for entry in Path("/proc").iterdir():
        try:
            if entry.name.isdigit() and int((entry / "stat").read_text().split()[3]) == parent:
                children.append(int(entry.name))
        except OSError:
            continue
    return children


def _alive(pid: int) -> bool:
    """Running and not a zombie (a zombie has exited; only its exit code is left)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except OSError:
        return False
