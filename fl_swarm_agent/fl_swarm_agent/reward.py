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
  ``reward.approach_range`` (beyond the paper) gives r_a a shorter reach than the observation's
  clip range: max(s_laser) is then read again as 1 - r_nearest/approach_range.

``reward.kind: fl4sr_code`` is the reward of the authors' public code (fl4sr, ``Enviroment.py``)
instead of the paper's text: 40·Δd progress, +100 at the goal, -10 on collision, no approach
term. The code pays the +100 within 0.5 m of the goal; here the goal is where ``goal_radius``
puts it for either kind, since that radius also decides what counts as a success.
``reward.step_cost`` (either kind) is subtracted every step.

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
    """The four terms of the paper's reward, the per-step cost, and their sum."""

    goal: float
    progress: float
    collision: float
    approach: float
    step: float = 0.0
    """-``reward.step_cost`` (0 in the paper)."""

    @property
    def total(self) -> float:
        return self.goal + self.progress + self.collision + self.approach + self.step


@dataclass(frozen=True)
class CodeReward:
    """The constants of the authors' code's reward (``reward.kind: fl4sr_code``)."""

    progress_factor: float = 40.0
    goal_reward: float = 100.0
    collision_penalty: float = -10.0


FL4SR_CODE = CodeReward()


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


def approach_reading(
    laser: NDArray[np.floating], clip_range: float, approach_range: float
) -> float:
    """max(s_laser) as r_a reads it: the nearest sector, inverted and normalised over
    ``approach_range`` instead of the observation's ``clip_range`` (0: over ``clip_range``)."""
    nearest_reading = float(laser.max()) if laser.size else 0.0
    if approach_range in (0.0, clip_range) or nearest_reading <= 0.0:
        return nearest_reading
    nearest = (1.0 - nearest_reading) * clip_range
    return max(0.0, 1.0 - nearest / approach_range)


def compute_reward(
    *,
    previous_goal_distance: float,
    goal_distance: float,
    laser: NDArray[np.floating],
    outcome: StepOutcome,
    config: RewardConfig,
    clip_range: float,
) -> RewardTerms:
    """The reward terms of one step; ``laser`` is the inverted normalised (24,) reading, over
    the observation's ``clip_range`` [m]."""
    step = -config.step_cost
    if config.kind == "fl4sr_code":
        return RewardTerms(
            goal=FL4SR_CODE.goal_reward if outcome.reached_goal else 0.0,
            progress=FL4SR_CODE.progress_factor * (previous_goal_distance - goal_distance),
            collision=FL4SR_CODE.collision_penalty if outcome.collided else 0.0,
            approach=0.0,
            step=step,
        )
    # max() is exact in any float width: no float64 copy of the readings is needed.
    reading = approach_reading(np.asarray(laser), clip_range, config.approach_range)
    approach = (
        -config.approach_scale * math.exp(reading * config.approach_lambda)
        if reading > 0.0
        else 0.0
    )
    return RewardTerms(
        goal=config.goal_reward if outcome.reached_goal else 0.0,
        progress=config.progress_factor * (previous_goal_distance - goal_distance),
        collision=config.collision_penalty if outcome.collided else 0.0,
        approach=approach,
        step=step,
    )
