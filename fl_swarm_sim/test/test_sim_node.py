"""The sim node as a real process on the test's isolated domain, driven by in-process agents.

Every wait is on a condition (discovery via graph_wait, or a message arriving), never a sleep.
"""

from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

pytestmark = [pytest.mark.ros, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[2]
STEP_TIMEOUT_S = 0.4


def sim_command(**params: object) -> list[str]:
    args = [sys.executable, "-m", "fl_swarm_sim.sim_node", "--ros-args"]
    for name, value in params.items():
        args += ["-p", f"{name}:={value}"]
    return args


def sim_env() -> dict[str, str]:
    env = dict(os.environ)  # the isolated domain, and the ros-wheels bootstrap pair
    paths = [str(REPO / "fl_swarm_sim"), str(REPO / "fl_swarm_msgs_py")]
    env["PYTHONPATH"] = os.pathsep.join([*paths, env.get("PYTHONPATH", "")])
    env["PYTHONUNBUFFERED"] = "1"
    return env


@pytest.fixture
def start_sim(tmp_path: Path) -> Iterator[Any]:
    """Start sim_node processes; each is interrupted (then killed if need be) afterwards."""
    procs: list[tuple[subprocess.Popen[bytes], Path]] = []

    def start(**params: object) -> tuple[subprocess.Popen[bytes], Path]:
        log = tmp_path / f"sim_{len(procs)}.log"
        with open(log, "wb") as out:
            proc = subprocess.Popen(
                sim_command(**params), env=sim_env(), stdout=out, stderr=subprocess.STDOUT
            )
        procs.append((proc, log))
        return proc, log

    yield start
    for proc, _ in procs:
        if proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


class Agents:
    """Per-robot scan/pose/goal subscriptions and stamped command publishers in one test node.

    The lockstep sim starts once every robot's scan has a subscriber and its cmd_vel_stamped a
    publisher, each as the sim sees it. The sim's matches only prove delivery from the sim, so
    the command publishers come first and are waited on from this side (a reliable volatile
    writer drops what it publishes before it has matched the sim's reader: an answer to step 1
    lost so). The subscriptions come only then, and the sim cannot step before they match,
    so this recorder hears step 1. (A pose subscription matched after step 1 lost pose 1 and
    shifted the compared trace.)
    """

    def __init__(self, make_node: Any, rclpy_context: Any, num_robots: int) -> None:
        from geometry_msgs.msg import PoseStamped, TwistStamped
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import LaserScan
        from std_srvs.srv import Trigger

        from fl_swarm_msgs_py import topics
        from fl_swarm_msgs_py.qos import COMMAND_QOS, LATEST_STATE_QOS, SENSOR_QOS

        from graph_wait import wait_until

        self.node = make_node("test_agents")
        self.executor = SingleThreadedExecutor(context=rclpy_context)
        self.executor.add_node(self.node)
        self.scans: list[list[Any]] = [[] for _ in range(num_robots)]
        self.poses: list[list[Any]] = [[] for _ in range(num_robots)]
        self.goals: list[list[Any]] = [[] for _ in range(num_robots)]
        self.cmd_pubs = [
            self.node.create_publisher(
                TwistStamped, topics.robot_topic(i, topics.CMD_VEL_STAMPED), COMMAND_QOS
            )
            for i in range(num_robots)
        ]
        wait_until(
            lambda: all(p.get_subscription_count() >= 1 for p in self.cmd_pubs),
            60.0,
            "the test agents' command publishers matched to the sim's subscriptions",
        )
        self.reset_clients = []
        self.scan_subs = []
        subscriptions = []
        for i in range(num_robots):
            t = lambda name, i=i: topics.robot_topic(i, name)  # noqa: E731
            # Pose before scan: the sim's scan writer matching this node's scan reader (its
            # start condition) then also implies it has heard of the pose reader announced
            # before it on the same reliable discovery stream.
            subscriptions.append(
                self.node.create_subscription(
                    PoseStamped, t(topics.POSE), self.poses[i].append, SENSOR_QOS
                )
            )
            self.scan_subs.append(
                self.node.create_subscription(
                    LaserScan, t(topics.SCAN), self.scans[i].append, SENSOR_QOS
                )
            )
            subscriptions.append(self.scan_subs[-1])
            self.node.create_subscription(
                PoseStamped, t(topics.GOAL), self.goals[i].append, LATEST_STATE_QOS
            )
            self.reset_clients.append(self.node.create_client(Trigger, t(topics.RESET_EPISODE)))
        wait_until(
            lambda: all(s.get_publisher_count() >= 1 for s in subscriptions),
            60.0,
            "the test agents' subscriptions matched to the sim's publishers",
        )
        self._twist_type = TwistStamped
        self._trigger = Trigger

    def spin_until(self, condition: Any, timeout_s: float, what: str) -> None:
        from graph_wait import wait_until

        wait_until(condition, timeout_s, what, lambda t: self.executor.spin_once(timeout_sec=t))

    def wait_for_scan(self, robot: int, count: int, timeout_s: float = 20.0) -> Any:
        self.spin_until(lambda: len(self.scans[robot]) >= count, timeout_s, f"scan {count}")
        return self.scans[robot][count - 1]

    def answer(self, robot: int, stamp: Any, linear: float, angular: float = 0.0) -> None:
        msg = self._twist_type()
        msg.header.stamp = stamp
        msg.twist.linear.x = linear
        msg.twist.angular.z = angular
        self.cmd_pubs[robot].publish(msg)

    def reset(self, robot: int) -> Any:
        from graph_wait import wait_until

        client = self.reset_clients[robot]
        wait_until(client.service_is_ready, 15.0, "reset_episode service")
        future = client.call_async(self._trigger.Request())
        self.spin_until(future.done, 10.0, "reset_episode response")
        return future.result()


def stamp_ns(stamp: Any) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def test_lockstep_prompt_slow_and_missing_robots(
    start_sim: Any, make_node: Any, rclpy_context: Any
) -> None:
    # Prepare: three robots in separate rooms. Robot 0 answers at once, robot 1 only after the
    # sim gave up on the step (its answer is late), robot 2 never answers.
    proc, log = start_sim(
        num_robots=3, layout="train_4x4", step_timeout_s=STEP_TIMEOUT_S, start_timeout_s=20.0
    )
    agents = Agents(make_node, rclpy_context, 3)
    steps = 6

    # Execute
    first = agents.wait_for_scan(0, 1)
    agents.wait_for_scan(1, 1)
    for k in range(1, steps + 1):
        scan0 = agents.wait_for_scan(0, k)
        agents.answer(0, scan0.header.stamp, 0.2)
        if k > 1:  # robot 1 answers step k-1 only once step k is out: always too late
            agents.answer(1, agents.wait_for_scan(1, k - 1).header.stamp, 0.2)
    last = agents.wait_for_scan(0, steps + 1)
    agents.spin_until(lambda: len(agents.poses[1]) >= steps + 1, 10.0, "robot 1 poses")

    # Assert: stamps exactly one control period apart; every step closed by its timeout
    # (robot 2 missed each), not by a clock (how long a step waits is the sim's timer's).
    assert stamp_ns(first.header.stamp) == 100_000_000
    assert stamp_ns(last.header.stamp) == (steps + 1) * 100_000_000
    assert len(first.ranges) == 360 and first.range_max == pytest.approx(3.5)
    assert first.angle_increment == pytest.approx(2 * 3.141592653589793 / 360)
    p0 = [p.pose.position for p in agents.poses[0][: steps + 1]]
    p1 = [p.pose.position for p in agents.poses[1][: steps + 1]]
    moved0 = ((p0[-1].x - p0[0].x) ** 2 + (p0[-1].y - p0[0].y) ** 2) ** 0.5
    moved1 = ((p1[-1].x - p1[0].x) ** 2 + (p1[-1].y - p1[0].y) ** 2) ** 0.5
    assert moved0 > 0.05  # 6 steps towards 0.2 m/s
    assert moved1 == 0.0  # its late commands were never applied to a later step
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=15) == 0
    text = log.read_text()
    assert "no answer within 0.4 s" in text
    assert "dropped a late command" in text
    counts = {
        int(m["robot"]): (int(m["answered"]), int(m["missed"]), int(m["late"]))
        for m in re.finditer(
            r"robot_(?P<robot>\d): (?P<answered>\d+) answered, (?P<missed>\d+) missed, "
            r"(?P<late>\d+) late",
            text,
        )
    }
    # Robot 0 answered its 6 steps in time (it may miss step 7, which nobody answers, if the
    # SIGINT comes after that step's timeout); robot 1's answers were all late.
    assert counts[0][0] == steps and counts[0][2] == 0, text
    assert counts[1][0] == 0 and counts[1][2] >= steps - 1, text
    assert counts[2][0] == 0 and counts[2][1] >= steps, text


def run_prompt_episode(
    start_sim: Any, make_node: Any, rclpy_context: Any, name: str, seed: int
) -> list[tuple[float, ...]]:
    proc, log = start_sim(num_robots=2, layout="eval_real_4x3", seed=seed, step_timeout_s=5.0)
    agents = Agents(make_node, rclpy_context, 2)
    agents.node.get_logger().info(f"run {name}")
    # The goal topic keeps only its latest sample for a late joiner: wait for episode 0's goal
    # so a goal subscription matched after the reset cannot miss it.
    agents.spin_until(lambda: len(agents.goals[0]) >= 1, 20.0, "the first goal")
    # Discover the reset service now: found mid-loop under CI load, its discovery outlasted the
    # 5 s step timeout once, robot 0 missed step 15 and the reset began at step 17.
    from graph_wait import wait_until

    wait_until(agents.reset_clients[0].service_is_ready, 30.0, "reset_episode service")
    trace: list[tuple[float, ...]] = []
    for k in range(1, 31):
        for robot, (v, w) in enumerate([(0.15, 0.5), (0.1, -0.3)]):
            scan = agents.wait_for_scan(robot, k)
            if robot == 0 and k == 15:
                response = agents.reset(0)
                assert response.success and "episode 1 at step 16" in response.message
                continue
            agents.answer(robot, scan.header.stamp, v, w)
    agents.wait_for_scan(0, 31)
    agents.spin_until(lambda: len(agents.poses[1]) >= 31, 10.0, "poses")
    agents.spin_until(lambda: len(agents.goals[0]) >= 2, 10.0, "the new goal")
    for robot in range(2):
        for p in agents.poses[robot][:31]:
            trace.append((robot, stamp_ns(p.header.stamp), p.pose.position.x, p.pose.position.y))
    for g in agents.goals[0]:
        trace.append((9, stamp_ns(g.header.stamp), g.pose.position.x, g.pose.position.y))
    proc.send_signal(signal.SIGINT)
    assert proc.wait(timeout=15) == 0
    # Every step of the trace answered in time: no step before 31 closed by its timeout (the
    # first miss is always logged; step 31, which nobody answers, may time out before the
    # SIGINT). A dropped late answer for a closed step cannot change the trace.
    missed_steps = [int(n) for n in re.findall(r"step (\d+): no answer within", log.read_text())]
    assert all(n >= 31 for n in missed_steps), missed_steps
    for node in (agents.node,):
        agents.executor.remove_node(node)
    return trace


def test_lockstep_is_deterministic_with_a_reset(
    start_sim: Any, make_node: Any, rclpy_context: Any
) -> None:
    # Execute: the same seed twice, with a reset of robot 0 at step 15.
    a = run_prompt_episode(start_sim, make_node, rclpy_context, "a", seed=5)
    b = run_prompt_episode(start_sim, make_node, rclpy_context, "b", seed=5)

    # Assert
    assert a == b
    goals = [t for t in a if t[0] == 9]
    assert [g[1] for g in goals] == [100_000_000, 1_600_000_000]  # episode 1 starts at step 16
    robot0 = [t for t in a if t[0] == 0]
    jump = ((robot0[15][2] - robot0[14][2]) ** 2 + (robot0[15][3] - robot0[14][3]) ** 2) ** 0.5
    assert jump > 0.05  # teleported to a new start between steps 15 and 16


def test_lockstep_publishes_clock_first_on_every_step_with_its_stamp(
    start_sim: Any, make_node: Any, rclpy_context: Any
) -> None:
    from geometry_msgs.msg import PoseStamped
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import LaserScan

    from fl_swarm_msgs_py import topics
    from fl_swarm_msgs_py.qos import CLOCK_QOS, SENSOR_QOS

    from graph_wait import wait_until

    # Prepare: two robots; record each message's stamp and when its writer sent it. The sim
    # waits for two subscriptions to each scan and pose, the recorder's and the agents': the
    # recorder alone (with the agents' command publishers, made first) must not start it.
    start_sim(
        num_robots=2,
        layout="train_4x4",
        step_timeout_s=5.0,
        start_timeout_s=20.0,
        start_subscribers=2,
    )
    recorder = make_node("recorder")
    sent: dict[str, list[tuple[int, int]]] = {"clock": []}

    def record(key: str, stamp: Any) -> Any:
        sent.setdefault(key, [])
        return lambda msg, info: sent[key].append((stamp_ns(stamp(msg)), info["source_timestamp"]))

    subscriptions = [
        recorder.create_subscription(
            Clock, topics.CLOCK, record("clock", lambda m: m.clock), CLOCK_QOS
        )
    ]
    for i in range(2):
        for name, kind in ((topics.SCAN, LaserScan), (topics.POSE, PoseStamped)):
            subscriptions.append(
                recorder.create_subscription(
                    kind,
                    topics.robot_topic(i, name),
                    record(f"{name}{i}", lambda m: m.header.stamp),
                    SENSOR_QOS,
                )
            )
    wait_until(
        lambda: all(s.get_publisher_count() >= 1 for s in subscriptions),
        20.0,
        "the recorder matched to the sim's publishers",
    )
    agents = Agents(make_node, rclpy_context, 2)
    agents.executor.add_node(recorder)
    steps = 8

    # Execute: answer each step only once its clock is in, so the clock cannot run ahead.
    for k in range(1, steps + 1):
        for robot in range(2):
            agents.wait_for_scan(robot, k)
        agents.spin_until(lambda k=k: len(sent["clock"]) >= k, 10.0, f"clock {k}")
        assert [c[0] for c in sent["clock"]] == [n * 100_000_000 for n in range(1, k + 1)]
        for robot in range(2):
            agents.answer(robot, agents.scans[robot][k - 1].header.stamp, 0.1)
    agents.spin_until(
        lambda: all(len(sent[f"{n}{i}"]) >= steps for n in ("scan", "pose") for i in range(2)),
        10.0,
        "the recorded scans and poses",
    )

    # Assert: one clock per step, stamped like that step's scans and poses, and sent before them.
    for k in range(steps):
        clock_stamp, clock_sent = sent["clock"][k]
        for key in ("scan0", "scan1", "pose0", "pose1"):
            stamp, when = sent[key][k]
            assert stamp == clock_stamp == (k + 1) * 100_000_000
            assert clock_sent <= when, f"step {k + 1}: {key} was sent before /clock"


def test_free_run_steps_on_its_own_on_plain_cmd_vel(
    start_sim: Any, make_node: Any, rclpy_context: Any
) -> None:
    from geometry_msgs.msg import Twist

    from fl_swarm_msgs_py import topics
    from fl_swarm_msgs_py.qos import COMMAND_QOS

    from graph_wait import wait_for_subscribers

    # Prepare
    start_sim(num_robots=1, layout="empty_4x4", mode="free_run", command_timeout_s=5.0)
    agents = Agents(make_node, rclpy_context, 1)
    cmd = agents.node.create_publisher(Twist, topics.robot_topic(0, topics.CMD_VEL), COMMAND_QOS)
    wait_for_subscribers(cmd)
    twist = Twist()
    twist.angular.z = 1.0

    # Execute: stream plain commands, never answering a step, while 15 scans arrive (its
    # wall-clock timer's rate is the timer's business, not asserted on a shared machine).
    agents.wait_for_scan(0, 1)
    start_count = len(agents.scans[0])

    def streamed() -> bool:
        cmd.publish(twist)
        return len(agents.scans[0]) >= start_count + 15

    agents.spin_until(streamed, 30.0, "15 free-running scans")

    # Assert: consecutive steps of simulated time, one control period apart, and turning.
    stamps = [stamp_ns(s.header.stamp) for s in agents.scans[0][start_count - 1 :]]
    assert all(b - a == 100_000_000 for a, b in itertools.pairwise(stamps)), stamps
    agents.spin_until(lambda: len(agents.poses[0]) >= 5, 10.0, "poses")
    yaws = [p.pose.orientation.z for p in agents.poses[0][-5:]]
    assert len(set(yaws)) > 1  # turning


@pytest.mark.parametrize(
    ("params", "message"),
    [
        ({"mode": "fast"}, "parameter 'mode' must be one of"),
        ({"physics_rate_hz": 25.0}, "whole multiple"),
        ({"layout": "atlantis"}, "no packaged layout named 'atlantis'"),
        ({"num_robots": "many"}, "parameter 'num_robots'"),
    ],
)
def test_bad_parameters_exit_non_zero_with_the_reason(
    params: dict[str, object], message: str
) -> None:
    # Execute
    result = subprocess.run(
        sim_command(**params), env=sim_env(), capture_output=True, text=True, timeout=60
    )

    # Assert
    assert result.returncode == 2, result.stderr
    assert message in result.stderr + result.stdout


@pytest.mark.ros
def test_a_start_timer_event_delivered_twice_starts_the_lockstep_once(rclpy_context) -> None:
    # Prepare: a lockstep sim node with no agents and no start wait; the events executor can
    # deliver start-timer events queued before the timer is destroyed (a CI run's sim node
    # logged "all agents connected, stepping" twice and dropped step 1's answers as late).
    from rclpy.parameter import Parameter

    from fl_swarm_sim.sim_node import SimNode

    node = SimNode(
        context=rclpy_context,
        parameter_overrides=[
            Parameter("num_robots", value=1),
            Parameter("start_timeout_s", value=0.0),
        ],
    )
    try:
        # Execute: the start timer's callback, twice.
        node._try_start()
        node._try_start()

        # Assert: one start, one published observation (step 1).
        assert node.step_index == 1
    finally:
        node.destroy_node()
