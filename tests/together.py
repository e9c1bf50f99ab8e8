"""Slow scenarios that a test module starts together, so that their waits overlap.

A test names the scenario it checks with :func:`checks`; the module's fixture starts the
scenarios of the tests selected in this session (:func:`selected`) at once, and each test then
waits for its own and asserts on what it left. Worth it only where a scenario spends its time
on something other than the CPU (air time, a round timeout, a free-running clock): CPU-bound
runs side by side on two busy cores took as long as one after the other.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import Any, Generic, TypeVar

import pytest

Test = TypeVar("Test", bound=Callable[..., Any])
Result = TypeVar("Result")

SCENARIO_ATTRIBUTE = "together_scenario"


def checks(name: str) -> Callable[[Test], Test]:
    """Mark a test as checking the scenario ``name`` of its module's fixture."""

    def mark(test: Test) -> Test:
        setattr(test, SCENARIO_ATTRIBUTE, name)
        return test

    return mark


def selected(request: pytest.FixtureRequest) -> list[str]:
    """The scenarios that this session's tests in ``request``'s module check, in test order,
    each once (so running one test starts only its own scenario)."""
    names = [
        getattr(item.function, SCENARIO_ATTRIBUTE)
        for item in request.session.items
        if isinstance(item, pytest.Function)
        and item.path == request.path
        and hasattr(item.function, SCENARIO_ATTRIBUTE)
    ]
    return list(dict.fromkeys(names))


class InThread(Generic[Result]):
    """``target(*args, **kwargs)`` in a daemon thread, started at once; :meth:`result` waits
    for it."""

    def __init__(self, target: Callable[..., Result], *args: Any, **kwargs: Any) -> None:
        self._value: Result | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, args=(target, args, kwargs), daemon=True)
        self._thread.start()

    def _main(
        self, target: Callable[..., Result], args: tuple[Any, ...], kwargs: dict[str, Any]
    ) -> None:
        try:
            self._value = target(*args, **kwargs)
        except BaseException as error:  # raised again in the test by result()
            self._error = error

    def join(self, timeout_s: float) -> None:
        """Wait for ``target`` to end, at most ``timeout_s``, whatever it does."""
        self._thread.join(timeout_s)

    def result(self, timeout_s: float) -> Result:
        """What ``target`` returned, or its exception raised here."""
        self._thread.join(timeout_s)
        if self._thread.is_alive():
            pytest.fail(f"still running after {timeout_s:g} s")
        if self._error is not None:
            raise self._error
        return self._value  # type: ignore[return-value]
