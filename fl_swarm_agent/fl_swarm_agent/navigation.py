"""One control step of the paper's navigation task, as a robot sees it from its own sensors.

The one definition of what a step means for learning: the observation (:mod:`.observation`),
whether the episode ended (goal within ``goal_radius``, collision below ``collision_distance``,
the time limit ``training.steps_per_episode`` as truncation) and the reward (:mod:`.reward`).
:class:`~fl_swarm_agent.robot.RobotController` (the agent node, the in-process runner) and the
gymnasium / PettingZoo environments both call :func:`navigation_step`, so a standard learner on
the env is scored exactly as our robots are.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np
from numpy.typing import NDArray

from fl_swarm_agent.config import AgentConfig, ConfigError
from fl_swarm_agent.observation import (
    ScanGeometry,
    build_observation,
    goal_polar,
    laser_features_and_nearest,
)
from fl_swarm_agent.reward import RewardTerms, StepOutcome, compute_reward, step_outcome


class Outcome(StrEnum):
    """How an episode ended (what the episode logs and evaluations count)."""

    GOAL = "goal"
    COLLISION = "collision"
    TIMEOUT = "timeout"


@dataclass(frozen=True)
class NavigationStep:
    """What one step meant for the task."""

    observation: NDArray[np.float32]
    """(obs_dim,) the observation after the step."""
    goal_distance: float
    """Distance to the goal after the step [m] (the next step's progress is measured from it)."""
    reward: RewardTerms
    outcome: StepOutcome
    truncated: bool
    """The time limit ended the episode (goal or collision did not)."""

    @property
    def ending(self) -> Outcome | None:
        """How this step ended the episode; None if it goes on."""
        if self.outcome.reached_goal:
            return Outcome.GOAL
        if self.outcome.collided:
            return Outcome.COLLISION
        return Outcome.TIMEOUT if self.truncated else None


def check_policy_size(config: AgentConfig) -> None:
    """The networks must take what the observation section builds: raise :class:`ConfigError`
    naming the value ``network.obs_dim`` needs (the two are separate keys, since the learner
    also serves tasks other than navigation)."""
    obs = config.observation
    size = obs.policy_size(config.network.action_dim)
    if config.network.obs_dim != size:
        parts = f"{obs.history} × {obs.num_sectors} sectors + goal distance and angle"
        if obs.previous_action:
            parts += f" + previous command ({config.network.action_dim})"
        raise ConfigError(
            f"network.obs_dim is {config.network.obs_dim} but the observation has {size} "
            f"entries ({parts}): set network.obs_dim={size}"
        )


def observe_task(
    ranges: NDArray[np.floating],
    geometry: ScanGeometry,
    pose: tuple[float, float, float],
    goal: tuple[float, float],
    config: AgentConfig,
) -> NDArray[np.float32]:
    """The observation of a robot at ``pose`` heading for ``goal`` with this scan."""
    return build_observation(ranges, geometry, pose, goal, config.observation)


def navigation_step(
    ranges: NDArray[np.floating],
    geometry: ScanGeometry,
    pose: tuple[float, float, float],
    goal: tuple[float, float],
    *,
    previous_goal_distance: float,
    steps_taken: int,
    config: AgentConfig,
) -> NavigationStep:
    """Close a step from the sensors after it: ``steps_taken`` counts this step too."""
    observation, nearest = laser_features_and_nearest(ranges, geometry, config.observation, extra=2)
    observation[-2:] = goal_polar(pose, goal)
    goal_distance = float(observation[-2])  # as the observation carries it (float32)
    outcome = step_outcome(goal_distance, nearest, config.reward)
    reward = compute_reward(
        previous_goal_distance=previous_goal_distance,
        goal_distance=goal_distance,
        laser=observation[:-2],
        outcome=outcome,
        config=config.reward,
        clip_range=config.observation.clip_range,
    )
    truncated = not outcome.terminated and steps_taken >= config.training.steps_per_episode
    return NavigationStep(observation, goal_distance, reward, outcome, truncated)
