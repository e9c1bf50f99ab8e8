"""Payloads through std_msgs/UInt8MultiArray: conversion helpers and a real publish/subscribe."""

from __future__ import annotations

import array

import numpy as np
import pytest
from std_msgs.msg import UInt8MultiArray

from fl_swarm_msgs_py import topics
from fl_swarm_msgs_py.qos import FEDERATED_QOS, FEDERATED_TOPIC_QOS
from fl_swarm_msgs_py.ros_bridge import from_ros, to_ros
from fl_swarm_msgs_py.wire import (
    KIND_BY_TOPIC,
    Encoding,
    Kind,
    ModelUpload,
    decode,
    encode,
    messages_equal,
    tensor_spec,
)

from graph_wait import wait_for_subscribers, wait_until


def paper_size_upload() -> ModelUpload:
    rng = np.random.default_rng(0)
    shapes = {
        "actor.fc1.weight": (512, 26),
        "actor.fc1.bias": (512,),
        "actor.fc2.weight": (512, 512),
        "actor.fc2.bias": (512,),
        "actor.out.weight": (2, 512),
        "actor.out.bias": (2,),
        "critic.fc1.weight": (512, 26),
        "critic.fc1.bias": (512,),
        "critic.fc2.weight": (512, 514),
        "critic.fc2.bias": (512,),
        "critic.out.weight": (1, 512),
        "critic.out.bias": (1,),
    }
    return ModelUpload(
        robot_id=2,
        round=5,
        strategy="fedavg",
        tensors={k: rng.normal(0, 0.05, s).astype(np.float32) for k, s in shapes.items()},
        num_samples=4096,
        metrics={"episodic_return": -3.25},
    )


@pytest.mark.parametrize("kind", [bytes, bytearray, memoryview])
def test_to_ros_and_back_is_the_identity(kind):
    # Prepare
    payload = bytes(range(256)) * 3

    # Execute
    msg = to_ros(kind(payload))

    # Assert
    assert isinstance(msg, UInt8MultiArray)
    assert isinstance(msg.data, array.array) and msg.data.typecode == "B"
    assert from_ros(msg) == payload


def test_from_ros_reads_a_message_built_from_a_list():
    msg = UInt8MultiArray(data=[70, 76, 83, 87])
    assert from_ros(msg) == b"FLSW"


def test_every_federated_topic_has_a_kind_and_a_qos():
    federated = {
        topics.MODEL_UPLOAD,
        topics.GLOBAL_MODEL,
        topics.EXPERIENCE_UPLOAD,
        topics.EXPERIENCE_DOWNLOAD,
        topics.ROUND_STATUS,
    }
    assert set(KIND_BY_TOPIC) == set(FEDERATED_TOPIC_QOS) == federated
    assert set(KIND_BY_TOPIC.values()) == set(Kind)


@pytest.mark.ros
def test_a_model_upload_crosses_between_two_nodes_intact(make_node, rclpy_context):
    from rclpy.executors import SingleThreadedExecutor

    # Prepare
    robot = make_node("robot_2_uploader")
    aggregator = make_node("aggregator_listener")
    received: list[UInt8MultiArray] = []
    aggregator.create_subscription(
        UInt8MultiArray, topics.MODEL_UPLOAD, received.append, FEDERATED_QOS
    )
    publisher = robot.create_publisher(UInt8MultiArray, topics.MODEL_UPLOAD, FEDERATED_QOS)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(aggregator)
    message = paper_size_upload()
    payload = encode(message, Encoding.FLOAT32)
    wait_for_subscribers(publisher)

    # Execute
    publisher.publish(to_ros(payload))
    wait_until(
        lambda: bool(received),
        what="the model upload",
        spin_once=lambda timeout: executor.spin_once(timeout_sec=timeout),
    )
    executor.shutdown()

    # Assert
    assert len(received) == 1
    assert from_ros(received[0]) == payload
    decoded = decode(
        from_ros(received[0]),
        expected_kind=Kind.MODEL_UPLOAD,
        expected_tensors=tensor_spec(message.tensors),
    )
    assert messages_equal(decoded, message)
