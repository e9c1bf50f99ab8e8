"""The paper's reward, r = r_g + r_p + r_c + r_a (equation and table of the paper).

- r_g = R_g (100) when the goal is reached, else 0.
- r_p = a·d, a = 4.0, with d the reduction of the goal distance over the step [m]: positive when
  approaching, negative when moving away. The paper writes "ad if d > 0, -ad otherwise" with d
  "equal to a step length", i.e. d is an unsigned step and the sign follows the direction; with a
  signed d that is simply a·d. (Taking the equation literally with a signed d would reward moving
  away, which the text rules out.)
- r_c = R_c (-100) on collision, else 0.
- r_a = -exp(λ·max(s_laser)), λ = log 2, when any inverted normalised laser reading is > 0 (an
  obstacle within the 0.8 m clip range), else 0. It lies in [-2, -1) when active.

Goal reached: distance < ``goal_radius``. Collision: nearest valid range < ``collision_distance``.
Either makes the transition terminal; the time limit does not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from fl_swarm_agent.config import RewardConfig


@dataclass(frozen=True)
class RewardTerms:
    """The four terms of the paper's reward and their sum."""

    goal: float
    progress: float
    collision: float
    approach: float

    @property
    def total(self) -> float:
        return self.goal + self.progress + self.collision + self.approach


@dataclass(frozen=True)
class StepOutcome:
    """How a step ended for the task."""

    reached_goal: bool
    collided: bool

    @property
    def terminated(self) -> bool:
        """Goal or collision: the TD target must not bootstrap from the next state."""
        return self.reached_goal or self.collided


def step_outcome(goal_distance: float, nearest_range: float, config: RewardConfig) -> StepOutcome:
    """Goal reached (distance < goal_radius) and collision (nearest range < collision_distance)."""
    return StepOutcome(
        reached_goal=goal_distance < config.goal_radius,
        collided=nearest_range < config.collision_distance,
    )


def compute_reward(
    *,
    previous_goal_distance: float,
    goal_distance: float,
    laser: NDArray[np.floating],
    outcome: StepOutcome,
    config: RewardConfig,
) -> RewardTerms:
    """The reward terms of one step; ``laser`` is the inverted normalised (24,) reading."""
    laser = np.asarray(laser, dtype=np.float64)
    approach = (
        -config.approach_scale * math.exp(float(laser.max()) * config.approach_lambda)
        if laser.size and bool(np.any(laser > 0.0))
        else 0.0
    )
    return RewardTerms(
        goal=config.goal_reward if outcome.reached_goal else 0.0,
        progress=config.progress_factor * (previous_goal_distance - goal_distance),
        collision=config.collision_penalty if outcome.collided else 0.0,
        approach=approach,
    )
