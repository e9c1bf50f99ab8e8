"""The hardware chain in simulation, for the end-to-end test and its benchmark.

One robot's trained policy drives through the unseen 4 × 3 m arena with the sim node free-running
(wall-clock 10 Hz, as on hardware) and its overhead camera on, the WhyCode localiser turning
frames into poses, and the agent in eval mode (``lockstep:=false``). Two ways, otherwise equal:

- ``camera``: the sim publishes no true pose; the agent drives on the localiser's ``pose``.
- ``truth``: the sim publishes the true ``pose``; the localiser still runs on the same frames
  (its output remapped to ``localised_pose``), so both ways carry the same CPU load and the only
  difference is where the agent's pose comes from.

Both use the same sim seed, so robot 0 gets the same sequence of starts and goals (per-robot
generators: the sequence does not depend on timing); free-running timing still differs from
run to run. A recorder node in this process pairs each localised pose with the ground truth of
the same stamp (``ground_truth_pose``) and times how much later it arrived.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.executors import SingleThreadedExecutor

from fl_swarm_agent.run_log import EpisodeRecord
from fl_swarm_bringup import node_set
from fl_swarm_bringup.reports import load_episodes
from fl_swarm_bringup.supervisor import ProcessSpec, Supervisor
from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.planar import quaternion_to_yaw
from fl_swarm_msgs_py.qos import LATEST_STATE_QOS, SENSOR_QOS
from fl_swarm_sim.camera import ROBOT_MARKER_HEIGHT_M, pose_errors
from fl_swarm_sim.layouts import load_layout
from whycode_localiser.frame_transport import frames_environment
from whycode_localiser.localiser import DEFAULT_ROBOT_MARKER_IDS

from graph_wait import wait_until

LAYOUT = "eval_real_4x3"
ROBOT = 0
LOCALISED_POSE = "localised_pose"
"""Where the localiser's pose goes in a ``truth`` run (the agent drives on the true one)."""
_ENV = {"OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}


def _pose(msg: PoseStamped) -> tuple[int, tuple[float, float, float]]:
    q = msg.pose.orientation
    stamp = int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)
    return stamp, (msg.pose.position.x, msg.pose.position.y, quaternion_to_yaw(q.x, q.y, q.z, q.w))


@dataclass
class ChainRun:
    """What one run recorded."""

    episodes: list[EpisodeRecord]
    goals: list[tuple[float, float]]
    """Robot 0's goals in the order they were published."""
    truth: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    localised: dict[int, tuple[float, float, float]] = field(default_factory=dict)
    """stamp [ns] → (x, y, yaw)."""
    latency_ms: list[float] = field(default_factory=list)
    """Per localised pose: its arrival after the true pose of the same step (render, publish,
    transport and localisation of the frame)."""
    frames_sent: int = 0
    wall_s: float = 0.0

    def pose_error_stats(self) -> dict[str, float]:
        stamps = sorted(set(self.truth) & set(self.localised))
        position, yaw = pose_errors(
            [self.localised[s] for s in stamps], [self.truth[s] for s in stamps]
        )
        if not stamps:
            return {"matched": 0}
        return {
            "matched": len(stamps),
            "position_mean_m": float(position.mean()),
            "position_p95_m": float(np.percentile(position, 95)),
            "position_max_m": float(position.max()),
            "yaw_mean_deg": float(np.degrees(yaw.mean())),
            "yaw_p95_deg": float(np.degrees(np.percentile(yaw, 95))),
            "yaw_max_deg": float(np.degrees(yaw.max())),
        }


class _Recorder:
    def __init__(self, pose_topic: str, domain_id: int | None = None) -> None:
        self.context = rclpy.context.Context()
        rclpy.init(context=self.context, domain_id=domain_id)
        self.node = rclpy.create_node("camera_chain_recorder", context=self.context)
        self.goals: list[tuple[float, float]] = []
        self.truth: dict[int, tuple[float, float, float]] = {}
        self.localised: dict[int, tuple[float, float, float]] = {}
        self._truth_arrival: dict[int, float] = {}
        self.latency_ms: list[float] = []
        self._lock = threading.Lock()
        n = self.node
        n.create_subscription(
            PoseStamped, topics.robot_topic(ROBOT, topics.GROUND_TRUTH_POSE), self._on_truth,
            SENSOR_QOS,
        )  # fmt: skip
        n.create_subscription(PoseStamped, pose_topic, self._on_localised, SENSOR_QOS)
        n.create_subscription(
            PoseStamped, topics.robot_topic(ROBOT, topics.GOAL), self._on_goal, LATEST_STATE_QOS
        )
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(n)
        self._thread = threading.Thread(target=self._spin, daemon=True)
        self._thread.start()

    def _spin(self) -> None:
        while self.context.ok():
            try:
                self._executor.spin_once(timeout_sec=0.1)
            except Exception:  # shutdown while spinning
                return

    def _on_truth(self, msg: PoseStamped) -> None:
        stamp, pose = _pose(msg)
        with self._lock:
            self.truth[stamp] = pose
            self._truth_arrival[stamp] = time.monotonic()

    def _on_localised(self, msg: PoseStamped) -> None:
        now = time.monotonic()
        stamp, pose = _pose(msg)
        with self._lock:
            self.localised[stamp] = pose
            if stamp in self._truth_arrival:
                self.latency_ms.append(1000.0 * (now - self._truth_arrival[stamp]))

    def _on_goal(self, msg: PoseStamped) -> None:
        with self._lock:
            goal = (msg.pose.position.x, msg.pose.position.y)
            if not self.goals or self.goals[-1] != goal:
                self.goals.append(goal)

    def close(self) -> None:
        self._executor.shutdown()
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)
        self._thread.join(timeout=2.0)


def chain_specs(
    policy: Path,
    overrides: list[str],
    out_dir: Path,
    *,
    camera_poses: bool,
    seed: int,
    camera_rate_hz: float,
    big_shm: bool = True,
    episode_set: str = "train",
    domain_id: int | None = None,
) -> list[ProcessSpec]:
    """sim_node, localiser_node and robot 0's agent_node (eval) of one run, on ROS domain
    ``domain_id`` (None: the environment's)."""
    logs = out_dir / "logs"
    env = dict(_ENV)
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
    if big_shm:
        # The camera publisher's 512 kB SHM segment drops 2 MB frames (frame_transport).
        env.update(frames_environment())
    size = load_layout(LAYOUT).arenas[0].size
    sim = {
        "num_robots": 1,
        "layout": LAYOUT,
        "seed": seed,
        "episode_set": episode_set,
        "mode": "free_run",
        "camera": True,
        "camera_rate_hz": camera_rate_hz,
        "publish_ground_truth_pose": not camera_poses,
    }
    localiser_argv = node_set.node_argv(
        "whycode_localiser", "localiser_node", None, {"default_height": ROBOT_MARKER_HEIGHT_M}
    )
    # Numeric arrays (node_argv writes lists as string arrays).
    localiser_argv += ["-p", f"arena_size:=[{float(size[0])},{float(size[1])}]"]
    localiser_argv += ["-p", f"robot_ids:=[{ROBOT}]", "-p", "reliable_frames:=true"]
    localiser_argv += ["-p", f"robot_marker_ids:=[{DEFAULT_ROBOT_MARKER_IDS[ROBOT]}]"]
    if not camera_poses:
        pose = topics.robot_topic(ROBOT, topics.POSE)
        localiser_argv += ["-r", f"{pose}:={topics.robot_topic(ROBOT, LOCALISED_POSE)}"]
    agent = {
        "robot_id": ROBOT,
        "mode": "eval",
        "policy": str(policy),
        "overrides": overrides,
        "run_dir": str(out_dir),
        "lockstep": False,
        "use_sim_time": True,
    }
    agent_argv = node_set.node_argv(
        "fl_swarm_agent", "agent_node", topics.robot_namespace(ROBOT), agent
    )
    return [
        ProcessSpec("sim_node", node_set.node_argv("fl_swarm_sim", "sim_node", None, sim),
                    logs / "sim_node.log", env),
        ProcessSpec("localiser_node", localiser_argv, logs / "localiser_node.log", env),
        ProcessSpec("agent_node", agent_argv, logs / "agent_node.log", env),
    ]  # fmt: skip


def run_chain(
    policy: Path,
    overrides: list[str],
    out_dir: Path,
    *,
    camera_poses: bool,
    episodes: int,
    seed: int,
    timeout_s: float,
    camera_rate_hz: float = 5.0,
    big_shm: bool = True,
    episode_set: str = "train",
    domain_id: int | None = None,
) -> ChainRun:
    """Run robot 0's policy for ``episodes`` episodes (``episode_set``: the sim node's, e.g.
    ``test``); ``overrides`` must set the agent's ``training.episodes`` to ``episodes``. The
    run's nodes and recorder use ROS domain ``domain_id`` (None: the environment's), so two
    runs on two domains can go at once."""
    out_dir.mkdir(parents=True, exist_ok=True)
    pose_topic = topics.robot_topic(ROBOT, topics.POSE if camera_poses else LOCALISED_POSE)
    recorder = _Recorder(pose_topic, domain_id)
    started = time.monotonic()
    try:
        with Supervisor() as supervisor:
            for spec in chain_specs(
                policy, overrides, out_dir, camera_poses=camera_poses, seed=seed,
                camera_rate_hz=camera_rate_hz, big_shm=big_shm, episode_set=episode_set,
                domain_id=domain_id,
            ):  # fmt: skip
                supervisor.start(spec)

            def finished() -> bool:
                supervisor.check()
                return len(load_episodes(out_dir)) >= episodes

            wait_until(finished, timeout_s, f"{episodes} episodes in {out_dir}")
            wall = time.monotonic() - started
    finally:
        recorder.close()
    with recorder._lock:
        return ChainRun(
            episodes=load_episodes(out_dir),
            goals=list(recorder.goals),
            truth=dict(recorder.truth),
            localised=dict(recorder.localised),
            latency_ms=list(recorder.latency_ms),
            wall_s=wall,
        )


def sim_render_ms(out_dir: Path) -> tuple[float, float] | None:
    """Render p50 / p95 [ms] from the sim node's exit log line, if it wrote one."""
    log = out_dir / "logs" / "sim_node.log"
    if not log.is_file():
        return None
    for line in reversed(log.read_text(errors="replace").splitlines()):
        if "camera:" in line and "render" in line:
            parts = line.split("render ")[1].split()
            return float(parts[0]), float(parts[4])
    return None
