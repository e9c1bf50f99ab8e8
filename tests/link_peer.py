# mypy: disable-error-code="no-untyped-call,attr-defined"
"""One end of a model-upload link, run inside a network namespace by tests/netns.py users.

    python tests/link_peer.py recv --scheme dds|chunked
    python tests/link_peer.py send --scheme dds|chunked --count N --encoding float32 [--deadline S]

Both print one JSON object per line on stdout (``ready``, ``sent``, ``recv``, ``result``) with
``time.monotonic()`` stamps, and nothing else: whatever else writes to file descriptor 1 (Fast
DDS's console log, e.g. "RTPS_TRANSPORT_SHM Error ... open_and_lock_file failed", which once
broke the parent's parser in a loaded run) goes to stderr. The monotonic clock is shared by
every namespace of one host, so the parent computes latencies from them. ``dds`` publishes
each encoded ``ModelUpload`` as one ``UInt8MultiArray`` with ``FEDERATED_QOS`` (what the nodes
do today); ``chunked`` sends it through ``fl_swarm_msgs_py.transfer_ros``. The sender starts
the next upload when the previous one is finished (dds: published; chunked: acked or failed),
then spins until SIGINT so DDS can still repair what it sent. Uploads are paper-size
(``budget.model_tensors(AgentConfig())``) with random weights, decoded on arrival with the
expected tensor spec.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import sys
import time
from pathlib import Path
from types import FrameType
from typing import Any

EVENTS = os.fdopen(os.dup(sys.stdout.fileno()), "w", buffering=1)
"""The events channel: the original stdout. File descriptor 1 becomes stderr before rclpy
(and with it Fast DDS) is loaded."""
sys.stdout.flush()
os.dup2(sys.stderr.fileno(), sys.stdout.fileno())

ROOT = Path(__file__).resolve().parents[1]
for _package in ("fl_swarm_msgs_py", "fl_swarm_agent"):
    sys.path.insert(0, str(ROOT / _package))

import numpy as np  # noqa: E402
import rclpy  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from std_msgs.msg import UInt8MultiArray  # noqa: E402

from fl_swarm_agent.budget import model_tensors  # noqa: E402
from fl_swarm_agent.config import AgentConfig  # noqa: E402
from fl_swarm_msgs_py import topics, wire  # noqa: E402
from fl_swarm_msgs_py.qos import FEDERATED_QOS  # noqa: E402
from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros  # noqa: E402


def emit(event: str, **fields: object) -> None:
    print(json.dumps({"event": event, "t": time.monotonic(), **fields}), file=EVENTS, flush=True)


def _interrupt(signum: int, frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def upload(round_: int, encoding: wire.Encoding, rng: np.random.Generator) -> bytes:
    tensors = {
        name: rng.standard_normal(a.shape).astype(np.float32)
        for name, a in model_tensors(AgentConfig()).items()
    }
    message = wire.ModelUpload(
        robot_id=1, round=round_, strategy="fedavg", tensors=tensors, num_samples=1, metrics={}
    )
    return wire.encode(message, encoding)


def receive(node: rclpy.node.Node, scheme: str) -> None:
    spec = wire.tensor_spec(model_tensors(AgentConfig()))

    def on_payload(payload: bytes) -> None:
        if not payload:  # the sender's probe: both directions are matched
            emit("probe")
            return
        try:
            message = wire.decode(
                payload, expected_tensors=spec, expected_kind=wire.Kind.MODEL_UPLOAD
            )
        except wire.WireFormatError as error:
            emit("recv", ok=False, reason=str(error), bytes=len(payload))
            return
        emit("recv", ok=True, round=message.round, bytes=len(payload))

    if scheme == "dds":
        node.create_subscription(
            UInt8MultiArray, topics.MODEL_UPLOAD, lambda m: on_payload(from_ros(m)), FEDERATED_QOS
        )
    else:
        from fl_swarm_msgs_py.transfer_ros import ReliableReceiver

        receiver = ReliableReceiver(node, topics.MODEL_UPLOAD, on_payload)
        receiver.on_expired = lambda tid, got, count: emit(
            "expired", transfer=tid, received=got, count=count
        )
        node._fl_receiver = receiver  # keep it alive
    emit("ready")


def send(node: rclpy.node.Node, executor: SingleThreadedExecutor, args: argparse.Namespace) -> None:
    rng = np.random.default_rng(args.seed)
    encoding = wire.Encoding(args.encoding)
    payloads = [upload(i, encoding, rng) for i in range(args.count)]
    if args.scheme == "dds":
        publisher = node.create_publisher(UInt8MultiArray, topics.MODEL_UPLOAD, FEDERATED_QOS)
        matched = lambda: publisher.get_subscription_count() >= 1  # noqa: E731
    else:
        from fl_swarm_msgs_py.transfer_ros import ReliableSender

        sender = ReliableSender(node, topics.MODEL_UPLOAD)
        matched = sender.matched
    deadline = time.monotonic() + 30.0
    while not matched() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    if args.scheme == "chunked":
        # Best-effort discovery is asymmetric: a probe that comes back acknowledged proves
        # chunks reach the receiver and its acks reach us.
        probe: list[Any] = []
        while matched() and not probe and time.monotonic() < deadline:
            probe.clear()
            sender.send(b"", deadline_s=2.0, on_result=probe.append)
            while not probe:
                executor.spin_once(timeout_sec=0.05)
            if probe[0] is not probe[0].DELIVERED:
                probe.clear()
    emit("ready", matched=matched())
    for round_, payload in enumerate(payloads):
        emit("sent", round=round_, bytes=len(payload))
        if args.scheme == "dds":
            publisher.publish(to_ros(payload))
            emit("result", round=round_, outcome="published")
            time.sleep(args.gap)
            continue
        outcome: list[Any] = []
        sender.send(payload, deadline_s=args.deadline, on_result=outcome.append)
        while not outcome:
            executor.spin_once(timeout_sec=0.05)
        emit("result", round=round_, outcome=outcome[0].value, **sender.last_stats)


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("role", choices=("send", "recv"))
    parser.add_argument("--scheme", choices=("dds", "chunked"), default="dds")
    parser.add_argument("--count", type=int, default=1)
    parser.add_argument("--encoding", default="float32")
    parser.add_argument("--deadline", type=float, default=60.0)
    parser.add_argument("--gap", type=float, default=0.0)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    signal.signal(signal.SIGINT, _interrupt)
    signal.signal(signal.SIGTERM, _interrupt)
    rclpy.init()
    node = rclpy.create_node(f"link_peer_{args.role}")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        if args.role == "recv":
            receive(node, args.scheme)
        else:
            send(node, executor, args)
            emit("done")
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.1)
    except KeyboardInterrupt:
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
