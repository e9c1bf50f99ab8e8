"""The experiment's data files (``recipes.yaml``, ``paper.yaml``), read and checked.

They ship inside this package (``setup.py``'s ``package_data``) and are read through
:mod:`importlib.resources`, so the source tree and an installed tree read the same files. Each
mapping of a file is read through an :class:`Entry`, which refuses an unknown key, a missing
field or a value of the wrong type with an :class:`ExperimentError` naming the file and the
entry (``recipes.yaml: recipes.improved: missing field(s) overrides``).
"""

from __future__ import annotations

from collections.abc import Collection, Mapping
from importlib import resources

import yaml


class ExperimentError(RuntimeError):
    """The experiment cannot be planned, run or reported; the message says why."""


def load_data(name: str) -> object:
    """The parsed YAML of the data file ``name`` beside this module."""
    text = resources.files("fl_swarm_bringup.experiment").joinpath(name).read_text(encoding="utf-8")
    try:
        return yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise ExperimentError(f"{name}: not valid YAML: {error}") from error


def _kind(value: object) -> str:
    return f"{type(value).__name__} {value!r}"


def mapping(data: object, where: str) -> Mapping[str, object]:
    """``data`` as a mapping with string keys (a file's top level, or a name → entry table)."""
    if not isinstance(data, Mapping):
        raise ExperimentError(f"{where}: expected a mapping, got {_kind(data)}")
    for key in data:
        if not isinstance(key, str):
            raise ExperimentError(f"{where}: keys must be names, got {_kind(key)}")
    return data


def sequence(data: object, where: str) -> list[object]:
    if not isinstance(data, list):
        raise ExperimentError(f"{where}: expected a list, got {_kind(data)}")
    return data


class Entry:
    """One mapping of a data file: its keys checked against the known fields, then read one
    typed field at a time."""

    def __init__(
        self,
        data: object,
        where: str,
        *,
        required: Collection[str],
        optional: Collection[str] = (),
    ) -> None:
        self.where = where
        self._data = mapping(data, where)
        known = [*required, *optional]
        unknown = sorted(key for key in self._data if key not in known)
        if unknown:
            raise ExperimentError(
                f"{where}: unknown key(s) {', '.join(unknown)}; known: {', '.join(known)}"
            )
        missing = [key for key in required if key not in self._data]
        if missing:
            raise ExperimentError(f"{where}: missing field(s) {', '.join(missing)}")

    def has(self, key: str) -> bool:
        return key in self._data

    def raw(self, key: str) -> object:
        return self._data.get(key)

    def text(self, key: str, default: str = "") -> str:
        value = self._data.get(key, default)
        if not isinstance(value, str):
            raise ExperimentError(f"{self.where}.{key}: expected a string, got {_kind(value)}")
        return value

    def optional_text(self, key: str) -> str | None:
        return self.text(key) if self._data.get(key) is not None else None

    def integer(self, key: str, default: int | None = None) -> int:
        value = self._data.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            raise ExperimentError(f"{self.where}.{key}: expected an integer, got {_kind(value)}")
        return value

    def optional_number(self, key: str) -> float | None:
        """A float, or None for null (the paper gives no number)."""
        value = self._data.get(key)
        if value is None:
            return None
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ExperimentError(
                f"{self.where}.{key}: expected a number or null, got {_kind(value)}"
            )
        return float(value)

    def texts(self, key: str) -> tuple[str, ...]:
        """A list of strings (empty when the key is absent)."""
        values = sequence(self._data.get(key, []), f"{self.where}.{key}")
        for index, value in enumerate(values):
            if not isinstance(value, str):
                raise ExperimentError(
                    f"{self.where}.{key}[{index}]: expected a string, got {_kind(value)}"
                )
        return tuple(str(value) for value in values)
