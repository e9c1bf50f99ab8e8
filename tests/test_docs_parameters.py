"""docs/nodes.md's parameter tables name exactly the parameters each node declares.

The agent, aggregator and sim node declare what their typed config helpers list, so those are
read directly; the responder, the wire monitor and the localiser are constructed (no spinning)
and asked what they declared.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from fl_swarm_agent.agent_params import parameter_defaults as agent_parameters
from fl_swarm_aggregator.aggregator_config import parameter_defaults as aggregator_parameters
from fl_swarm_sim.node_config import parameter_defaults as sim_parameters

NODES_DOC = Path(__file__).resolve().parents[1] / "docs" / "nodes.md"


def table_names(heading: str) -> set[str]:
    """Backticked names in the first column of the parameter tables under ``heading``."""
    text = NODES_DOC.read_text()
    start = text.index(heading + "\n")
    end = text.find("\n#", start + len(heading))
    names: set[str] = set()
    for table in re.split(r"\n\s*\n", text[start : end if end > 0 else None]):
        rows = table.strip().splitlines()
        if not rows or not rows[0].startswith("| parameter |"):
            continue  # a topic table or prose
        for line in rows[2:]:
            names.update(re.findall(r"`([a-z_]+)`", line.split("|")[1]))
    return names


def heading(node: str, package: str) -> str:
    return f"## `{node}` (`{package}`)"


def assert_same_names(node: str, declared: set[str], documented: set[str]) -> None:
    missing, stale = sorted(declared - documented), sorted(documented - declared)
    assert not missing, f"docs/nodes.md's {node} table lacks {missing}"
    assert not stale, f"docs/nodes.md's {node} table names parameters it does not declare: {stale}"


@pytest.mark.parametrize(
    ("node", "package", "declared"),
    [
        ("agent_node", "fl_swarm_agent", agent_parameters),
        ("aggregator_node", "fl_swarm_aggregator", aggregator_parameters),
        ("sim_node", "fl_swarm_sim", sim_parameters),
    ],
    ids=["agent_node", "aggregator_node", "sim_node"],
)
def test_a_config_helpers_parameters_are_its_nodes_table(
    node: str, package: str, declared: Callable[[], dict[str, Any]]
) -> None:
    assert_same_names(node, set(declared()), table_names(heading(node, package)))


def _responder(context: object) -> Any:
    from fl_swarm_sim.responder_node import ResponderNode

    return ResponderNode(context=context)


def _wire_monitor(context: object) -> Any:
    from fl_swarm_msgs_py.wire_monitor_node import WireMonitorNode

    return WireMonitorNode(context=context)


def _localiser(context: object) -> Any:
    from whycode_localiser.localiser_node import LocaliserNode

    return LocaliserNode(context=context)


@pytest.mark.parametrize(
    ("node", "package", "construct"),
    [
        ("responder_node", "fl_swarm_sim", _responder),
        ("wire_monitor", "fl_swarm_msgs_py", _wire_monitor),
        ("localiser_node", "whycode_localiser", _localiser),
    ],
    ids=["responder_node", "wire_monitor", "localiser_node"],
)
def test_a_constructed_nodes_parameters_are_its_table(
    node: str, package: str, construct: Callable[[object], Any], rclpy_context: object, make_node
) -> None:
    # Prepare: what every rclpy node declares by itself (use_sim_time, ...) is not the node's.
    built_in = set(make_node("bare_node").get_parameters_by_prefix(""))
    instance = construct(rclpy_context)
    try:
        # Execute
        declared = set(instance.get_parameters_by_prefix("")) - built_in
    finally:
        instance.destroy_node()
    # Assert
    assert declared, f"{node} declared no parameters: the comparison would prove nothing"
    assert_same_names(node, declared, table_names(heading(node, package)))
