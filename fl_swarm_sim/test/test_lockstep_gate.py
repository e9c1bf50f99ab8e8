"""The lockstep bookkeeping and the node's parameter validation, without a ROS graph."""

from __future__ import annotations

import pytest

from fl_swarm_sim.lockstep import Answer, LockstepGate
from fl_swarm_sim.node_config import (
    PARAMETER_DESCRIPTIONS,
    ConfigError,
    SimNodeConfig,
    parameter_defaults,
)


def test_only_the_open_steps_commands_count() -> None:
    # Prepare
    gate = LockstepGate(3)
    gate.open(100)

    # Execute
    first = gate.offer(0, 100, 0.2, 0.1)
    again = gate.offer(0, 100, -0.2, 0.0)
    early = gate.offer(1, 200, 0.2, 0.0)
    reset = gate.offer_reset(2)
    commands, missed = gate.close()
    gate.open(200)
    late = gate.offer(1, 100, 0.2, 0.0)

    # Assert
    assert (first, again, early, late) == (
        Answer.ACCEPTED,
        Answer.DUPLICATE,
        Answer.FUTURE,
        Answer.LATE,
    )
    assert reset
    assert commands.tolist() == [[0.2, 0.1], [0.0, 0.0], [0.0, 0.0]]
    assert missed.tolist() == [1]
    c = gate.counters
    assert (c[0].answered, c[0].duplicate, c[1].missed, c[1].future, c[1].late) == (1, 1, 1, 1, 1)
    assert not gate.complete and gate.commands.tolist() == [[0.0, 0.0]] * 3


def test_a_reset_after_a_command_does_not_replace_it() -> None:
    gate = LockstepGate(1)
    gate.open(5)
    gate.offer(0, 5, 0.1, 0.0)
    assert not gate.offer_reset(0)
    assert gate.complete
    assert gate.close()[0].tolist() == [[0.1, 0.0]]


def test_step_stamps_must_increase() -> None:
    gate = LockstepGate(1)
    gate.open(5)
    with pytest.raises(ValueError, match="increase"):
        gate.open(5)


def test_every_parameter_is_described_and_defaults_validate() -> None:
    assert set(PARAMETER_DESCRIPTIONS) == set(parameter_defaults())
    SimNodeConfig().validate()
    assert SimNodeConfig(control_rate_hz=30.0).control_period_ns == 33_333_333


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"mode": "fast"}, "parameter 'mode' must be one of"),
        ({"num_robots": 0}, "parameter 'num_robots' must be >= 1"),
        ({"step_timeout_s": 0.0}, "parameter 'step_timeout_s' must be a finite number > 0"),
        ({"physics_rate_hz": 25.0}, "whole multiple"),
        ({"layout": "atlantis"}, "parameter 'layout': no packaged layout named 'atlantis'"),
        ({"range_min": 5.0}, "range_min < range_max"),
        ({"num_beams": 0}, "num_beams"),
        ({"max_episode_steps": -3}, "parameter 'max_episode_steps'"),
        ({"beams": 3}, "unknown parameter(s): ['beams']"),
    ],
)
def test_bad_values_are_rejected_naming_the_parameter(
    values: dict[str, object], message: str
) -> None:
    with pytest.raises(ConfigError) as excinfo:
        SimNodeConfig.from_values({**parameter_defaults(), **values})
    assert message in str(excinfo.value)
