"""How fast one local publisher floods a federated topic, and what the flood does to a reader.

1. Top rate: one rclpy publisher, in the process a flooder runs in, publishes the hostile
   catalogue of ``tests/hostile.py`` for one federated topic as fast as it can (each message
   made, resolved and converted as ``tests/test_graph_hostile.py``'s flooder does), to one
   matched reader; messages/s per topic.
2. Survival: in the same process a second node (the genuine one: the topic's writer QoS, but
   KEEP_ALL, so its own history never drops one) publishes a marked message every 0.1 s. A
   reader in another process, on an EventsExecutor as the agent and the aggregator use, decodes
   every message as a node does (``wire.decode`` with the topic's kind) and records which
   genuine messages it got and how late. Reader QoS: the swarm's (``FEDERATED_READER_QOS``,
   KEEP_LAST 16) and KEEP_ALL.
3. Control: the reader also subscribes a 10 Hz topic in the same executor, as an agent does its
   scan; how late those callbacks run shows what the flood costs the control loop. The swarm's
   reader runs on an EventsExecutor (as the nodes) and on a SingleThreadedExecutor.
4. KEEP_ALL's bound: a reader that does not take for 4 s while one writer publishes; what it
   holds then is Fast DDS's resource limit (the history refuses samples beyond it).
5. The graph: ``tests/test_graph_hostile.py``'s run (2 robots, 2 episodes of 40 steps, a round
   after each; its flooder, ``tests/flooder.py``) under floods of ``--graph-rates`` messages/s
   over the five topics, the last one as fast as the flooder goes: does the run still close
   every round with both robots, merge every download and equal the clean in-process run?

    python benchmarks/bench_flood.py [--seconds 10] [--graph-rates 200 1000 inf]

Localhost only, on a free ROS domain. Prints a summary and writes
benchmarks/results/flood.json.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import multiprocessing as mp
import os
import platform
import re
import signal
import struct
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
for package in ("fl_swarm_msgs_py", "fl_swarm_agent"):
    sys.path.insert(0, str(ROOT / package))  # the source tree, with or without a build
sys.path.insert(0, str(ROOT / "tests"))  # hostile, swarm_runs: test helpers

from fl_swarm_msgs_py.isolation import isolate_ros_environment  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
GENUINE = b"GENUINE!"
"""Marks a genuine message: the marker, then its send time (f64, unix seconds)."""
GENUINE_PERIOD_S = 0.1
CONTROL_TOPIC = "/fl_swarm_bench/control"
CONTROL_PERIOD_S = 0.1
GRAPH_TIMEOUT_S = 180.0
"""A flooded graph run not over by then did not survive (a clean one takes ~20 s)."""
DRAINED_AFTER_S = 3.0
MAX_DRAIN_S = 60.0
SPAWN = mp.get_context("spawn")
"""Readers start fresh: a fork of a process that has run DDS threads can hang in rclpy.init."""
KEEP_ALL = "keep_all"
SWARM = "swarm"
EVENTS = "EventsExecutor"
SINGLE_THREADED = "SingleThreadedExecutor"
READER_NAMES = {SWARM: "KEEP_LAST 16 (FEDERATED_READER_QOS)", KEEP_ALL: "KEEP_ALL"}


def reader_qos(topic: str, history: str) -> Any:
    from rclpy.qos import HistoryPolicy, QoSProfile

    from fl_swarm_msgs_py.qos import FEDERATED_READER_QOS

    swarm = FEDERATED_READER_QOS[topic]
    if history == SWARM:
        return swarm
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL,
        reliability=swarm.reliability,
        durability=swarm.durability,
    )


def reader(topic: str, history: str, executor_kind: str, stop: Any, out: Any) -> None:
    """The reading node: decodes every message as a node does; reports what arrived."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import UInt8MultiArray

    from fl_swarm_msgs_py import wire
    from fl_swarm_msgs_py.qos import SENSOR_QOS

    rclpy.init()
    node = rclpy.create_node("flood_reader")
    taken = [0]
    last_message = [time.monotonic()]
    genuine: list[float] = []
    control: list[float] = []

    def on_message(msg: UInt8MultiArray) -> None:
        taken[0] += 1
        last_message[0] = time.monotonic()
        payload = bytes(msg.data)
        if payload.startswith(GENUINE):
            (sent,) = struct.unpack_from("<d", payload, len(GENUINE))
            genuine.append(time.time() - sent)
            return
        with contextlib.suppress(wire.WireFormatError):  # counted by a node; here, only paid
            wire.decode(payload, expected_kind=wire.KIND_BY_TOPIC[topic])

    def on_control(msg: UInt8MultiArray) -> None:
        (sent,) = struct.unpack_from("<d", bytes(msg.data))
        control.append(time.time() - sent)

    node.create_subscription(UInt8MultiArray, topic, on_message, reader_qos(topic, history))
    node.create_subscription(UInt8MultiArray, CONTROL_TOPIC, on_control, SENSOR_QOS)
    executor = EventsExecutor() if executor_kind == EVENTS else SingleThreadedExecutor()
    executor.add_node(node)
    out.put("ready")
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.1)
    # Then what is still queued (or being repaired), until nothing came for DRAINED_AFTER_S.
    give_up = time.monotonic() + MAX_DRAIN_S
    while time.monotonic() - last_message[0] < DRAINED_AFTER_S and time.monotonic() < give_up:
        executor.spin_once(timeout_sec=0.1)
    out.put({"taken": taken[0], "genuine_latency_s": genuine, "control_latency_s": control})
    rclpy.shutdown()


def quantiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p95": None, "max": None}
    ordered = sorted(values)
    pick = lambda q: round(ordered[min(len(ordered) - 1, int(q * len(ordered)))], 4)  # noqa: E731
    return {"p50": pick(0.5), "p95": pick(0.95), "max": round(ordered[-1], 4)}


def flood(
    topic: str, history: str | None, seconds: float, executor_kind: str = EVENTS
) -> dict[str, Any]:
    """Flood ``topic`` for ``seconds`` (with a genuine writer and a reader if ``history``)."""
    import numpy as np
    import rclpy
    from hostile import hostile_payloads, resolve
    from rclpy.qos import HistoryPolicy, QoSProfile
    from std_msgs.msg import UInt8MultiArray
    from swarm_runs import TINY

    from fl_swarm_agent.config import AgentConfig, apply_overrides
    from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS, SENSOR_QOS
    from fl_swarm_msgs_py.ros_bridge import to_ros

    out: Any = SPAWN.Queue()
    stop = SPAWN.Event()
    child = SPAWN.Process(
        target=reader, args=(topic, history or SWARM, executor_kind, stop, out), daemon=True
    )
    child.start()
    assert out.get(timeout=60) == "ready"
    context = rclpy.Context()
    rclpy.init(context=context)
    flooder = rclpy.create_node("flooder", context=context)
    genuine_node = rclpy.create_node("genuine", context=context)
    writer = FEDERATED_TOPIC_QOS[topic]
    hostile_pub = flooder.create_publisher(UInt8MultiArray, topic, writer)
    genuine_pub = genuine_node.create_publisher(
        UInt8MultiArray,
        topic,
        QoSProfile(
            history=HistoryPolicy.KEEP_ALL,
            reliability=writer.reliability,
            durability=writer.durability,
        ),
    )
    control_pub = genuine_node.create_publisher(UInt8MultiArray, CONTROL_TOPIC, SENSOR_QOS)
    deadline = time.monotonic() + 30
    while min(p.get_subscription_count() for p in (hostile_pub, genuine_pub, control_pub)) < 1:
        assert time.monotonic() < deadline, "the reader did not match"
        time.sleep(0.05)
    time.sleep(0.5)
    config = apply_overrides(AgentConfig(), [*TINY, "training.num_robots=2"])
    catalogue = [
        entry
        for entry in hostile_payloads(config, np.random.default_rng(7), lambda: 1)
        if entry[0] == topic
    ]
    sent = genuine_sent = 0
    started = time.monotonic()
    next_control = next_genuine = started + CONTROL_PERIOD_S / 2
    while (now := time.monotonic()) - started < seconds:
        if history is not None:
            if now >= next_genuine:
                genuine_pub.publish(to_ros(GENUINE + struct.pack("<d", time.time())))
                genuine_sent += 1
                next_genuine += GENUINE_PERIOD_S
            if now >= next_control:
                control_pub.publish(to_ros(struct.pack("<d", time.time())))
                next_control += CONTROL_PERIOD_S
        _, _, payload = catalogue[sent % len(catalogue)]
        hostile_pub.publish(to_ros(resolve(payload)))
        sent += 1
    elapsed = time.monotonic() - started
    stop.set()
    report = out.get(timeout=MAX_DRAIN_S + 60)
    child.join(timeout=10)
    context.try_shutdown()
    result: dict[str, Any] = {
        "topic": topic,
        "hostile_sent": sent,
        "hostile_per_s": round(sent / elapsed),
        "reader_took": report["taken"],
    }
    if history is not None:
        result |= {
            "reader_history": READER_NAMES[history],
            "reader_executor": executor_kind,
            "genuine_sent": genuine_sent,
            "genuine_received": len(report["genuine_latency_s"]),
            "genuine_latency_s": quantiles(report["genuine_latency_s"]),
            "control_expected": int(elapsed / CONTROL_PERIOD_S),
            "control_received": len(report["control_latency_s"]),
            "control_latency_s": quantiles(report["control_latency_s"]),
        }
    return result


def blocked_reader(hold_s: float, out: Any) -> None:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from std_msgs.msg import UInt8MultiArray

    rclpy.init()
    node = rclpy.create_node("blocked_reader")
    taken = [0]

    def on_message(msg: UInt8MultiArray) -> None:
        if taken[0] == 0:
            time.sleep(hold_s)
        taken[0] += 1

    topic = "/fl_swarm/model_upload"
    node.create_subscription(UInt8MultiArray, topic, on_message, reader_qos(topic, KEEP_ALL))
    executor = EventsExecutor()
    executor.add_node(node)
    out.put("ready")
    until = time.monotonic() + hold_s + 10
    while time.monotonic() < until:
        executor.spin_once(timeout_sec=0.1)
    out.put(taken[0])
    rclpy.shutdown()


def keep_all_bound(hold_s: float = 4.0) -> dict[str, int]:
    """What a KEEP_ALL reader holds after ``hold_s`` without taking, one writer (16 deep)."""
    import rclpy
    from std_msgs.msg import UInt8MultiArray

    from fl_swarm_msgs_py.qos import FEDERATED_TOPIC_QOS
    from fl_swarm_msgs_py.ros_bridge import to_ros

    out: Any = SPAWN.Queue()
    child = SPAWN.Process(target=blocked_reader, args=(hold_s, out), daemon=True)
    child.start()
    assert out.get(timeout=60) == "ready"
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("writer", context=context)
    topic = "/fl_swarm/model_upload"
    pub = node.create_publisher(UInt8MultiArray, topic, FEDERATED_TOPIC_QOS[topic])
    while pub.get_subscription_count() < 1:
        time.sleep(0.05)
    time.sleep(0.5)
    message = to_ros(b"j" * 1000)
    sent = 0
    started = time.monotonic()
    while time.monotonic() - started < hold_s - 1.0:
        pub.publish(message)
        sent += 1
    taken = out.get(timeout=hold_s + 60)
    child.join(timeout=10)
    context.try_shutdown()
    return {"published_while_blocked": sent, "reader_took": taken}


def node_pids() -> list[int]:
    """This process's children: the nodes ``train_graph`` started (to stop a run that hangs)."""
    me = str(os.getpid())
    pids = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if fields[1] == me:
            pids.append(int(stat.parent.name))
    return pids


def train_flooded(run: Any, gate: Path, domain_id: int, failure: list[BaseException]) -> None:
    """``train_graph`` with the sim node held until ``gate`` exists; an error lands in
    ``failure``."""
    from flooder import held_until

    from fl_swarm_bringup import training

    try:
        training.train_graph(run, resume=False, domain_id=domain_id, place=held_until(gate))
    except BaseException as error:
        failure.append(error)


def graph_survival(rates: list[float], work: Path, domain_id: int) -> list[dict[str, Any]]:
    """``tests/test_graph_hostile.py``'s run (2 robots, 2 episodes of 40 steps, a round after
    each) under a flood of each rate: does it still equal the clean in-process run?"""
    import threading

    import numpy as np
    import rclpy
    from flooder import MATCH_TIMEOUT_S, Flooder
    from swarm_runs import final_weights, run_config, training_over

    from fl_swarm_bringup import training
    from fl_swarm_bringup.reports import load_episodes

    clean = run_config(work, "clean", 2, 2, 40)
    training.train_in_process(clean)
    clean_rewards = [(e.robot_id, e.episode, e.reward) for e in load_episodes(clean.run_dir)]
    rows = []
    for rate in rates:
        name = f"flooded_{int(rate)}" if math.isfinite(rate) else "flooded_top"
        flooded = run_config(work, name, 2, 2, 40)
        context = rclpy.Context()
        rclpy.init(context=context, domain_id=domain_id)
        flooder = Flooder(context, flooded.learning, np.random.default_rng(7))
        gate = work / f"{name}.gate"
        failure: list[BaseException] = []

        thread = threading.Thread(target=train_flooded, args=(flooded, gate, domain_id, failure))
        thread.start()
        started = time.monotonic()
        try:
            flooder.flood_until(
                lambda: training_over(flooded) or not thread.is_alive(),  # noqa: B023
                rate,
                GRAPH_TIMEOUT_S + MATCH_TIMEOUT_S,
                on_matched=gate.touch,
            )
            finished = True
        except AssertionError:
            finished = False
        finally:
            gate.touch()
            sent = flooder.sent.total()
            flood_s = time.monotonic() - started
            if not finished:
                for pid in node_pids():
                    with contextlib.suppress(ProcessLookupError):
                        os.kill(pid, signal.SIGINT)
            thread.join(timeout=60)
            flooder.close()
            context.try_shutdown()
        logs = flooded.run_dir / "logs"
        aggregator_log = (logs / "aggregator_node.log").read_text()
        sim_log = (logs / "sim_node.log").read_text()
        merged = [
            re.findall(
                r"merged GlobalModel of round (\d+)", (logs / f"agent_node_{r}.log").read_text()
            )
            for r in range(2)
        ]
        rewards = [(e.robot_id, e.episode, e.reward) for e in load_episodes(flooded.run_dir)]
        weights_equal = finished and all(
            all(np.array_equal(a[k], b[k]) for k in a)
            for a, b in (
                (
                    final_weights(flooded.run_dir, flooded.learning, robot),
                    final_weights(clean.run_dir, clean.learning, robot),
                )
                for robot in range(2)
            )
        )
        row = {
            "rate_asked_per_s": rate if math.isfinite(rate) else "top",
            "hostile_sent": sent,
            "hostile_per_s": round(sent / flood_s),
            "run_finished_within_s": GRAPH_TIMEOUT_S if finished else None,
            "run_s": round(flood_s, 1),
            "rounds_closed_by_quorum_with_both": sum(
                f"round {r} closed by quorum with [0, 1]" in aggregator_log for r in (1, 2)
            ),
            "rounds_merged_per_robot": [len(m) for m in merged],
            "sim_steps_without_an_answer": len(re.findall(r"no answer within", sim_log)),
            # Redelivery (fl_swarm_msgs_py.redelivery): what junk pushed out came again.
            "uploads_sent_again": sum(
                int(n)
                for r in range(2)
                for n in re.findall(
                    r"uploads sent again: (\d+)", (logs / f"agent_node_{r}.log").read_text()
                )
            ),
            "downloads_published_again": sum(
                int(n) for n in re.findall(r"stopped: .*'download': (\d+)", aggregator_log)
            ),
            "rewards_equal_clean": rewards == clean_rewards,
            "weights_equal_clean": bool(weights_equal),
            "error": repr(failure[0]) if failure else None,
        }
        row["survived"] = bool(
            finished
            and row["rounds_closed_by_quorum_with_both"] == 2
            and row["rounds_merged_per_robot"] == [2, 2]
            and row["rewards_equal_clean"]
            and row["weights_equal_clean"]
        )
        print(f"graph run under {row['rate_asked_per_s']}/s: {row}")
        rows.append(row)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0, help="length of each flood")
    parser.add_argument(
        "--graph-rates",
        type=float,
        nargs="*",
        default=[200.0, 1000.0, math.inf],
        help="hostile messages/s over all five topics for the graph runs (inf: the top rate)",
    )
    args = parser.parse_args()
    claim = isolate_ros_environment()
    from hostile import FEDERATED_TOPICS

    load_before = os.getloadavg()
    top_rate = [flood(topic, None, args.seconds) for topic in FEDERATED_TOPICS]
    for row in top_rate:
        print(f"{row['topic']}: {row['hostile_per_s']} hostile messages/s")
    survival = []
    for topic in ("/fl_swarm/global_model", "/fl_swarm/model_upload"):
        for history, executor_kind in (
            (SWARM, EVENTS),
            (KEEP_ALL, EVENTS),
            (SWARM, SINGLE_THREADED),
        ):
            row = flood(topic, history, args.seconds, executor_kind)
            survival.append(row)
            print(
                f"{topic} {row['reader_history']} {executor_kind}: {row['hostile_per_s']}/s, "
                f"reader took "
                f"{row['reader_took']}; genuine {row['genuine_received']}/{row['genuine_sent']} "
                f"late {row['genuine_latency_s']}; control {row['control_received']}/"
                f"{row['control_expected']} late {row['control_latency_s']}"
            )
    bound = keep_all_bound()
    print(f"KEEP_ALL reader blocked: {bound}")
    with tempfile.TemporaryDirectory(prefix="bench_flood_") as work:
        graph = graph_survival(args.graph_rates, Path(work), claim.domain_id)
    results = {
        "command": "python benchmarks/bench_flood.py " + " ".join(sys.argv[1:]),
        "machine": {"cpus": os.cpu_count(), "python": platform.python_version()},
        "ros_domain_id": claim.domain_id,
        "rmw": os.environ.get("RMW_IMPLEMENTATION"),
        "load_average_before_after": [list(load_before), list(os.getloadavg())],
        "seconds_per_flood": args.seconds,
        "genuine_period_s": GENUINE_PERIOD_S,
        "control_period_s": CONTROL_PERIOD_S,
        "top_rate": top_rate,
        "survival": survival,
        "keep_all_bound": bound,
        "graph_run_timeout_s": GRAPH_TIMEOUT_S,
        "graph": graph,
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "flood.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {RESULTS / 'flood.json'}")


if __name__ == "__main__":
    main()
