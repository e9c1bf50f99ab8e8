"""How federated payloads travel: the ``transport`` parameter of agent_node and aggregator_node.

- ``dds`` (default, simulation): each payload is one reliable DDS sample on the swarm-wide
  topics of :mod:`fl_swarm_msgs_py.topics`.
- ``chunked`` (slow or lossy radio links): each payload goes through
  :mod:`fl_swarm_msgs_py.transfer_ros` as acknowledged chunks and ends delivered or failed, known
  to its sender, within ``transfer_deadline_s``. Uploads travel on ``chunks_topic`` of the
  upload topics to the aggregator's one receiver; downloads on each robot's own
  ``robot_download_topic``. Round status stays on DDS (small, transient-local latest state).

Every node of a swarm must use the same transport: nothing bridges the two.
"""

from __future__ import annotations

from typing import Final

from fl_swarm_msgs_py.parameters import finite_positive, named, one_of

DDS: Final = "dds"
CHUNKED: Final = "chunked"
TRANSPORTS: Final = (DDS, CHUNKED)
is_transport: Final = one_of(TRANSPORTS)
"""The check of a ``transport`` parameter (:mod:`fl_swarm_msgs_py.parameters`)."""
DEFAULT_TRANSFER_DEADLINE_S: Final = 60.0
"""Room for a 2.2 MB float32 model on a ~1 Mbit/s link: with 5 % loss it crossed in 25 s at p95
(``benchmarks/bench_links.py``), an int8 model in 6.4 s."""


def transport_parameter_problem(transport: str, transfer_deadline_s: float) -> str | None:
    """What is wrong with the ``transport`` / ``transfer_deadline_s`` parameters, naming the
    parameter, or None if both are usable (the nodes' parameter tables use the same checks)."""
    if (problem := is_transport(transport)) is not None:
        return named("transport", problem)
    if (problem := finite_positive(transfer_deadline_s)) is not None:
        return named("transfer_deadline_s", problem)
    return None
