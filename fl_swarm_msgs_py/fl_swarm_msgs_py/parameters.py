"""A node's parameters as one typed, frozen dataclass: the table of names, types, defaults,
descriptions and checks the node declares, without ROS.

Every field is made with :func:`parameter`, so the dataclass *is* the parameter table::

    @dataclass(frozen=True)
    class WatchdogParams(NodeParameters):
        period_s: float = parameter(0.05, "How often the watchdog runs [s].", finite_positive)

:meth:`NodeParameters.from_values` builds the config from the values read once at start-up (or
from a YAML mapping): an unknown name, a value of the wrong type or one a check refuses raises
the class's ``error`` with a message naming the parameter. Rules between parameters go in an
override of :meth:`NodeParameters.validate` that calls ``super().validate()`` first.
:func:`fl_swarm_msgs_py.parameters_ros.declare_parameters` declares the table on a node.

Field types are those a ROS parameter can have: ``bool``, ``int``, ``float``, ``str`` and
tuples of ``int``, ``float`` or ``str`` (string/integer/double arrays). A ``float`` parameter
takes an ``int`` value (YAML's ``10`` for ``10.0``); a ``bool`` is never taken for a number.
"""

from __future__ import annotations

import enum
import math
import typing
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, fields
from typing import Any, ClassVar, Self, TypeVar

T = TypeVar("T")

Check = Callable[[Any], str | None]
"""The problem with a value, phrased to follow ``parameter 'name'`` (``"must be >= 0, got -1"``,
or ``": no such file"`` for the colon form), or None when the value is fine."""

_METADATA_KEY = "fl_swarm_parameter"
_SPECS: dict[type, tuple[ParameterSpec, ...]] = {}


class ParameterError(ValueError):
    """A node parameter has a value the node cannot run with; the message names it."""


def named(name: str, problem: str) -> str:
    """The error message for ``problem`` (a :data:`Check`'s answer) of parameter ``name``."""
    return f"parameter '{name}'" + (problem if problem.startswith(":") else f" {problem}")


class ParameterType(enum.Enum):
    """The ROS parameter type of a field (names as in ``rclpy.parameter.Parameter.Type``)."""

    BOOL = (bool, "true or false")
    INTEGER = (int, "an integer")
    DOUBLE = (float, "a number with a decimal point")
    STRING = (str, "a string")
    INTEGER_ARRAY = (int, "a list of integers")
    DOUBLE_ARRAY = (float, "a list of numbers with decimal points")
    STRING_ARRAY = (str, "a list of strings")

    def __init__(self, item: type, text: str) -> None:
        self.item = item
        self.text = text

    @property
    def is_array(self) -> bool:
        return self.name.endswith("_ARRAY")

    @classmethod
    def of(cls, annotation: object) -> ParameterType:
        """The type of a field annotated ``annotation`` (e.g. ``float``, ``tuple[str, ...]``)."""
        scalars = {bool: cls.BOOL, int: cls.INTEGER, float: cls.DOUBLE, str: cls.STRING}
        arrays = {int: cls.INTEGER_ARRAY, float: cls.DOUBLE_ARRAY, str: cls.STRING_ARRAY}
        if annotation in scalars:
            return scalars[annotation]  # type: ignore[index]
        args = typing.get_args(annotation)
        homogeneous = typing.get_origin(annotation) is tuple and args[1:] == (Ellipsis,)
        if homogeneous and args[0] in arrays:
            return arrays[args[0]]
        raise TypeError(f"{annotation!r} is not a ROS parameter type")


def _item(kind: ParameterType, value: object) -> object:
    """``value`` as an item of ``kind`` (an int for a float widened), or raise TypeError."""
    if isinstance(value, bool) != (kind.item is bool):
        raise TypeError
    if kind.item is float and isinstance(value, int):
        return float(value)
    if not isinstance(value, kind.item):
        raise TypeError
    return value


@dataclass(frozen=True)
class ParameterSpec:
    """One row of a parameter table: what a node declares and how a value is checked."""

    name: str
    type: ParameterType
    default: Any
    description: str
    checks: tuple[Check, ...] = ()

    @property
    def ros_default(self) -> Any:
        """The default as a ROS parameter value (a list for an array)."""
        return list(self.default) if self.type.is_array else self.default

    @property
    def type_hint(self) -> str:
        """What a value must look like, e.g. ``a number with a decimal point, e.g. 0.5``."""
        if self.type is ParameterType.BOOL or (self.type.is_array and not self.default):
            return self.type.text
        return f"{self.type.text}, e.g. {self.ros_default!r}"

    def convert(self, value: object) -> object:
        """``value`` as this parameter's field value (arrays as tuples); TypeError if it is not
        of the parameter's type."""
        if not self.type.is_array:
            return _item(self.type, value)
        if isinstance(value, str | bytes) or not isinstance(value, Sequence):
            raise TypeError
        return tuple(_item(self.type, item) for item in value)

    def problem(self, value: object) -> str | None:
        """The first check's complaint about ``value`` as a full message, or None."""
        for check in self.checks:
            complaint = check(value)
            if complaint is not None:
                return named(self.name, complaint)
        return None


def parameter(default: T, description: str, *checks: Check) -> T:
    """A field of a :class:`NodeParameters` dataclass: its default (a tuple for an array), its
    description (what ``ros2 param describe`` shows) and the checks a value must pass."""
    info = (description, checks)
    return field(default=default, metadata={_METADATA_KEY: info})  # type: ignore[no-any-return]


def parameter_specs(params_type: type) -> tuple[ParameterSpec, ...]:
    """The table of a :class:`NodeParameters` dataclass, in field order."""
    if params_type in _SPECS:
        return _SPECS[params_type]
    hints = typing.get_type_hints(params_type)
    specs = []
    for f in fields(params_type):
        if _METADATA_KEY not in f.metadata:
            raise TypeError(f"{params_type.__name__}.{f.name} is not made with parameter()")
        description, checks = f.metadata[_METADATA_KEY]
        kind = ParameterType.of(hints[f.name])
        specs.append(ParameterSpec(f.name, kind, f.default, description, checks))
    _SPECS[params_type] = tuple(specs)
    return _SPECS[params_type]


class NodeParameters:
    """Base of a node's parameter dataclass (``@dataclass(frozen=True)``, fields made with
    :func:`parameter`); ``error`` is the exception its problems raise."""

    error: ClassVar[type[ParameterError]] = ParameterError

    @classmethod
    def specs(cls) -> tuple[ParameterSpec, ...]:
        return parameter_specs(cls)

    @classmethod
    def defaults(cls) -> dict[str, Any]:
        """Every parameter's default as a ROS value (arrays as lists), in declaration order."""
        return {spec.name: spec.ros_default for spec in cls.specs()}

    @classmethod
    def descriptions(cls) -> dict[str, str]:
        """Every parameter's description, in declaration order."""
        return {spec.name: spec.description for spec in cls.specs()}

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> Self:
        """Build and validate from parameter values (missing ones take their default)."""
        specs = {spec.name: spec for spec in cls.specs()}
        if unknown := sorted(set(values) - set(specs)):
            raise cls.error(f"unknown parameter(s): {unknown}")
        converted = {}
        for name, value in values.items():
            try:
                converted[name] = specs[name].convert(value)
            except TypeError:
                problem = f"must be {specs[name].type_hint}, got {value!r}"
                raise cls.error(named(name, problem)) from None
        params = cls(**converted)
        params.validate()
        return params

    def validate(self) -> None:
        """Raise ``error`` naming the first parameter whose value a check refuses."""
        for spec in self.specs():
            problem = spec.problem(getattr(self, spec.name))
            if problem is not None:
                raise self.error(problem)


# ------------------------------------------------------------------ checks


def finite_positive(value: float) -> str | None:
    """A finite number > 0 (periods, rates, speeds)."""
    ok = math.isfinite(value) and value > 0.0
    return None if ok else f"must be a finite number > 0, got {value}"


def finite_at_least_zero(meaning: str = "") -> Check:
    """A finite number >= 0; ``meaning`` says what 0 means, e.g. ``" (0 = off)"``."""

    def check(value: float) -> str | None:
        ok = math.isfinite(value) and value >= 0.0
        return None if ok else f"must be a finite number >= 0{meaning}, got {value}"

    return check


def at_least(minimum: int, meaning: str = "") -> Check:
    """An integer >= ``minimum``; ``meaning`` says what the bound means, e.g. ``" (0 = none)"``."""

    def check(value: int) -> str | None:
        return None if value >= minimum else f"must be >= {minimum}{meaning}, got {value}"

    return check


def one_of(choices: Sequence[str]) -> Check:
    """One of ``choices``."""
    allowed = tuple(choices)

    def check(value: str) -> str | None:
        return None if value in allowed else f"must be one of {allowed}, got {value!r}"

    return check


def length(count: int, what: str) -> Check:
    """An array of exactly ``count`` items, described as ``what`` (e.g. ``"values [m]"``)."""

    def check(value: Sequence[object]) -> str | None:
        ok = len(value) == count
        return None if ok else f"needs {count} {what}, got {list(value)}"

    return check
