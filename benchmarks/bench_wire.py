"""Cost of the wire format: codec time and bytes per encoding, and a real DDS round trip.

Payload: the paper-size actor and critic as torch-style state dicts (actor 26-512-512-2,
critic 26-512-(512+2)-512-1; 555,523 float32 parameters), in one ``ModelUpload``.

1. Codec: ``encode`` + ``decode`` per encoding (median and p95 of repeated runs), the bytes on
   the wire, the cost of ``encoded_size`` and the worst error after decoding.
2. ``std_msgs/UInt8MultiArray`` conversion: the fast paths in ``ros_bridge`` against the
   tempting slow ones (``msg.data = ndarray``, ``msg.data = bytes`` with field checks on).
3. DDS: a second process echoes the message back over two reliable topics (localhost only, a
   free ROS domain claimed first); one-way latency is half of each round trip.

Targets: codec (encode + decode) <= 10 ms, DDS one-way <= 30 ms. The machine has two cores
shared with other work, so numbers measured under load are pessimistic; the load average at
start and end is recorded with the results.

    python benchmarks/bench_wire.py [--repeats 30] [--trips 50]

Prints a table and writes benchmarks/results/wire.json.
"""

from __future__ import annotations

import argparse
import array
import json
import os
import platform
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "fl_swarm_msgs_py"))  # the source tree, with or without a build
sys.path.insert(0, str(ROOT / "tests"))  # graph_wait, a test helper

from fl_swarm_msgs_py import wire  # noqa: E402
from fl_swarm_msgs_py.isolation import isolate_ros_environment  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
PING, PONG = "/fl_swarm_bench/ping", "/fl_swarm_bench/pong"
CODEC_TARGET_MS = 10.0
ONE_WAY_TARGET_MS = 30.0
PAPER_SHAPES = {
    "actor.fc1.weight": (512, 26),
    "actor.fc1.bias": (512,),
    "actor.fc2.weight": (512, 512),
    "actor.fc2.bias": (512,),
    "actor.out.weight": (2, 512),
    "actor.out.bias": (2,),
    "critic.fc1.weight": (512, 26),
    "critic.fc1.bias": (512,),
    "critic.fc2.weight": (512, 512 + 2),
    "critic.fc2.bias": (512,),
    "critic.out.weight": (1, 512),
    "critic.out.bias": (1,),
}


def paper_model() -> wire.ModelUpload:
    rng = np.random.default_rng(0)
    tensors = {
        name: rng.normal(0.0, 1.0 / np.sqrt(shape[-1]), shape).astype(np.float32)
        for name, shape in PAPER_SHAPES.items()
    }
    return wire.ModelUpload(
        robot_id=1,
        round=12,
        strategy="fedavg",
        tensors=tensors,
        num_samples=4096,
        metrics={"episodic_return": 35.2, "success_rate": 0.6, "collisions": 3.0},
    )


def timings_ms(function: Callable[[], object], repeats: int, warmup: int = 2) -> list[float]:
    for _ in range(warmup):
        function()
    times = []
    for _ in range(repeats):
        started = time.perf_counter()
        function()
        times.append((time.perf_counter() - started) * 1e3)
    return times


def stats(times_ms: list[float]) -> dict[str, float]:
    return {
        "median_ms": float(np.median(times_ms)),
        "p95_ms": float(np.percentile(times_ms, 95)),
        "min_ms": float(np.min(times_ms)),
        "n": len(times_ms),
    }


def bench_codec(message: wire.ModelUpload, repeats: int) -> dict[str, object]:
    spec = wire.tensor_spec(message.tensors)
    results: dict[str, object] = {}
    for encoding in wire.Encoding:
        payload = wire.encode(message, encoding)
        decoded = wire.decode(payload, expected_tensors=spec)
        error = max(
            float(np.max(np.abs(decoded.tensors[k] - v))) for k, v in message.tensors.items()
        )
        encode_ms = timings_ms(lambda e=encoding: wire.encode(message, e), repeats)
        decode_ms = timings_ms(lambda p=payload: wire.decode(p, expected_tensors=spec), repeats)
        size_ms = timings_ms(lambda e=encoding: wire.encoded_size(message, e), repeats)
        both = [a + b for a, b in zip(encode_ms, decode_ms, strict=True)]
        results[encoding.value] = {
            "bytes": len(payload),
            "encoded_size_exact": wire.encoded_size(message, encoding) == len(payload),
            "encode": stats(encode_ms),
            "decode": stats(decode_ms),
            "encode_plus_decode": stats(both),
            "encoded_size_us_median": float(np.median(size_ms)) * 1e3,
            "max_abs_error": error,
        }
    return results


def bench_ros_conversion(payload: bytes, repeats: int) -> dict[str, object]:
    from std_msgs.msg import UInt8MultiArray

    from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros

    as_ndarray = np.frombuffer(payload, dtype=np.uint8)
    unchecked, checked = UInt8MultiArray(), UInt8MultiArray(check_fields=True)

    def assign(msg: UInt8MultiArray, value: object) -> Callable[[], None]:
        def run() -> None:
            msg.data = value

        return run

    received = to_ros(payload)
    slow_repeats = 3
    rows = {
        "to_ros (array.array memcpy)": timings_ms(lambda: to_ros(payload), repeats),
        "msg.data = bytes": timings_ms(assign(unchecked, payload), repeats),
        "msg.data = array.array('B', bytes)": timings_ms(
            lambda: setattr(unchecked, "data", array.array("B", payload)), repeats
        ),
        "msg.data = bytes, checks on (ROS_PYTHON_CHECK_FIELDS=1)": timings_ms(
            assign(checked, payload), slow_repeats, warmup=0
        ),
        "msg.data = array.array('B', bytes), checks on": timings_ms(
            lambda: setattr(checked, "data", array.array("B", payload)), repeats
        ),
        "msg.data = ndarray": timings_ms(assign(unchecked, as_ndarray), slow_repeats, warmup=0),
        "from_ros = bytes(msg.data)": timings_ms(lambda: from_ros(received), repeats),
        "msg.data.tobytes()": timings_ms(lambda: received.data.tobytes(), repeats),
        "np.frombuffer(msg.data) (a view, no copy)": timings_ms(
            lambda: np.frombuffer(received.data, dtype=np.uint8), repeats
        ),
    }
    return {name: stats(times) for name, times in rows.items()}


def echo_main() -> None:
    """Child process: republish every message from PING on PONG, unchanged."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from std_msgs.msg import UInt8MultiArray

    from fl_swarm_msgs_py.qos import FEDERATED_QOS

    rclpy.init()
    node = rclpy.create_node("wire_bench_echo")
    pong = node.create_publisher(UInt8MultiArray, PONG, FEDERATED_QOS)
    node.create_subscription(UInt8MultiArray, PING, pong.publish, FEDERATED_QOS)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def bench_dds(payloads: dict[str, bytes], trips: int) -> dict[str, object]:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import UInt8MultiArray

    from fl_swarm_msgs_py.qos import FEDERATED_QOS
    from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros

    from graph_wait import wait_for_publishers, wait_for_subscribers

    child = subprocess.Popen([sys.executable, str(Path(__file__).resolve()), "--echo"])
    rclpy.init()
    node = rclpy.create_node("wire_bench")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    inbox: list[tuple[float, UInt8MultiArray]] = []
    pong_sub = node.create_subscription(
        UInt8MultiArray, PONG, lambda msg: inbox.append((time.perf_counter(), msg)), FEDERATED_QOS
    )
    ping = node.create_publisher(UInt8MultiArray, PING, FEDERATED_QOS)

    def round_trip(msg: UInt8MultiArray, timeout_s: float) -> tuple[float, bytes] | None:
        inbox.clear()
        started = time.perf_counter()
        ping.publish(msg)
        deadline = started + timeout_s
        while not inbox and time.perf_counter() < deadline:
            executor.spin_once(timeout_sec=0.005)
        if not inbox:
            return None
        arrived, echoed = inbox[0]
        return (arrived - started) * 1e3, from_ros(echoed)

    try:
        started = time.monotonic()
        wait_for_subscribers(ping)
        wait_for_publishers(pong_sub)
        # Matching is seen per side; a small ping that comes back proves both directions.
        small = to_ros(b"warm-up")
        while round_trip(small, 0.2) is None:
            if time.monotonic() - started > 30.0:
                raise TimeoutError("the echo process never answered")
        discovery_s = time.monotonic() - started
        results: dict[str, object] = {"discovery_and_handshake_s": discovery_s}
        for name, payload in payloads.items():
            msg = to_ros(payload)
            for _ in range(3):  # warm-up: allocations, SHM segments, fragment buffers
                round_trip(msg, 10.0)
            rtts, lost, intact = [], 0, True
            for _ in range(trips):
                outcome = round_trip(msg, 10.0)
                if outcome is None:
                    lost += 1
                    continue
                rtts.append(outcome[0])
                intact = intact and outcome[1] == payload
            one_way = [rtt / 2 for rtt in rtts]
            results[name] = {
                "payload_bytes": len(payload),
                "trips": trips,
                "lost": lost,
                "echo_intact": intact,
                "rtt": stats(rtts),
                "one_way": stats(one_way),
            }
        return results
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
        child.send_signal(signal.SIGINT)
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()


def verdict(value_ms: float, target_ms: float) -> str:
    return "meets" if value_ms <= target_ms else "MISSES"


def print_report(report: dict[str, object]) -> None:
    model = report["model"]
    print(
        f"paper-size model: actor {model['actor_parameters']:,} + critic "
        f"{model['critic_parameters']:,} = {model['parameters']:,} parameters, "
        f"{model['float32_tensor_bytes']:,} B of float32 tensors"
    )
    print(
        f"\n{'encoding':<9} {'bytes':>10} {'encode ms':>10} {'decode ms':>10} "
        f"{'enc+dec ms':>11} {'p95 ms':>7} {'size() µs':>10} {'max |err|':>10}"
    )
    for name, row in report["codec"].items():
        both = row["encode_plus_decode"]
        print(
            f"{name:<9} {row['bytes']:>10,} {row['encode']['median_ms']:>10.2f} "
            f"{row['decode']['median_ms']:>10.2f} {both['median_ms']:>11.2f} "
            f"{both['p95_ms']:>7.2f} {row['encoded_size_us_median']:>10.1f} "
            f"{row['max_abs_error']:>10.2e}  {verdict(both['median_ms'], CODEC_TARGET_MS)} "
            f"{CODEC_TARGET_MS:.0f} ms"
        )
    print(f"\n{'UInt8MultiArray conversion of the float32 payload':<58} {'median ms':>10}")
    for name, row in report["ros_conversion"].items():
        print(f"{name:<58} {row['median_ms']:>10.3f}")
    dds = report["dds"]
    print(
        f"\nDDS echo through a second process (handshake {dds['discovery_and_handshake_s']:.1f} s)"
    )
    print(f"{'payload':<9} {'bytes':>10} {'one-way median':>15} {'p95':>8} {'lost':>5} intact")
    for name, row in dds.items():
        if not isinstance(row, dict):
            continue
        one_way = row["one_way"]
        print(
            f"{name:<9} {row['payload_bytes']:>10,} {one_way['median_ms']:>12.2f} ms "
            f"{one_way['p95_ms']:>6.2f}ms {row['lost']:>5} {row['echo_intact']}  "
            f"{verdict(one_way['median_ms'], ONE_WAY_TARGET_MS)} {ONE_WAY_TARGET_MS:.0f} ms"
        )
    print(
        f"\nload average at start {report['load_average_start']}, end {report['load_average_end']}"
    )


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="codec repetitions")
    parser.add_argument("--trips", type=int, default=50, help="DDS round trips per payload")
    parser.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.echo:
        echo_main()
        return {}

    claim = isolate_ros_environment()
    load_start = os.getloadavg()
    message = paper_model()
    actor = sum(a.size for k, a in message.tensors.items() if k.startswith("actor."))
    critic = sum(a.size for k, a in message.tensors.items() if k.startswith("critic."))
    payloads = {e.value: wire.encode(message, e) for e in wire.Encoding}
    report: dict[str, object] = {
        "model": {
            "shapes": {k: list(v) for k, v in PAPER_SHAPES.items()},
            "actor_parameters": actor,
            "critic_parameters": critic,
            "parameters": actor + critic,
            "float32_tensor_bytes": 4 * (actor + critic),
        },
        "codec": bench_codec(message, args.repeats),
        "ros_conversion": bench_ros_conversion(payloads["float32"], args.repeats),
        "dds": bench_dds(payloads, args.trips),
        "targets_ms": {
            "codec_encode_plus_decode": CODEC_TARGET_MS,
            "dds_one_way": ONE_WAY_TARGET_MS,
        },
        "load_average_start": [round(x, 2) for x in load_start],
        "load_average_end": [round(x, 2) for x in os.getloadavg()],
        "environment": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "cpus": os.cpu_count(),
            "rmw": os.environ.get("RMW_IMPLEMENTATION"),
            "ros_domain_id": os.environ.get("ROS_DOMAIN_ID"),
            "discovery_range": os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"),
        },
        "note": (
            "Two CPU cores shared with other work: timings under load are pessimistic. "
            "DDS one-way = round trip / 2 through an echo process that republishes the "
            "received message unchanged (no decode in the echo)."
        ),
    }
    claim.release()
    print_report(report)
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "wire.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {RESULTS / 'wire.json'}")
    return report


if __name__ == "__main__":
    main()
