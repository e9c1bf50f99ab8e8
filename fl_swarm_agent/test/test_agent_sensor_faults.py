"""Sensor faults on the hardware path (lockstep:=false): stopped streams, NaN/inf, pose jumps.

The agent node runs in this process on the isolated domain, fed by a fake robot
(``tests/fake_robot.py``) that can stop either stream and corrupt what it sends; every command
the agent publishes is recorded.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from fl_swarm_agent.agent_node import AgentNode

from fake_robot import FakeRobot

pytestmark = pytest.mark.ros

TINY = ["network.hidden_sizes=[16,16]", "ddpg.batch_size=8", "ddpg.learning_starts=8"]
MAX_AGE_S = 1.0
"""Far above any scheduling stall of this test's thread: a late feed never stops the robot, and
a sample left waiting in a queue never outlives the watchdog. How soon the robot stops with the
Turtlebot2 profile's 0.3 s is measured in benchmarks/bench_watchdog.py, not asserted here."""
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


def zero(command):
    return command[1] == command[2] == 0.0


def stays_stopped(commands):
    """Some zero Twist among ``commands``, and nothing but zeros from the first one on (the
    driving commands before it were sent before the fault and were still on their way)."""
    first = next((i for i, c in enumerate(commands) if zero(c)), None)
    return first is not None and not moving(commands[first:])


def drive(feeder):
    """Feed the sensors until the agent drives; the index of the next command."""
    start = len(feeder.commands)
    feeder.spin_until(lambda: moving(feeder.commands[start:]), "a driving command")
    return len(feeder.commands)


def all_finite(commands):
    return all(math.isfinite(v) and math.isfinite(w) for _, v, w in commands)


def replay_goal_distances(node):
    arrays = node.controller.agent.replay.added_since(0)
    return np.concatenate([arrays["obs"][:, -2], arrays["next_obs"][:, -2]])


# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("stopped", ["both", "scan", "pose"])
def test_a_stopped_scan_or_pose_stream_stops_the_robot_and_it_stays_stopped(robot, stopped):
    # Prepare
    node, feeder = robot()
    keep_scan, keep_pose = stopped == "pose", stopped == "scan"
    for trial in range(2):
        drive(feeder)
        stale_before = node.sensor_faults["pose_stale"]
        # Execute: the stream(s) stop, the other goes on at 20 Hz.
        start = len(feeder.commands)
        feeder.spin_until(
            lambda start=start: any(zero(c) for c in feeder.commands[start:]),
            f"trial {trial}: a zero Twist after the {stopped} stream(s) stopped",
            scan=keep_scan,
            pose=keep_pose,
        )
        if stopped == "pose":  # scans go on: 10 of them are refused for the stale pose
            feeder.spin_until(
                lambda before=stale_before: node.sensor_faults["pose_stale"] >= before + 10,
                "10 scans refused for a stale pose",
                pose=False,
            )
        else:  # nothing to decide on: a while with the other stream (if any) going on
            feeder.run(0.5, scan=False, pose=keep_pose)
        # Assert: stopped, and nothing moved the robot again while the stream was stopped.
        assert stays_stopped(feeder.commands[start:]), feeder.commands[start:]
    assert all_finite(feeder.commands)


@pytest.mark.parametrize(
    "fault",
    ["all_nan", "all_below_range_min", "bad_geometry"],
)
def test_a_scan_without_a_usable_beam_stops_the_robot_and_teaches_nothing(robot, fault):
    # Prepare
    node, feeder = robot()
    drive(feeder)
    expected = "scan_bad_geometry" if fault == "bad_geometry" else "scan_no_valid_beam"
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
    feeder.spin_until(lambda: node.sensor_faults[expected] >= 1, f"a {expected} fault")
    fault_began, added = len(feeder.commands), node.controller.agent.replay.total_added
    feeder.spin_until(lambda: node.sensor_faults[expected] >= 10, f"10 {expected} faults")
    # Assert: zero commands only (after those on their way), counted, no transition learnt.
    assert stays_stopped(feeder.commands[fault_began:]), feeder.commands[fault_began:]
    assert node.controller.agent.replay.total_added == added
    # The sensors recover: the robot drives and learns again, without a transition across.
    if fault == "bad_geometry":
        feeder.scan_pub.publish = original
    feeder.ranges[:] = np.inf
    drive(feeder)
    feeder.spin_until(lambda: node.controller.agent.replay.total_added > added, "a transition")
    assert node.controller.interrupted_transitions >= 1
    assert all_finite(feeder.commands)


def test_all_inf_and_mixed_scans_are_valid_and_commands_stay_finite(robot):
    # Prepare
    node, feeder = robot()
    rng = np.random.default_rng(3)
    # Execute: all +inf (nothing in range, REP 117), then a mix of NaN, +inf, 0 (below
    # range_min: invalid) and ranges. (-inf is "too close": a collision, not a fault.)
    drive(feeder)
    mixed = np.full(360, np.inf, dtype=np.float32)
    mixed[rng.choice(360, 120, replace=False)] = np.nan
    mixed[rng.choice(360, 20, replace=False)] = 0.0
    mixed[rng.choice(360, 60, replace=False)] = rng.uniform(0.5, 3.0, 60)
    feeder.ranges = mixed
    added = node.controller.agent.replay.total_added
    feeder.spin_until(
        lambda: node.controller.agent.replay.total_added >= added + 10, "10 mixed transitions"
    )
    drive(feeder)
    # Assert
    assert all_finite(feeder.commands)
    assert not node.sensor_faults
    values = node.controller.agent.replay.added_since(0)
    assert all(np.isfinite(array).all() for array in values.values())


@pytest.mark.parametrize("field", ["x", "quaternion", "inf"])
def test_a_non_finite_pose_stops_the_robot_and_teaches_nothing(robot, field):
    node, feeder = robot()
    drive(feeder)
    if field == "x":
        feeder.xy = (math.nan, 0.0)
    elif field == "quaternion":
        feeder.quaternion = (0.0, 0.0, math.nan, math.nan)
    else:
        feeder.xy = (0.0, math.inf)
    feeder.spin_until(lambda: node.sensor_faults["pose_non_finite"] >= 1, "a non-finite pose")
    fault_began, added = len(feeder.commands), node.controller.agent.replay.total_added
    feeder.spin_until(lambda: node.sensor_faults["pose_non_finite"] >= 10, "10 of them")
    assert stays_stopped(feeder.commands[fault_began:]), feeder.commands[fault_began:]
    assert node.controller.agent.replay.total_added == added
    feeder.xy, feeder.quaternion = (0.0, 0.0), (0.0, 0.0, 0.0, 1.0)
    drive(feeder)
    assert all_finite(feeder.commands)
    assert np.isfinite(replay_goal_distances(node)).all()


def test_a_jumping_pose_stops_the_robot_until_poses_agree_again(robot):
    # Prepare: the robot 3 m from its goal; max_pose_jump_m 0.5.
    node, feeder = robot(max_pose_jump_m=0.5)
    drive(feeder)
    # Execute: the localiser flips between the true pose and one 2.5 m away (0.5 m from the
    # goal) at every sample, then settles again. Each pose goes out alone and is taken before
    # its scan: a pose and a scan ready at once are served scan first (rclpy serves a node's
    # subscriptions in creation order), so a scan would be decided on the previous pose.
    jumps_before, skipped_before = node.sensor_faults["pose_jump"], node.skipped_decisions
    fault_began = added = None
    for index in range(12):
        feeder.xy = (2.5, 0.0) if index % 2 == 0 else (0.0, 0.0)
        feeder.publish(scan=False)
        feeder.spin_until(
            lambda index=index: node.sensor_faults["pose_jump"] >= jumps_before + index + 1,
            f"jump {index + 1} counted",
            scan=False,
            pose=False,
        )
        if fault_began is None:
            fault_began, added = len(feeder.commands), node.controller.agent.replay.total_added
        feeder.publish(pose=False)
        feeder.spin_until(
            lambda index=index: node.skipped_decisions >= skipped_before + index + 1,
            f"the scan after jump {index + 1} refused",
            scan=False,
            pose=False,
        )
    feeder.spin_until(
        lambda: any(zero(c) for c in feeder.commands[fault_began:]),
        "a zero Twist",
        scan=False,
        pose=False,
    )
    jumping = feeder.commands[fault_began:]
    assert node.controller.agent.replay.total_added == added
    feeder.xy = (0.0, 0.0)
    drive(feeder)
    feeder.spin_until(lambda: node.controller.agent.replay.total_added > added, "a transition")
    # Assert: stopped while jumping, every jump counted and its scan refused, no transition
    # saw the bogus pose, and the robot drives again once poses agree.
    assert stays_stopped(jumping), jumping
    assert node.sensor_faults["pose_jump"] == jumps_before + 12
    assert node.skipped_decisions >= skipped_before + 12
    assert node.controller.interrupted_transitions >= 1
    assert replay_goal_distances(node).min() > 2.9  # 0.5 m would mean the bogus pose got in
    assert all_finite(feeder.commands)


def test_pose_jumps_are_not_checked_with_max_pose_jump_zero(robot):
    node, feeder = robot(max_pose_jump_m=0.0)
    drive(feeder)
    feeder.xy = (2.5, 0.0)
    feeder.spin_until(
        lambda: (
            node.controller.agent.replay.total_added > 0 and replay_goal_distances(node).min() < 0.6
        ),
        "a transition from 0.5 m off the goal",
    )
    drive(feeder)  # and it drives on
    assert not node.sensor_faults
