# mypy: disable-error-code="no-untyped-call,attr-defined"
"""Declare a :class:`~fl_swarm_msgs_py.parameters.NodeParameters` table on an rclpy node.

:func:`declare_parameters` is the whole ROS side of a node's parameters: every row is declared
with its default and a ``ParameterDescriptor`` carrying its description, read once, and the
values become the typed, validated config. The parameters are read-only: a node reads them at
start-up only, so ``ros2 param set`` is refused instead of changing nothing.
"""

from __future__ import annotations

from typing import Any, TypeVar

from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.node import Node
from rclpy.parameter import Parameter

from fl_swarm_msgs_py.parameters import NodeParameters, named

P = TypeVar("P", bound=NodeParameters)


def declare_parameters(node: Node, params_type: type[P]) -> P:
    """Declare ``params_type``'s parameters on ``node`` and build the config from their values.

    A value of the wrong type (``-p marker_diameter:=1`` for a double) raises
    ``params_type.error`` naming the parameter and the type it needs, as a bad value does.
    """
    values: dict[str, Any] = {}
    for spec in params_type.specs():
        descriptor = ParameterDescriptor(description=spec.description, read_only=True)
        # An empty default would declare a byte array: declare the type; unset, it reads None.
        default = spec.ros_default if spec.default != () else Parameter.Type[spec.type.name]
        try:
            value = node.declare_parameter(spec.name, default, descriptor).value
        except ParameterException as exc:
            problem = f"must be {spec.type_hint} ({exc})"
            raise params_type.error(named(spec.name, problem)) from exc
        values[spec.name] = spec.default if value is None else value
    return params_type.from_values(values)
