"""declare_parameters on a real rclpy node (isolated domain): descriptors, overrides, errors."""

from __future__ import annotations

from dataclasses import dataclass

import pytest
from rclpy.parameter import Parameter

from fl_swarm_msgs_py.parameters import NodeParameters, ParameterError, at_least, parameter
from fl_swarm_msgs_py.parameters_ros import declare_parameters

pytestmark = pytest.mark.ros


class DemoError(ParameterError):
    """What the demo table raises."""


@dataclass(frozen=True)
class Demo(NodeParameters):
    error = DemoError

    count: int = parameter(3, "How many.", at_least(1))
    rate_hz: float = parameter(10.0, "How often [Hz].")
    names: tuple[str, ...] = parameter((), "Names.")
    size: tuple[float, ...] = parameter((4.0, 3.0), "Extent [m].")


def test_every_parameter_is_declared_described_read_only_and_read_once(make_node):
    # Prepare
    node = make_node("demo", parameter_overrides=[Parameter("count", value=5)])

    # Execute
    demo = declare_parameters(node, Demo)

    # Assert: the override and the defaults, typed; an unset string array reads as ().
    assert demo == Demo(count=5)
    descriptors = node.describe_parameters(["count", "rate_hz", "names", "size"])
    assert [d.description for d in descriptors] == [
        "How many.",
        "How often [Hz].",
        "Names.",
        "Extent [m].",
    ]
    assert all(d.read_only for d in descriptors)
    assert node.get_parameter("size").value == [4.0, 3.0]
    assert descriptors[2].type == Parameter.Type.STRING_ARRAY.value  # not a byte array


def test_array_overrides_arrive_as_tuples(make_node):
    node = make_node(
        "demo",
        parameter_overrides=[
            Parameter("names", value=["a", "b"]),
            Parameter("size", value=[2.0, 1.0]),
        ],
    )
    demo = declare_parameters(node, Demo)
    assert (demo.names, demo.size) == (("a", "b"), (2.0, 1.0))


@pytest.mark.parametrize(
    ("override", "message"),
    [
        # ROS refuses the type itself: an integer for a double, as `-p rate_hz:=10` gives.
        (Parameter("rate_hz", value=10), "parameter 'rate_hz' must be a number with a decimal"),
        (Parameter("names", value="a"), "parameter 'names' must be a list of strings"),
        # A value of the right type that a check refuses.
        (Parameter("count", value=0), "parameter 'count' must be >= 1, got 0"),
    ],
)
def test_a_bad_override_raises_the_tables_error_naming_the_parameter(make_node, override, message):
    node = make_node("demo", parameter_overrides=[override])
    with pytest.raises(DemoError) as excinfo:
        declare_parameters(node, Demo)
    assert message in str(excinfo.value)
