"""The goal-distance curriculum's bookkeeping (``training.curriculum``)."""

from __future__ import annotations

import math

import pytest

from fl_swarm_agent.config import AgentConfig, ConfigError, TrainingConfig, apply_overrides
from fl_swarm_agent.curriculum import GoalCurriculum
from fl_swarm_agent.robot import RobotController


def curriculum(**fields: float) -> GoalCurriculum:
    settings = {"curriculum_window": 4, "curriculum_success": 0.75, **fields}
    return GoalCurriculum(TrainingConfig(curriculum=True, **settings))  # type: ignore[arg-type]


def test_the_reach_widens_once_the_last_window_succeeded_often_enough() -> None:
    # Prepare: a window of 4 episodes, 3 of 4 must reach their goal.
    plan = curriculum(curriculum_start_m=1.5, curriculum_step_m=0.5)

    # Execute
    promoted = [plan.record(r) for r in (True, False, True, False, True, True)]

    # Assert: 1 of 1, 1/2, 2/3, 2/4, 3/4 (the window T F T F → F T F T → T F T T), promoted once.
    assert promoted == [False, False, False, False, False, True]
    assert plan.reach == 2.0 and plan.promotions == 1


def test_a_promotion_restarts_the_window() -> None:
    plan = curriculum()
    outcomes = [True] * 4 + [True] * 3 + [True]
    promoted = [plan.record(r) for r in outcomes]
    # The new reach is judged on four episodes of its own, not on the old ones.
    assert promoted == [False, False, False, True, False, False, False, True]
    assert plan.reach == pytest.approx(1.5 + 2 * 0.5)


def test_the_state_round_trips() -> None:
    plan = curriculum()
    for outcome in (True, True, True, True, False, True):
        plan.record(outcome)
    copy = curriculum()
    copy.restore(plan.state())
    assert copy.state() == plan.state()
    assert [copy.record(True), plan.record(True)] == [False, False]
    assert [copy.record(True), plan.record(True)] == [True, True]


def test_only_a_training_robot_with_the_option_has_a_reach() -> None:
    config = apply_overrides(AgentConfig(), ["training.curriculum=true"])
    assert RobotController(0, config, clock=lambda: 0.0).goal_reach == 1.5
    assert RobotController(0, config, mode="eval", clock=lambda: 0.0).goal_reach == math.inf
    assert RobotController(0, AgentConfig(), clock=lambda: 0.0).goal_reach == math.inf


@pytest.mark.parametrize(
    ("override", "message"),
    [
        ("training.curriculum_window=0", r"training\.curriculum_window must be > 0"),
        ("training.curriculum_success=1.5", r"training\.curriculum_success must be in \[0, 1\]"),
        ("training.curriculum_step_m=-1", r"training\.curriculum_step_m must be >= 0"),
    ],
)
def test_bad_curriculum_settings_are_refused(override: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        apply_overrides(AgentConfig(), [override])
