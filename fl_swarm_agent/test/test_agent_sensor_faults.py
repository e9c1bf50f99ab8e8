"""Sensor faults on the hardware path (lockstep:=false): stopped streams, NaN/inf, pose jumps.

The agent node runs in this process on the isolated domain, fed by a fake robot
(``tests/fake_robot.py``) that can stop either stream and corrupt what it sends; every command
the agent publishes is recorded.
"""

from __future__ import annotations

import math
import statistics

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from fl_swarm_agent.agent_node import AgentNode

from fake_robot import FakeRobot

pytestmark = pytest.mark.ros

TINY = ["network.hidden_sizes=[16,16]", "ddpg.batch_size=8", "ddpg.learning_starts=8"]
MAX_AGE_S = 0.3
WATCHDOG_S = 0.05


@pytest.fixture
def robot(rclpy_context, make_node):
    executor = SingleThreadedExecutor(context=rclpy_context)
    nodes = []

    def start(**params):
        values = {
            "lockstep": False,
            "overrides": TINY,
            "max_sensor_age_s": MAX_AGE_S,
            "watchdog_period_s": WATCHDOG_S,
            **params,
        }
        node = AgentNode(
            context=rclpy_context,
            namespace="/robot_0",
            parameter_overrides=[Parameter(k, value=v) for k, v in values.items()],
        )
        nodes.append(node)
        executor.add_node(node)
        feeder = FakeRobot(make_node("faulty_robot", namespace="/robot_0"), executor)
        feeder.wait_matched()
        return node, feeder

    yield start
    for node in nodes:
        node.destroy_node()
    executor.shutdown()


def moving(commands):
    return [c for c in commands if c[1] != 0.0 or c[2] != 0.0]


def all_finite(commands):
    return all(math.isfinite(v) and math.isfinite(w) for _, v, w in commands)


def replay_goal_distances(node):
    arrays = node.controller.agent.replay.added_since(0)
    return np.concatenate([arrays["obs"][:, -2], arrays["next_obs"][:, -2]])


# ---------------------------------------------------------------------------------------------


def test_a_stopped_scan_or_pose_stream_stops_the_robot_within_the_sensor_age(robot):
    # Prepare
    _node, feeder = robot()
    latencies: dict[str, list[float]] = {"both": [], "scan": [], "pose": []}
    # Execute: 12 trials, each stream stopped 4 times and both together 4 times.
    for trial in range(12):
        which = ("both", "scan", "pose")[trial % 3]
        assert moving(feeder.run(0.4)), "the agent did not drive before the stop"
        stopped = feeder.last_scan if which != "pose" else feeder.last_pose
        after = feeder.run(0.6, scan=which == "pose", pose=which == "scan")
        # Assert: a zero Twist within the age plus a watchdog period, and nothing else after it.
        zeros = [i for i, (_, v, w) in enumerate(after) if v == 0.0 and w == 0.0]
        assert zeros, f"trial {trial} ({which} stopped): no zero Twist"
        latency = after[zeros[0]][0] - stopped
        latencies[which].append(latency)
        late_moves = [c for c in moving(after[zeros[0] :]) if c[0] - stopped > MAX_AGE_S]
        assert not late_moves, f"trial {trial} ({which} stopped): moved after the stop"
    every = [x for values in latencies.values() for x in values]
    print(
        "zero-Twist latency after the last sample [s]: "
        + ", ".join(
            f"{k} stopped: min {min(v):.3f} median {statistics.median(v):.3f} max {max(v):.3f}"
            for k, v in latencies.items()
        )
        + f"; all {len(every)}: mean {statistics.mean(every):.3f}"
    )
    assert max(every) <= MAX_AGE_S + WATCHDOG_S + 0.1
    assert min(every) >= MAX_AGE_S - 0.06  # never a false stop (one 20 Hz period early)


@pytest.mark.parametrize(
    "fault",
    ["all_nan", "all_below_range_min", "bad_geometry"],
)
def test_a_scan_without_a_usable_beam_stops_the_robot_and_teaches_nothing(robot, fault):
    # Prepare
    node, feeder = robot()
    assert moving(feeder.run(0.6))
    added = node.controller.agent.replay.total_added
    # Execute
    if fault == "all_nan":
        feeder.ranges[:] = np.nan
    elif fault == "all_below_range_min":
        feeder.ranges[:] = 0.0  # how an RPLidar driver reports "no return" on every beam
    original = feeder.scan_pub.publish
    if fault == "bad_geometry":

        def corrupt(msg):
            msg.angle_increment = math.nan
            original(msg)

        feeder.scan_pub.publish = corrupt
    faulty = feeder.run(0.6)
    # Assert: zero commands only (after the one in flight), counted, no transition learnt.
    assert faulty and all(v == 0.0 and w == 0.0 for _, v, w in faulty[1:])
    expected = "scan_bad_geometry" if fault == "bad_geometry" else "scan_no_valid_beam"
    assert node.sensor_faults[expected] >= 5
    assert node.controller.agent.replay.total_added <= added + 1
    # The sensors recover: the robot drives and learns again, without a transition across.
    if fault == "bad_geometry":
        feeder.scan_pub.publish = original
    feeder.ranges[:] = np.inf
    assert moving(feeder.run(0.6))
    assert node.controller.agent.replay.total_added > added + 1
    assert node.controller.interrupted_transitions >= 1
    assert all_finite(feeder.commands)


def test_all_inf_and_mixed_scans_are_valid_and_commands_stay_finite(robot):
    # Prepare
    node, feeder = robot()
    rng = np.random.default_rng(3)
    # Execute: all +inf (nothing in range, REP 117), then a mix of NaN, +inf, 0 (below
    # range_min: invalid) and ranges. (-inf is "too close": a collision, not a fault.)
    all_inf = feeder.run(0.6)
    mixed = np.full(360, np.inf, dtype=np.float32)
    mixed[rng.choice(360, 120, replace=False)] = np.nan
    mixed[rng.choice(360, 20, replace=False)] = 0.0
    mixed[rng.choice(360, 60, replace=False)] = rng.uniform(0.5, 3.0, 60)
    feeder.ranges = mixed
    mixed_commands = feeder.run(0.6)
    # Assert
    assert moving(all_inf) and moving(mixed_commands)
    assert all_finite(feeder.commands)
    assert not node.sensor_faults
    values = node.controller.agent.replay.added_since(0)
    assert all(np.isfinite(array).all() for array in values.values())


@pytest.mark.parametrize("field", ["x", "quaternion", "inf"])
def test_a_non_finite_pose_stops_the_robot_and_teaches_nothing(robot, field):
    node, feeder = robot()
    assert moving(feeder.run(0.6))
    added = node.controller.agent.replay.total_added
    if field == "x":
        feeder.xy = (math.nan, 0.0)
    elif field == "quaternion":
        feeder.quaternion = (0.0, 0.0, math.nan, math.nan)
    else:
        feeder.xy = (0.0, math.inf)
    faulty = feeder.run(0.6)
    assert faulty and all(v == 0.0 and w == 0.0 for _, v, w in faulty[1:])
    assert node.sensor_faults["pose_non_finite"] >= 5
    assert node.controller.agent.replay.total_added <= added + 1
    feeder.xy, feeder.quaternion = (0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    assert moving(feeder.run(0.6))
    assert all_finite(feeder.commands)
    assert np.isfinite(replay_goal_distances(node)).all()


def test_a_jumping_pose_stops_the_robot_until_poses_agree_again(robot):
    # Prepare: the robot 3 m from its goal; max_pose_jump_m 0.5.
    node, feeder = robot(max_pose_jump_m=0.5)
    assert moving(feeder.run(0.6))
    added = node.controller.agent.replay.total_added
    # Execute: the localiser flips between the true pose and one 2.5 m away (0.5 m from the
    # goal) at every sample, then settles again.
    jumping: list = []
    for index in range(12):
        feeder.xy = (2.5, 0.0) if index % 2 == 0 else (0.0, 0.0)
        jumping += feeder.run(0.05)
    skipped = node.skipped_decisions
    feeder.xy = (0.0, 0.0)
    recovered = feeder.run(0.8)
    # Assert: stopped while jumping, counted, and no transition saw the bogus pose.
    assert jumping and all(v == 0.0 and w == 0.0 for _, v, w in jumping[1:])
    assert node.sensor_faults["pose_jump"] >= 10
    assert skipped >= 8
    assert moving(recovered)
    assert node.controller.agent.replay.total_added > added
    assert node.controller.interrupted_transitions >= 1
    assert replay_goal_distances(node).min() > 2.9  # 0.5 m would mean the bogus pose got in
    assert all_finite(feeder.commands)


def test_pose_jumps_are_not_checked_with_max_pose_jump_zero(robot):
    node, feeder = robot(max_pose_jump_m=0.0)
    feeder.run(0.3)
    feeder.xy = (2.5, 0.0)
    assert moving(feeder.run(0.5))
    assert not node.sensor_faults
