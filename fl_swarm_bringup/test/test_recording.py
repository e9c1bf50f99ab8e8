"""MCAP recordings of evaluations: read back by mcap_ros2 (through the project's reader), by an
independent reader (rosbags) and by rclpy itself, equal to what the evaluation logged."""

from __future__ import annotations

import csv
import dataclasses
import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

from fl_swarm_agent.config import AgentConfig
from fl_swarm_bringup import cli
from fl_swarm_bringup.evaluation import evaluate_policies, evaluate_run
from fl_swarm_bringup.recording import (
    ARENA_MARKERS,
    EPISODE_EVENTS,
    RecordingError,
    TrafficRecorder,
    complete_step_ns,
    first_frame,
    header_stamp_ns,
    read_recording,
    recorded_messages,
)
from fl_swarm_bringup.run_config import LaunchError, configure
from fl_swarm_msgs_py import topics
from fl_swarm_sim.layouts import UNSEEN_LAYOUT, load_layout

ROBOTS = 4
EPISODES = 2
STEPS = 12


def _actor(robot: int) -> Any:
    """A fixed, different command per robot: some reach walls, none are random."""

    def act(observation: Any) -> Any:
        return np.array([0.22, 0.3 * (robot - 1.5)], dtype=np.float32)

    return act


@pytest.fixture(scope="module")
def evaluation(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[str, Any]]:
    run_dir = tmp_path_factory.mktemp("recorded")
    learning, sim = configure(AgentConfig(), {}, [f"training.steps_per_episode={STEPS}"])
    results = evaluate_policies(
        run_dir,
        learning,
        dataclasses.asdict(sim),
        layouts=[sim.layout, UNSEEN_LAYOUT],
        episodes=EPISODES,
        modes=("solo",),
        actors=[_actor(i) for i in range(ROBOTS)],
        record=True,
    )
    return run_dir, results


def _logged_episodes(run_dir: Path, entry: dict[str, Any]) -> list[dict[str, str]]:
    with (run_dir / entry["episodes_csv"]).open() as f:
        return list(csv.DictReader(f))


def _events(path: Path, event: str) -> list[dict[str, Any]]:
    decoded = (json.loads(m.data) for _, _, m in recorded_messages(path, [EPISODE_EVENTS]))
    return [e for e in decoded if e["event"] == event]


@pytest.mark.parametrize("key", ["train_4x4", f"{UNSEEN_LAYOUT}-solo"])
def test_a_recording_holds_what_the_evaluation_logged(
    evaluation: tuple[Path, dict[str, Any]], key: str
) -> None:
    run_dir, results = evaluation
    entry = results["layouts"][key]
    path = run_dir / entry["recording"]
    recording = read_recording(path)
    assert recording.metadata["evaluation"] == key
    assert recording.metadata["layout"] == entry["layout"]
    # Every finished episode of the CSV, with the same figures, once.
    ended = _events(path, "end")
    logged = _logged_episodes(run_dir, entry)
    assert len(ended) == len(logged) == ROBOTS * EPISODES
    in_order = sorted(ended, key=lambda e: (e["robot_id"], e["episode"]))
    for event, row in zip(in_order, logged, strict=True):
        assert (event["robot_id"], event["episode"], event["outcome"], event["steps"]) == (
            int(row["robot_id"]),
            int(row["episode"]),
            row["outcome"],
            int(row["steps"]),
        )
        assert event["reward"] == pytest.approx(float(row["reward"]), rel=1e-9)
    # Each ended episode began on record, with its goal published then.
    started = {(e["robot_id"], e["episode"]) for e in _events(path, "start")}
    assert {(e["robot_id"], e["episode"]) for e in ended} <= started
    counts = recording.counts
    for robot in range(ROBOTS):
        scans = counts[topics.robot_topic(robot, topics.SCAN)]
        assert counts[topics.robot_topic(robot, topics.POSE)] == scans
        # One world per robot here: its last observation is answered by no command.
        assert counts[topics.robot_topic(robot, topics.CMD_VEL)] == scans - 1
        starts = sum(1 for r, _ in started if r == robot)
        assert counts[topics.robot_topic(robot, topics.GOAL)] == starts
    worlds = 1 if key == "train_4x4" else ROBOTS
    steps = sum(counts[topics.robot_topic(r, topics.SCAN)] for r in range(ROBOTS))
    assert counts[topics.TF] == counts[topics.CLOCK] == steps // (ROBOTS // worlds)


def test_starts_goals_and_ends_in_the_recording_are_the_logged_paths(
    evaluation: tuple[Path, dict[str, Any]],
) -> None:
    run_dir, results = evaluation
    path = run_dir / results["layouts"]["train_4x4"]["recording"]
    poses: dict[tuple[int, int], tuple[float, float]] = {}
    goals: dict[tuple[int, int], tuple[float, float]] = {}
    events: list[tuple[int, dict[str, Any]]] = []
    for topic, ns, msg in recorded_messages(path):
        if topic == EPISODE_EVENTS:
            events.append((ns, json.loads(msg.data)))
            continue
        name = topic.strip("/").split("/")
        if len(name) == 2 and name[1] in (topics.POSE, topics.GOAL):
            robot = int(name[0].removeprefix(topics.ROBOT_NAMESPACE_PREFIX))
            target = poses if name[1] == topics.POSE else goals
            target[robot, ns] = (msg.pose.position.x, msg.pose.position.y)
    with (run_dir / "eval_train_4x4_paths.csv").open() as f:
        logged = {(int(r["robot_id"]), int(r["episode"])): r for r in csv.DictReader(f)}
    assert len(logged) == ROBOTS * EPISODES
    checked = 0
    for ns, event in events:
        row = logged.get((event["robot_id"], event["episode"]))
        if row is None:  # an episode begun after the last one counted
            continue
        where = poses[event["robot_id"], ns]
        if event["event"] == "start":
            assert where == (float(row["start_x"]), float(row["start_y"]))
            assert goals[event["robot_id"], ns] == (float(row["goal_x"]), float(row["goal_y"]))
        else:
            assert where == (float(row["end_x"]), float(row["end_y"]))
        checked += 1
    assert checked == 2 * ROBOTS * EPISODES
    first = first_frame(path)
    starts = [
        (float(logged[r, 0]["start_x"]), float(logged[r, 0]["start_y"])) for r in range(ROBOTS)
    ]
    np.testing.assert_array_equal(first.poses[0][:, :2], starts)


def test_an_independent_reader_and_rclpy_read_the_same_messages(
    evaluation: tuple[Path, dict[str, Any]],
) -> None:
    run_dir, results = evaluation
    path = run_dir / results["layouts"]["train_4x4"]["recording"]
    ours = read_recording(path)
    with AnyReader([path], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as reader:
        theirs = Counter(c.topic for c in reader.connections for _ in range(c.msgcount))
        types = {c.topic: c.msgtype for c in reader.connections}
        scan_topic = topics.robot_topic(2, topics.SCAN)
        connection = next(c for c in reader.connections if c.topic == scan_topic)
        raw_scans = [raw for _, _, raw in reader.messages(connections=[connection])]
        first_scan = reader.deserialize(raw_scans[0], connection.msgtype)
    assert dict(theirs) == ours.counts
    assert types[scan_topic] == "sensor_msgs/msg/LaserScan"
    assert types[ARENA_MARKERS] == "visualization_msgs/msg/MarkerArray"
    assert types[topics.TF] == "tf2_msgs/msg/TFMessage"
    ours_first = next(m for t, _, m in recorded_messages(path, [scan_topic]))
    np.testing.assert_array_equal(first_scan.ranges, ours_first.ranges)
    # rclpy (the very CDR a ROS node publishes) decodes the bytes as written.
    rclpy_serialization = pytest.importorskip("rclpy.serialization")
    from sensor_msgs.msg import LaserScan

    scan = rclpy_serialization.deserialize_message(bytes(raw_scans[0]), LaserScan)
    assert scan.header.frame_id == "robot_2/base_scan"
    np.testing.assert_array_equal(np.asarray(scan.ranges, dtype=np.float32), ours_first.ranges)
    assert scan.range_max == pytest.approx(ours_first.range_max)


def test_the_arena_markers_hold_every_wall_and_box(
    evaluation: tuple[Path, dict[str, Any]],
) -> None:
    run_dir, results = evaluation
    path = run_dir / results["layouts"]["train_4x4"]["recording"]
    first = next(m for _, _, m in recorded_messages(path, [ARENA_MARKERS]))
    layout = load_layout("train_4x4")
    assert len(first.markers) == sum(len(a.solids) for a in layout.arenas)
    assert {m.header.frame_id for m in first.markers} == {f"arena_{k}" for k in range(4)}


def test_the_first_instant_is_drawn_from_the_file(
    evaluation: tuple[Path, dict[str, Any]],
) -> None:
    run_dir, results = evaluation
    for entry in results["layouts"].values():
        picture = run_dir / entry["recording_picture"]
        assert picture.stat().st_size > 10_000
    solo = first_frame(run_dir / results["layouts"][f"{UNSEEN_LAYOUT}-solo"]["recording"])
    assert solo.poses[0].shape == (1, 3)  # robots alone: the first instant holds robot 0


@pytest.mark.parametrize("keep", [0.5, 0.999])
def test_a_truncated_recording_is_refused(
    evaluation: tuple[Path, dict[str, Any]], tmp_path: Path, keep: float
) -> None:
    run_dir, results = evaluation
    data = (run_dir / results["layouts"]["train_4x4"]["recording"]).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * keep)])
    with pytest.raises(RecordingError, match="truncated"):
        read_recording(cut)
    with pytest.raises(RecordingError, match="truncated"):
        first_frame(cut)


def test_a_corrupt_chunk_is_refused(
    evaluation: tuple[Path, dict[str, Any]], tmp_path: Path
) -> None:
    run_dir, results = evaluation
    data = bytearray((run_dir / results["layouts"]["train_4x4"]["recording"]).read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(64)  # the magic at the end survives
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(data))
    with pytest.raises(RecordingError):
        read_recording(broken)


def test_record_episodes_keeps_each_robots_first_episodes(tmp_path: Path) -> None:
    learning, sim = configure(AgentConfig(), {}, [f"training.steps_per_episode={STEPS}"])
    results = evaluate_policies(
        tmp_path,
        learning,
        dataclasses.asdict(sim),
        layouts=[sim.layout],
        episodes=3,
        actors=[_actor(i) for i in range(ROBOTS)],
        record=True,
        record_episodes=1,
    )
    path = tmp_path / results["layouts"]["train_4x4"]["recording"]
    assert sorted((e["robot_id"], e["episode"]) for e in _events(path, "end")) == [
        (r, 0) for r in range(ROBOTS)
    ]
    assert all(e["episode"] == 0 for e in _events(path, "start"))


def test_record_episodes_needs_record(tmp_path: Path) -> None:
    with pytest.raises(LaunchError, match="--record"):
        evaluate_run(tmp_path, record_episodes=2)


# -- the graph run's recorder (the pure part; the node is tested in tests/test_graph.py) -------

_STORE = get_typestore(Stores.ROS2_JAZZY)


def _scan_bytes(ns: int, beams: int = 360) -> bytes:
    """A LaserScan stamped ``ns`` as a publisher serialises it (CDR, little endian)."""
    t = _STORE.types
    sec, nanosec = divmod(ns, 1_000_000_000)
    scan = t["sensor_msgs/msg/LaserScan"](
        header=t["std_msgs/msg/Header"](
            stamp=t["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec),
            frame_id="robot_0/base_scan",
        ),
        angle_min=0.0,
        angle_max=6.28,
        angle_increment=6.28 / beams,
        time_increment=0.0,
        scan_time=0.1,
        range_min=0.12,
        range_max=3.5,
        ranges=np.full(beams, 1.5, dtype=np.float32),
        intensities=np.zeros(0, dtype=np.float32),
    )
    return bytes(_STORE.serialize_cdr(scan, "sensor_msgs/msg/LaserScan"))


def test_the_stamp_is_read_from_the_serialised_header() -> None:
    assert header_stamp_ns(_scan_bytes(12_300_000_007)) == 12_300_000_007
    big_endian = _STORE.serialize_cdr(
        _STORE.deserialize_cdr(_scan_bytes(5_000_000_001), "sensor_msgs/msg/LaserScan"),
        "sensor_msgs/msg/LaserScan",
        little_endian=False,
    )
    assert header_stamp_ns(bytes(big_endian)) == 5_000_000_001


def test_the_traffic_recorder_keeps_the_bytes_and_stops_at_its_cap(tmp_path: Path) -> None:
    # Prepare: a cap that holds exactly three scans.
    scans = [_scan_bytes(k * 100_000_000) for k in range(1, 6)]
    path = tmp_path / "capped.mcap"
    recorder = TrafficRecorder(
        path, load_layout("train_4x4"), {"source": "test"}, max_bytes=3 * len(scans[0])
    )
    topic = topics.robot_topic(0, topics.SCAN)

    # Execute
    kept = [
        recorder.write(topic, "sensor_msgs/msg/LaserScan", s, header_stamp_ns(s)) for s in scans
    ]
    recorder.close()
    recorder.close()  # a second close changes nothing

    # Assert: three kept, the fourth and after refused, the file complete and saying so.
    assert kept == [True, True, True, False, False] and recorder.capped
    recording = read_recording(path)
    assert recording.counts[topic] == 3
    assert recording.counts[ARENA_MARKERS] == 1  # the arena, with the first message
    assert recording.metadata["capped_at_ns"] == str(400_000_000)
    assert recording.metadata["source"] == "test"
    assert [ns for _, ns, _ in recorded_messages(path, [topic])] == [k * 10**8 for k in (1, 2, 3)]
    with AnyReader([path], default_typestore=_STORE) as reader:
        (connection,) = [c for c in reader.connections if c.topic == topic]
        assert [bytes(raw) for _, _, raw in reader.messages([connection])] == scans[:3]
    with pytest.raises(RuntimeError, match="closed"):
        recorder.write(topic, "sensor_msgs/msg/LaserScan", scans[0], 0)
    assert recorder.latest_ns == {topic: 300_000_000}  # what was kept, not what was offered


def test_a_recording_ends_on_a_complete_step_only_with_every_robot_s_scan_and_pose() -> None:
    def latest(**stamps: int) -> dict[str, int]:
        return {
            topics.robot_topic(int(key[-1]), getattr(topics, key[:-1].upper())): ns
            for key, ns in stamps.items()
        }

    whole = latest(scan0=500, pose0=500, scan1=500, pose1=500)
    assert complete_step_ns(whole, num_robots=2) == 500
    assert complete_step_ns({**whole, topics.ROUND_STATUS: 7}, num_robots=2) == 500
    # The last step's pose of robot 1 not yet recorded; robot 1 not heard at all.
    assert complete_step_ns(latest(scan0=500, pose0=500, scan1=500, pose1=400), 2) is None
    assert complete_step_ns(latest(scan0=500, pose0=500), num_robots=2) is None
    assert complete_step_ns({}, num_robots=1) is None


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--in-process"], "an in-process run has none"),
        (["--record-max-mb", "0"], "--record-max-mb must be > 0"),
    ],
)
def test_train_record_refuses_what_it_cannot_record(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], extra: list[str], message: str
) -> None:
    argv = ["train", "--robots", "1", "--episodes", "1", "--steps", "5", "--record", *extra]
    code = cli.main([*argv, "--runs-dir", str(tmp_path), "--name", "refused"])
    assert code != 0
    assert message in capsys.readouterr().err
