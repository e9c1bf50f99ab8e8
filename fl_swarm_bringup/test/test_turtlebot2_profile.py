"""The Turtlebot2 profile (config/turtlebot2.yaml) and the RPLidar A2 scan it runs on.

The profile is checked through the node's own validation and, in a real agent_node process
started as the bring-up guide starts it (``--params-file``, ``-r cmd_vel:=commands/velocity``),
against a Kobuki's velocity topic. The RPLidar test shows that a 720-beam, 10 m scan gives the
policy the observation a 360-beam, 3.5 m LDS-01 scan of the same room gives it.
"""

from __future__ import annotations

import math
import os
import signal
import subprocess
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml

from fl_swarm_agent.agent_params import AgentNodeConfig, parameter_defaults
from fl_swarm_agent.config import AgentConfig, NetworkConfig, ObservationConfig
from fl_swarm_agent.observation import ScanGeometry, laser_features

PACKAGE = Path(__file__).resolve().parents[1]
PROFILE = PACKAGE / "config" / "turtlebot2.yaml"
KOBUKI_VELOCITY = "commands/velocity"
"""kobuki_node's velocity command topic, relative to the robot's namespace."""

# The RPLidar A2 as rplidar_ros publishes it: counter-clockwise from π − 359° to π, 720 beams.
RPLIDAR_BEAMS = 720
RPLIDAR_ANGLE_MIN = math.pi - math.radians(359.0)
RPLIDAR = ScanGeometry(
    angle_min=RPLIDAR_ANGLE_MIN,
    angle_increment=(math.pi - RPLIDAR_ANGLE_MIN) / (RPLIDAR_BEAMS - 1),
    range_min=0.2,
    range_max=10.0,
)
LDS = ScanGeometry(angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12, range_max=3.5)
"""The Turtlebot3 LDS-01 of the simulator, which the policy was trained on."""

ARENA = (4.0, 3.0)
POLE = ((3.3, 1.1), 0.02)
"""A 4 cm pole: centre [m], radius [m]."""


def profile_values() -> dict[str, Any]:
    data = yaml.safe_load(PROFILE.read_text(encoding="utf-8"))
    return dict(data["/**"]["ros__parameters"])


PACKAGED_OPTIONS = (
    "ddpg.algorithm=td3",
    "observation.history=2",
    "observation.previous_action=true",
    "network.obs_dim=52",
)
"""What the packaged policy was made with: TD3 and both observation options."""


@pytest.fixture(params=["checkpoint", "package"])
def policy(request: pytest.FixtureRequest, tmp_path: Path) -> Path:
    """A checkpoint of a freshly initialised agent with the default (paper) networks, or a
    policy package (fl_swarm_agent.policy_package) of a TD3 agent with a two-scan history and
    the previous command in its 52 inputs, after a few gradient steps on random transitions."""
    from fl_swarm_agent.config import apply_overrides
    from fl_swarm_agent.ddpg import DDPGAgent
    from fl_swarm_agent.policy_package import save_policy
    from fl_swarm_agent.replay_buffer import Transition

    path = tmp_path / "policy"
    if request.param == "checkpoint":
        DDPGAgent(AgentConfig()).save(str(path), include_replay=False)
        return path
    config = apply_overrides(AgentConfig(), [*PACKAGED_OPTIONS, "ddpg.learning_starts=64"])
    agent = DDPGAgent(config)
    rng = np.random.default_rng(0)
    for _ in range(96):
        obs, next_obs = rng.uniform(size=(2, 52)).astype(np.float32)
        agent.observe(Transition(obs, agent.act(obs), float(rng.normal()), next_obs, False))
        agent.update()
    assert agent.updates > 0
    save_policy(path, config, agent.get_actor_weights())
    return path


@pytest.fixture
def swarm_key(tmp_path: Path) -> Path:
    path = tmp_path / "swarm.key"
    path.write_bytes(os.urandom(32))
    path.chmod(0o600)
    return path


def scene_ranges(
    geometry: ScanGeometry, beams: int, pose: tuple[float, float, float]
) -> np.ndarray:
    """(beams,) exact ranges [m] from ``pose`` to the arena walls and the pole."""
    x, y, yaw = pose
    angles = yaw + geometry.angle_min + geometry.angle_increment * np.arange(beams)
    dx, dy = np.cos(angles), np.sin(angles)
    with np.errstate(divide="ignore", invalid="ignore"):
        tx = np.where(dx > 0, (ARENA[0] - x) / dx, np.where(dx < 0, -x / dx, np.inf))
        ty = np.where(dy > 0, (ARENA[1] - y) / dy, np.where(dy < 0, -y / dy, np.inf))
    ranges = np.minimum(tx, ty)
    (cx, cy), radius = POLE
    ox, oy = x - cx, y - cy
    b = ox * dx + oy * dy
    disc = b * b - (ox * ox + oy * oy - radius * radius)
    hit = (disc >= 0) & (-b - np.sqrt(np.maximum(disc, 0.0)) > 0)
    pole = -b - np.sqrt(np.maximum(disc, 0.0))
    return np.where(hit, np.minimum(ranges, pole), ranges)


# ---------------------------------------------------------------------------------------------


def test_the_profile_passes_the_nodes_validation_with_each_parameters_type(
    policy: Path, swarm_key: Path
) -> None:
    # Prepare: the placeholders filled in as the guide says (-p policy:=... swarm_key_file:=...).
    values = profile_values()
    defaults = parameter_defaults()
    values.update(policy=str(policy), swarm_key_file=str(swarm_key), robot_id=2)

    # Execute
    config = AgentNodeConfig.from_values(values)

    # Assert: valid, and every value has its parameter's type (ROS refuses 1 for a double).
    wrong_types = {k: v for k, v in values.items() if type(v) is not type(defaults[k])}
    assert wrong_types == {}
    assert (config.mode, config.lockstep, config.transport) == ("eval", False, "chunked")
    assert config.swarm_key() is not None
    assert config.learning_config().reward.collision_distance == 0.25


def test_the_profile_keeps_commands_in_the_trained_range_and_its_stops_above_range_min() -> None:
    # Prepare
    values = profile_values()
    network = NetworkConfig()
    config = AgentNodeConfig.from_values(
        {**values, "mode": "train", "policy": "", "swarm_key_file": ""}
    )

    # Execute
    collision = config.learning_config().reward.collision_distance

    # Assert: no speed the policy never drove at (the sim's Burger clamp, the actor's ω bound),
    # the ω clamp does not cut into the actor's range, and both the collision test and the
    # safety stop act on ranges the RPLidar A2 can measure (readings below range_min are void).
    assert config.max_linear_speed <= AgentNodeConfig().max_linear_speed
    assert math.isclose(config.max_angular_speed, network.action_high[1], rel_tol=1e-4)
    assert RPLIDAR.range_min < collision < config.safety_stop_distance


def test_a_720_beam_10_m_rplidar_scan_reads_as_the_360_beam_lds_scan_it_was_trained_on() -> None:
    # Prepare: the robot 0.5 m from the 4 m wall, 0.6 m from the bottom wall, a pole nearby.
    pose = (3.5, 0.6, 0.0)
    lds = scene_ranges(LDS, 360, pose)
    lds[lds > LDS.range_max] = np.inf  # the LDS-01 sees nothing beyond 3.5 m
    rplidar = scene_ranges(RPLIDAR, RPLIDAR_BEAMS, pose).astype(np.float32)
    assert np.isfinite(rplidar).all() and rplidar.max() > LDS.range_max  # walls up to ~4.3 m
    # What the driver publishes besides: +inf where the A2 got no return (every 7th beam,
    # the near wall included), readings of the robot's own standoffs below range_min behind it.
    rplidar[::7] = np.inf
    behind = np.abs(np.abs(RPLIDAR.angle_min + RPLIDAR.angle_increment * np.arange(720)) - math.pi)
    rplidar[behind < math.radians(10)] = 0.11
    config = ObservationConfig()

    # Execute
    from_lds = laser_features(lds, LDS, config)
    from_rplidar = laser_features(rplidar, RPLIDAR, config)

    # Assert: the same features, near walls and pole included; beyond 0.8 m both read 0.
    np.testing.assert_allclose(from_rplidar, from_lds, atol=0.01)
    assert from_lds.max() == pytest.approx(1 - 0.5 / config.clip_range, abs=0.01)
    assert (from_lds > 0).sum() >= 6


# ---------------------------------------------------------------------------------------------


def rplidar_scan(stamp: Any) -> Any:
    from sensor_msgs.msg import LaserScan

    msg = LaserScan()
    msg.header.stamp = stamp
    msg.header.frame_id = "laser"
    msg.angle_min, msg.angle_max = RPLIDAR.angle_min, math.pi
    msg.angle_increment = RPLIDAR.angle_increment
    msg.range_min, msg.range_max = RPLIDAR.range_min, RPLIDAR.range_max
    msg.ranges = scene_ranges(RPLIDAR, RPLIDAR_BEAMS, (2.0, 1.5, 0.0)).astype(float).tolist()
    return msg


@pytest.mark.ros
@pytest.mark.slow
def test_agent_node_with_the_profile_drives_the_kobuki_topic_and_stops_when_the_scan_stops(
    rclpy_context: Any, make_node: Any, policy: Path, swarm_key: Path, tmp_path: Path
) -> None:
    # Prepare: agent_node as installed, started exactly as the bring-up guide says.
    from ament_index_python.packages import get_package_share_directory
    from geometry_msgs.msg import PoseStamped, Twist
    from sensor_msgs.msg import LaserScan

    from fl_swarm_msgs_py import topics
    from fl_swarm_msgs_py.executables import find_node_executable
    from fl_swarm_msgs_py.qos import COMMAND_QOS, LATEST_STATE_QOS, SENSOR_QOS

    from graph_wait import wait_for_subscribers, wait_until

    installed = Path(get_package_share_directory("fl_swarm_bringup")) / "config" / PROFILE.name
    assert installed.read_text() == PROFILE.read_text(), "run `make build`"
    namespace = topics.robot_namespace(0)
    command = [
        str(find_node_executable("fl_swarm_agent", "agent_node")),
        "--ros-args",
        "-r", f"__ns:={namespace}",
        "--params-file", str(installed),
        "-p", "robot_id:=0",
        "-p", f"policy:={policy}",
        "-p", f"swarm_key_file:={swarm_key}",
        "-r", f"{topics.CMD_VEL}:={KOBUKI_VELOCITY}",
    ]  # fmt: skip
    env = {**os.environ, "ROS_LOG_DIR": str(tmp_path / "ros_log"), "PYTHONUNBUFFERED": "1"}
    feeder = make_node("turtlebot2", namespace=namespace)
    scan_pub = feeder.create_publisher(LaserScan, topics.SCAN, SENSOR_QOS)
    pose_pub = feeder.create_publisher(PoseStamped, topics.POSE, SENSOR_QOS)
    goal_pub = feeder.create_publisher(PoseStamped, topics.GOAL, LATEST_STATE_QOS)
    commands: list[tuple[float, float, float]] = []
    feeder.create_subscription(
        Twist,
        KOBUKI_VELOCITY,
        lambda m: commands.append((time.monotonic(), m.linear.x, m.angular.z)),
        COMMAND_QOS,
    )
    from rclpy.executors import SingleThreadedExecutor

    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(feeder)

    def feed(scan: bool) -> None:
        deadline = time.monotonic() + 0.1  # the lidar's 10 Hz
        stamp = feeder.get_clock().now().to_msg()
        pose = PoseStamped()
        pose.header.stamp, pose.header.frame_id = stamp, topics.ARENA_FRAME
        pose.pose.position.x, pose.pose.position.y, pose.pose.orientation.w = 2.0, 1.5, 1.0
        pose_pub.publish(pose)
        if scan:
            scan_pub.publish(rplidar_scan(stamp))
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)

    log = tmp_path / "agent.log"
    with open(log, "wb") as out:
        agent = subprocess.Popen(command, env=env, stdout=out, stderr=subprocess.STDOUT)
    try:
        wait_for_subscribers(scan_pub, timeout_s=60.0)  # torch import and a 512-512 actor
        wait_for_subscribers(goal_pub)
        goal = PoseStamped()
        goal.header.stamp, goal.header.frame_id = feeder.get_clock().now().to_msg(), "arena"
        goal.pose.position.x, goal.pose.position.y = 3.5, 2.5
        goal_pub.publish(goal)

        # Execute: scans, poses and a goal until it drives; then only poses.
        wait_until(
            lambda: any(v > 0.0 for _, v, _ in commands),
            30.0,
            f"a driving command on {namespace}/{KOBUKI_VELOCITY}",
            spin_once=lambda _: feed(scan=True),
        )
        driving = [c for c in commands if c[1] > 0.0]
        stopped = len(commands)
        wait_until(
            lambda: any(v == w == 0.0 for _, v, w in commands[stopped:]),
            60.0,
            "the watchdog's zero Twist",
            spin_once=lambda _: feed(scan=False),
        )
        for _ in range(10):  # a second of poses without scans
            feed(scan=False)

        # Assert: commands within the profile's clamps on the Kobuki's topic, none on cmd_vel;
        # the watchdog stopped the robot and nothing moved it again without a scan. (How soon
        # it stops with the profile's sensor age: benchmarks/bench_watchdog.py.)
        values = profile_values()
        assert all(0.0 < v <= values["max_linear_speed"] for _, v, _ in driving)
        assert all(abs(w) <= values["max_angular_speed"] for _, _, w in driving)
        assert feeder.count_publishers(f"{namespace}/{topics.CMD_VEL}") == 0
        after = commands[stopped:]
        first_zero = next(i for i, (_, v, w) in enumerate(after) if v == w == 0.0)
        assert all(v == w == 0.0 for _, v, w in after[first_zero:]), after
        assert f"(> {values['max_sensor_age_s']} s): stopping the robot" in log.read_text()
        if (policy / "policy.yaml").is_file():  # the package set the inputs it was made with
            assert "sets network.obs_dim: 26 -> 52" in log.read_text()
            assert "loaded policy package" in log.read_text()
        assert agent.poll() is None, log.read_text()
    finally:
        agent.send_signal(signal.SIGINT)
        try:
            agent.wait(timeout=15)
        except subprocess.TimeoutExpired:
            agent.kill()
            agent.wait()
        executor.shutdown()
