"""A goal-distance curriculum for one robot (``training.curriculum``): goals near the start
first, farther as the robot's recent success rate rises.

Pure bookkeeping: :class:`GoalCurriculum` reads the outcome of each training episode and says
how far from its start the next goal may be (:attr:`GoalCurriculum.reach`). The arena samples
the goal within that reach and within the room's free space (``Arena.reset_robots(goal_reach=)``),
so the simulator knows a distance limit, never the curriculum. Once the reach exceeds every
start-goal distance a room has, goals are simply the room's, as without a curriculum.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from typing import Any

from fl_swarm_agent.config import TrainingConfig


class GoalCurriculum:
    """Promote (reach += step) when the last ``window`` episodes succeeded often enough."""

    def __init__(self, config: TrainingConfig) -> None:
        self.step_m = config.curriculum_step_m
        self.window = config.curriculum_window
        self.success = config.curriculum_success
        self.reach = config.curriculum_start_m
        """The farthest the next goal may be from its start [m]."""
        self.promotions = 0
        self._recent: deque[bool] = deque(maxlen=self.window)

    def record(self, reached_goal: bool) -> bool:
        """One training episode's outcome; True if it promoted the robot."""
        self._recent.append(reached_goal)
        if len(self._recent) < self.window or sum(self._recent) < self.success * self.window:
            return False
        self.reach += self.step_m
        self.promotions += 1
        self._recent.clear()  # the new reach is judged on its own episodes
        return True

    def state(self) -> dict[str, Any]:
        return {"reach": self.reach, "promotions": self.promotions, "recent": list(self._recent)}

    def restore(self, state: Mapping[str, Any]) -> None:
        self.reach = float(state["reach"])
        self.promotions = int(state["promotions"])
        self._recent = deque((bool(r) for r in state["recent"]), maxlen=self.window)
