"""How soon the agent stops the robot: a stopped sensor stream, and a jumping pose.

The agent node (``lockstep:=false``, the hardware path) runs in this process on an isolated
localhost domain with the Turtlebot2 profile's safety parameters (``max_sensor_age_s``,
``watchdog_period_s``, ``max_pose_jump_m`` from ``fl_swarm_bringup/config/turtlebot2.yaml``) and
a freshly initialised paper-size policy in eval mode, fed by ``tests/fake_robot.py`` at the
lidar's 10 Hz. Per trial the robot drives, then:

- ``scan``, ``pose`` or ``both`` stopped: latency from the last sample of the stopped stream to
  the first zero Twist received; the design bound is ``max_sensor_age_s + watchdog_period_s``.
  A *false stop* is a zero Twist while both streams were fresh; a *move after the stop* is a
  driving command received after that zero while the stream was still stopped.
- ``pose_jump``: the pose flips 2.5 m (> ``max_pose_jump_m``) at every sample; latency from
  publishing the first jumped sample to the first zero Twist. By design the next sample's scan
  is refused at the latest: one sensor period, plus delivery (rclpy serves a scan and a pose
  ready at once scan first, so the jumped sample's own scan is decided on the previous pose).

Times are this process's ``time.monotonic()`` at publish and at the command's callback, so they
include DDS delivery both ways and this thread's scheduling. Two cores shared with other work:
figures are pessimistic; the load average is recorded. The tests
(``fl_swarm_agent/test/test_agent_sensor_faults.py``) assert only that the stop comes and that
nothing moves the robot after it; the latencies are measured here.

    python benchmarks/bench_watchdog.py [--trials N] [--out PATH]

Writes benchmarks/results/watchdog.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for _path in ("tests", "fl_swarm_msgs_py", "fl_swarm_agent", "fl_swarm_bringup"):
    if str(ROOT / _path) not in sys.path:
        sys.path.insert(0, str(ROOT / _path))

import yaml  # noqa: E402

from fl_swarm_msgs_py.isolation import isolate_ros_environment  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results" / "watchdog.json"
PROFILE = ROOT / "fl_swarm_bringup" / "config" / "turtlebot2.yaml"
SENSOR_PERIOD_S = 0.1
"""The RPLidar A2's 10 Hz; the fake localiser publishes its pose with each scan."""
TARGET_S = 0.5
"""Issue 18's bound on the watchdog's stop."""
STOPPED_WINDOW_S = 1.0
"""How long a stream stays stopped after the zero Twist, watching for moves."""
SAFETY_PARAMETERS = ("max_sensor_age_s", "watchdog_period_s", "max_pose_jump_m")


def profile_parameters() -> dict[str, float]:
    data = yaml.safe_load(PROFILE.read_text(encoding="utf-8"))
    values = data["/**"]["ros__parameters"]
    return {name: float(values[name]) for name in SAFETY_PARAMETERS}


def is_zero(command: tuple[float, float, float]) -> bool:
    return command[1] == command[2] == 0.0


class Bench:
    """One agent node and its fake robot on one executor, spun by this thread."""

    def __init__(self, context: Any, policy: Path, params: dict[str, float]) -> None:
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.parameter import Parameter

        from fl_swarm_agent.agent_node import AgentNode

        from fake_robot import FakeRobot

        values: dict[str, Any] = {
            "lockstep": False,
            "mode": "eval",
            "policy": str(policy),
            **params,
        }
        self.executor = SingleThreadedExecutor(context=context)
        self.agent = AgentNode(
            context=context,
            namespace="/robot_0",
            parameter_overrides=[Parameter(k, value=v) for k, v in values.items()],
        )
        self.executor.add_node(self.agent)
        import rclpy

        self.robot_node = rclpy.create_node("bench_robot", namespace="/robot_0", context=context)
        self.robot = FakeRobot(self.robot_node, self.executor)
        self.robot.wait_matched()

    def spin(self, seconds: float, scan: bool, pose: bool) -> None:
        """Publish the switched-on streams every sensor period for ``seconds``."""
        self.robot.run(seconds, scan=scan, pose=pose, period=SENSOR_PERIOD_S)

    def drive(self) -> int:
        """Feed both streams until a driving command arrives; the index after it."""
        start = len(self.robot.commands)
        deadline = time.monotonic() + 30.0
        while not any(not is_zero(c) for c in self.robot.commands[start:]):
            if time.monotonic() > deadline:
                raise TimeoutError("the agent never drove")
            self.spin(SENSOR_PERIOD_S, scan=True, pose=True)
        self.spin(0.5, scan=True, pose=True)  # drive on: a steady state before the fault
        return len(self.robot.commands)

    def first_zero_after(self, start: int, timeout_s: float, scan: bool, pose: bool) -> int:
        deadline = time.monotonic() + timeout_s
        while True:
            for index in range(start, len(self.robot.commands)):
                if is_zero(self.robot.commands[index]):
                    return index
            if time.monotonic() > deadline:
                raise TimeoutError("no zero Twist")
            self.spin(0.01, scan=scan, pose=pose)

    def close(self) -> None:
        self.agent.destroy_node()
        self.robot_node.destroy_node()
        self.executor.shutdown()


def false_stops(commands: list[tuple[float, float, float]]) -> int:
    """Zero Twists after the first driving command of a drive (before it, the agent is still
    refusing the first scan after a stop, taken before its pose)."""
    first = next((i for i, c in enumerate(commands) if not is_zero(c)), len(commands))
    return sum(is_zero(c) for c in commands[first:])


def stopped_stream_trial(bench: Bench, stopped: str) -> dict[str, Any]:
    robot = bench.robot
    driving_from = len(robot.commands)
    start = bench.drive()
    keep_scan, keep_pose = stopped == "pose", stopped == "scan"
    last = {"both": max(robot.last_scan, robot.last_pose), "scan": robot.last_scan}.get(
        stopped, robot.last_pose
    )
    zero = bench.first_zero_after(start, 10.0, keep_scan, keep_pose)
    bench.spin(STOPPED_WINDOW_S, scan=keep_scan, pose=keep_pose)
    moves_after = sum(not is_zero(c) for c in robot.commands[zero:])
    return {
        "latency_s": robot.commands[zero][0] - last,
        "false_stops": false_stops(robot.commands[driving_from:start]),
        "moves_after_stop": moves_after,
    }


def pose_jump_trial(bench: Bench) -> dict[str, Any]:
    robot = bench.robot
    driving_from = len(robot.commands)
    start = bench.drive()
    robot.xy = (2.5, 0.0)
    robot.publish()
    jumped_at = robot.last_scan
    deadline = time.monotonic() + 10.0
    zero = None
    flips = 1
    while zero is None:
        if time.monotonic() > deadline:
            raise TimeoutError("no zero Twist after the jump")
        next_flip = time.monotonic() + SENSOR_PERIOD_S
        while time.monotonic() < next_flip and zero is None:
            bench.executor.spin_once(timeout_sec=0.005)
            zero = next(
                (i for i in range(start, len(robot.commands)) if is_zero(robot.commands[i])), None
            )
        if zero is None:
            robot.xy = (0.0, 0.0) if flips % 2 else (2.5, 0.0)
            robot.publish()
            flips += 1
    robot.xy = (0.0, 0.0)
    return {
        "latency_s": robot.commands[zero][0] - jumped_at,
        "samples_until_stop": flips,
        "false_stops": false_stops(robot.commands[driving_from:start]),
    }


def summary(values: list[float]) -> dict[str, float]:
    ordered = sorted(values)
    return {
        "min": round(ordered[0], 4),
        "median": round(statistics.median(ordered), 4),
        "p95": round(ordered[min(len(ordered) - 1, round(0.95 * (len(ordered) - 1)))], 4),
        "max": round(ordered[-1], 4),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--trials", type=int, default=20, help="trials per scenario")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args()
    isolate_ros_environment()
    import rclpy
    import torch

    from fl_swarm_agent.config import AgentConfig
    from fl_swarm_agent.ddpg import DDPGAgent

    torch.set_num_threads(1)
    params = profile_parameters()
    load_start = os.getloadavg()
    context = rclpy.Context()
    rclpy.init(context=context)
    raw: dict[str, list[dict[str, Any]]] = {"both": [], "scan": [], "pose": [], "pose_jump": []}
    with tempfile.TemporaryDirectory() as tmp:
        policy = Path(tmp) / "policy"
        DDPGAgent(AgentConfig()).save(str(policy), include_replay=False)
        bench = Bench(context, policy, params)
        try:
            for trial in range(args.trials):
                for name in ("both", "scan", "pose"):
                    raw[name].append(stopped_stream_trial(bench, name))
                raw["pose_jump"].append(pose_jump_trial(bench))
                print(f"trial {trial + 1}/{args.trials}", file=sys.stderr)
        finally:
            bench.close()
            rclpy.shutdown(context=context)
    stream_bound = params["max_sensor_age_s"] + params["watchdog_period_s"]
    scenarios: dict[str, Any] = {}
    for name, rows in raw.items():
        latencies = [row["latency_s"] for row in rows]
        design: dict[str, Any] = (
            {
                "design_bound_s": round(stream_bound, 4),
                "over_design_bound": sum(x > stream_bound for x in latencies),
            }
            if name != "pose_jump"
            else {
                "design": "the next sample's scan is refused: one sensor period after the "
                "jumped sample (its own scan may be decided on the previous pose), plus delivery"
            }
        )
        scenarios[name] = {
            "trials": len(rows),
            "latency_s": summary(latencies),
            **design,
            "over_target": sum(x > TARGET_S for x in latencies),
            "false_stops": sum(row["false_stops"] for row in rows),
            **(
                {"moves_after_stop": sum(row["moves_after_stop"] for row in rows)}
                if name != "pose_jump"
                else {"samples_until_stop_max": max(row["samples_until_stop"] for row in rows)}
            ),
            "latencies_s": [round(x, 4) for x in latencies],
        }
    result = {
        "command": f"benchmarks/bench_watchdog.py --trials {args.trials}",
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_start": load_start,
        "load_average_end": os.getloadavg(),
        "profile": str(PROFILE.relative_to(ROOT)),
        "parameters": params,
        "sensor_period_s": SENSOR_PERIOD_S,
        "target_s": TARGET_S,
        "note": (
            "latency = first zero Twist received minus the last sample of the stopped stream "
            "(pose_jump: minus the first jumped sample), this process's monotonic clock, DDS "
            "both ways included; shared 2-core machine: pessimistic"
        ),
        "scenarios": scenarios,
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    for name, row in scenarios.items():
        lat = row["latency_s"]
        print(
            f"{name:9s} median {lat['median']:.3f} s  p95 {lat['p95']:.3f} s  max {lat['max']:.3f}"
            f" s: {row.get('over_design_bound', '-')} over the design bound, "
            f"{row['over_target']} over {TARGET_S} s, false stops {row['false_stops']}"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
