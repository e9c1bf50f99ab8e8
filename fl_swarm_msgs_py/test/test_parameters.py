"""The parameter table of a node, without ROS: types, defaults, conversion and named errors."""

from __future__ import annotations

from dataclasses import FrozenInstanceError, dataclass

import pytest

from fl_swarm_msgs_py.parameters import (
    NodeParameters,
    ParameterError,
    ParameterType,
    at_least,
    finite_at_least_zero,
    finite_positive,
    length,
    named,
    one_of,
    parameter,
)


class DemoError(ParameterError):
    """What the demo table raises."""


@dataclass(frozen=True)
class Demo(NodeParameters):
    """A table with one parameter of every type and a rule between two of them."""

    error = DemoError

    count: int = parameter(3, "How many.", at_least(1))
    rate_hz: float = parameter(10.0, "How often [Hz].", finite_positive)
    margin_m: float = parameter(0.0, "How far [m] (0 = off).", finite_at_least_zero(" (0 = off)"))
    mode: str = parameter("fast", "'fast' or 'slow'.", one_of(("fast", "slow")))
    enabled: bool = parameter(True, "On or off.")
    names: tuple[str, ...] = parameter((), "Names.")
    size: tuple[float, ...] = parameter((4.0, 3.0), "Extent [m].", length(2, "values [m]"))
    ids: tuple[int, ...] = parameter((1, 2), "IDs.")

    def validate(self) -> None:
        super().validate()
        if self.mode == "slow" and self.rate_hz > 5.0:
            raise DemoError("parameter 'rate_hz' must be <= 5 in mode 'slow'")


def test_the_table_lists_every_field_with_its_type_default_and_description():
    # Execute
    specs = {spec.name: spec for spec in Demo.specs()}

    # Assert
    names = ["count", "rate_hz", "margin_m", "mode", "enabled", "names", "size", "ids"]
    assert list(specs) == names
    assert [spec.type for spec in specs.values()] == [
        ParameterType.INTEGER,
        ParameterType.DOUBLE,
        ParameterType.DOUBLE,
        ParameterType.STRING,
        ParameterType.BOOL,
        ParameterType.STRING_ARRAY,
        ParameterType.DOUBLE_ARRAY,
        ParameterType.INTEGER_ARRAY,
    ]
    assert Demo.defaults() == {
        "count": 3,
        "rate_hz": 10.0,
        "margin_m": 0.0,
        "mode": "fast",
        "enabled": True,
        "names": [],
        "size": [4.0, 3.0],
        "ids": [1, 2],
    }
    assert Demo.descriptions()["margin_m"] == "How far [m] (0 = off)."
    assert specs["rate_hz"].type_hint == "a number with a decimal point, e.g. 10.0"
    assert specs["names"].type_hint == "a list of strings"
    assert specs["ids"].type_hint == "a list of integers, e.g. [1, 2]"


def test_values_are_converted_to_the_fields_types_and_missing_ones_default():
    # Execute: what ROS hands over (lists, an array.array) and what YAML does (10 for 10.0).
    import array

    demo = Demo.from_values({"rate_hz": 4, "names": ["a", "b"], "size": array.array("d", [2, 1])})

    # Assert
    assert demo == Demo(rate_hz=4.0, names=("a", "b"), size=(2.0, 1.0))
    assert isinstance(demo.rate_hz, float) and isinstance(demo.size[0], float)
    with pytest.raises(FrozenInstanceError):
        demo.count = 4  # type: ignore[misc]


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"cont": 3}, "unknown parameter(s): ['cont']"),
        ({"count": 0}, "parameter 'count' must be >= 1, got 0"),
        ({"count": 2.0}, "parameter 'count' must be an integer, e.g. 3, got 2.0"),
        ({"count": True}, "parameter 'count' must be an integer, e.g. 3, got True"),
        ({"enabled": 1}, "parameter 'enabled' must be true or false, got 1"),
        ({"rate_hz": float("nan")}, "parameter 'rate_hz' must be a finite number > 0, got nan"),
        ({"rate_hz": "fast"}, "parameter 'rate_hz' must be a number with a decimal point"),
        ({"margin_m": -1.0}, "parameter 'margin_m' must be a finite number >= 0 (0 = off)"),
        ({"mode": "warp"}, "parameter 'mode' must be one of ('fast', 'slow'), got 'warp'"),
        ({"names": "a"}, "parameter 'names' must be a list of strings, got 'a'"),
        ({"names": ["a", 1]}, "parameter 'names' must be a list of strings"),
        ({"size": [4.0]}, "parameter 'size' needs 2 values [m], got [4.0]"),
        ({"ids": [1.5]}, "parameter 'ids' must be a list of integers"),
        ({"mode": "slow"}, "parameter 'rate_hz' must be <= 5 in mode 'slow'"),
    ],
)
def test_a_bad_value_raises_the_tables_error_naming_the_parameter(values, message):
    with pytest.raises(DemoError) as excinfo:
        Demo.from_values(values)
    assert message in str(excinfo.value)


def test_validate_checks_a_directly_built_config_too():
    Demo().validate()
    with pytest.raises(DemoError, match="parameter 'count' must be >= 1"):
        Demo(count=0).validate()


def test_a_problem_in_colon_form_follows_the_name_directly():
    assert named("layout", ": no layout 'x'") == "parameter 'layout': no layout 'x'"
    assert named("count", "must be >= 1") == "parameter 'count' must be >= 1"


def test_a_field_not_made_with_parameter_or_of_no_ros_type_is_refused():
    # Prepare
    @dataclass(frozen=True)
    class Plain(NodeParameters):
        count: int = 3

    @dataclass(frozen=True)
    class Nested(NodeParameters):
        pairs: tuple[tuple[int, int], ...] = parameter((), "Pairs.")

    # Execute / Assert
    with pytest.raises(TypeError, match=r"Plain\.count is not made with parameter"):
        Plain.specs()
    with pytest.raises(TypeError, match="not a ROS parameter type"):
        Nested.specs()
