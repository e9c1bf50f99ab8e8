"""Hostile federated traffic for tests: forged messages and every kind of bad payload.

One catalogue (:func:`hostile_payloads`) of junk, truncated, wrong-kind, mis-shaped, replayed,
unknown-robot and future-round payloads on all five federated topics, used by the node-level
flood test (``test_federated_security.py``) and by the graph-level one
(``test_graph_hostile.py``). Without a swarm key, none of them may be accepted by a node.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np

from fl_swarm_agent.budget import model_tensors
from fl_swarm_agent.config import AgentConfig
from fl_swarm_msgs_py import topics, wire

FEDERATED_TOPICS = (
    topics.MODEL_UPLOAD,
    topics.EXPERIENCE_UPLOAD,
    topics.GLOBAL_MODEL,
    topics.EXPERIENCE_DOWNLOAD,
    topics.ROUND_STATUS,
)
REPLAYED_TOPICS = (topics.MODEL_UPLOAD, topics.GLOBAL_MODEL, topics.ROUND_STATUS)
"""The topics whose genuine traffic :func:`hostile_payloads` replays."""

Payload = bytes | Callable[[], bytes]
"""A payload, or a maker called at send time (for what depends on the moment)."""
Catalogue = list[tuple[str, str, Payload]]


def resolve(payload: Payload) -> bytes:
    return payload() if callable(payload) else payload


def upload(config: AgentConfig, robot_id: int, round_: int, fill: float) -> wire.ModelUpload:
    """A well-formed FLDDPG upload of ``robot_id`` whose every weight is ``fill``."""
    tensors = {n: np.full(a.shape, fill, np.float32) for n, a in model_tensors(config).items()}
    return wire.ModelUpload(
        robot_id=robot_id,
        round=round_,
        strategy="flddpg",
        tensors=tensors,
        num_samples=5,
        metrics={"reward": 0.0},
    )


def global_model(config: AgentConfig, round_: int, fill: float) -> wire.GlobalModel:
    """A well-formed FLDDPG global model whose every weight is ``fill``."""
    tensors = {n: np.full(a.shape, fill, np.float32) for n, a in model_tensors(config).items()}
    return wire.GlobalModel(round=round_, strategy="flddpg", tensors=tensors, contributors=(0, 1))


def hostile_payloads(
    config: AgentConfig,
    rng: np.random.Generator,
    current_round: Callable[[], int],
    genuine: Mapping[str, Payload] | None = None,
    *,
    impersonate: int = 1,
) -> Catalogue:
    """(topic, what, payload) of every kind of bad message, on every federated topic.

    ``current_round()``: the round the aggregator collects now (a mis-shaped upload of robot
    ``impersonate`` is made for it at send time, so only its shapes are wrong). ``genuine``: a
    genuine payload recorded off the wire for some of :data:`REPLAYED_TOPICS` (a maker may
    return the latest one), replayed as it is and truncated; only genuine traffic the nodes have
    seen before may be given. Without ``genuine`` there are no replays, and well-formed
    stand-ins no node accepts (an unknown robot's upload, a far-future global model and status)
    are truncated instead.
    """
    stranger = wire.encode(upload(config, 99, 1, 0.1))
    future_model = wire.encode(global_model(config, 10**6, 0.1))
    stand_ins: dict[str, Payload] = {
        topics.MODEL_UPLOAD: stranger,
        topics.GLOBAL_MODEL: future_model,
        topics.ROUND_STATUS: wire.encode(
            wire.RoundStatus(round=10**6, state="collecting", expected=(0, 1), received=())
        ),
    }
    source = {**stand_ins, **(genuine or {})}  # genuine traffic where recorded
    old_upload, old_model = source[topics.MODEL_UPLOAD], source[topics.GLOBAL_MODEL]
    old_status = source[topics.ROUND_STATUS]
    shapes = {n: (a.shape[0] + 1, *a.shape[1:]) for n, a in model_tensors(config).items()}
    wrong_shape = {n: np.zeros(s, np.float32) for n, s in shapes.items()}
    experience = {
        "obs": np.zeros((4, 26), np.float32),
        "action": np.zeros((4, 2), np.float32),
        "reward": np.zeros(4, np.float32),
        "next_obs": np.zeros((4, 26), np.float32),
        "done": np.zeros(4, bool),
    }

    def wrong_shaped_upload() -> bytes:
        # A known robot, the round being collected: only its shapes are wrong.
        message = wire.ModelUpload(
            robot_id=impersonate,
            round=current_round(),
            strategy="flddpg",
            tensors=wrong_shape,
            num_samples=5,
            metrics={},
        )
        return wire.encode(message)

    def truncated(payload: Payload) -> Payload:
        def make() -> bytes:
            whole = resolve(payload)
            return whole[: int(rng.integers(1, len(whole)))]

        return make if callable(payload) else make()

    out: Catalogue = []
    for topic in FEDERATED_TOPICS:
        valid_here = {
            topics.MODEL_UPLOAD: old_upload,
            topics.EXPERIENCE_UPLOAD: wire.encode(
                wire.ExperienceUpload(robot_id=0, round=1, tensors=experience)
            ),
            topics.GLOBAL_MODEL: old_model,
            topics.EXPERIENCE_DOWNLOAD: wire.encode(
                wire.ExperienceDownload(round=1, tensors=experience)
            ),
            topics.ROUND_STATUS: old_status,
        }[topic]
        out += [
            (topic, "random", rng.bytes(int(rng.integers(1, 3000)))),
            (topic, "random_magic", wire.MAGIC + rng.bytes(int(rng.integers(1, 3000)))),
            (topic, "truncated", truncated(valid_here)),
            (topic, "wrong_kind", old_status if topic != topics.ROUND_STATUS else old_model),
        ]
        if topic == topics.MODEL_UPLOAD:
            out += [
                (topic, "unknown_robot", stranger),
                (topic, "wrong_shapes", wrong_shaped_upload),
            ]
        elif topic == topics.GLOBAL_MODEL:
            out += [
                (topic, "future_round", future_model),
                (
                    topic,
                    "wrong_shapes",
                    wire.encode(
                        wire.GlobalModel(
                            round=2, strategy="flddpg", tensors=wrong_shape, contributors=(0,)
                        )
                    ),
                ),
            ]
        elif topic == topics.EXPERIENCE_UPLOAD or topic == topics.EXPERIENCE_DOWNLOAD:
            out.append((topic, "valid_but_unused", valid_here))
        if genuine is not None and topic in genuine:
            out.append((topic, "replayed_round", genuine[topic]))
    return out
