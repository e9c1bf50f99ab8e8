"""Bookkeeping of the sim node's lockstep protocol, free of ROS so it can be tested alone.

One :class:`LockstepGate` holds the step that is waiting for answers: its stamp (integer
nanoseconds of simulated time) and, per robot, whether and how it answered. A command counts
only if its stamp equals the open step's stamp; anything older is *late* (the robot was timed
out of that step already) and is dropped, never applied to a later step. See
:mod:`fl_swarm_sim.sim_node` for the protocol as the agent sees it.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt


class Answer(enum.Enum):
    """What the gate did with an offered command."""

    ACCEPTED = "accepted"
    """The robot's command for the open step."""
    DUPLICATE = "duplicate"
    """The robot already answered the open step; the first answer stands."""
    LATE = "late"
    """For an earlier step, which has been run without it; dropped."""
    FUTURE = "future"
    """For a step not published yet (a bug in the sender); dropped."""


@dataclass
class RobotCounters:
    """Per-robot protocol statistics since the node started."""

    answered: int = 0
    """Steps the robot answered in time (by command or by reset)."""
    missed: int = 0
    """Steps run with a zero command because the robot did not answer within the timeout."""
    late: int = 0
    """Commands that arrived after their step had been run without them."""
    duplicate: int = 0
    """Second and later commands for one step."""
    future: int = 0
    """Commands stamped for a step that had not been published."""


@dataclass
class LockstepGate:
    """The open step of a lockstep simulation of ``num_robots`` robots."""

    num_robots: int
    stamp_ns: int = -1
    """Stamp of the open step; -1 before the first step is opened."""
    commands: npt.NDArray[np.float64] = field(init=False)
    answered: npt.NDArray[np.bool_] = field(init=False)
    counters: list[RobotCounters] = field(init=False)

    def __post_init__(self) -> None:
        self.commands = np.zeros((self.num_robots, 2))
        self.answered = np.zeros(self.num_robots, dtype=bool)
        self.counters = [RobotCounters() for _ in range(self.num_robots)]

    def open(self, stamp_ns: int) -> None:
        """Start waiting for the answers to the step stamped ``stamp_ns`` (strictly increasing)."""
        if stamp_ns <= self.stamp_ns:
            raise ValueError(f"step stamps must increase: {stamp_ns} after {self.stamp_ns}")
        self.stamp_ns = stamp_ns
        self.commands[:] = 0.0
        self.answered[:] = False

    def offer(self, robot_id: int, stamp_ns: int, linear: float, angular: float) -> Answer:
        """A command ``[v m/s, ω rad/s]`` from ``robot_id`` for the step stamped ``stamp_ns``."""
        counters = self.counters[robot_id]
        if stamp_ns < self.stamp_ns:
            counters.late += 1
            return Answer.LATE
        if stamp_ns > self.stamp_ns:
            counters.future += 1
            return Answer.FUTURE
        if self.answered[robot_id]:
            counters.duplicate += 1
            return Answer.DUPLICATE
        self.commands[robot_id] = (linear, angular)
        self.answered[robot_id] = True
        counters.answered += 1
        return Answer.ACCEPTED

    def offer_reset(self, robot_id: int) -> bool:
        """A reset request from ``robot_id``: answers the open step with a zero command unless
        the robot already answered it. Returns whether it counted as the answer."""
        if self.answered[robot_id] or self.stamp_ns < 0:
            return False
        self.commands[robot_id] = 0.0
        self.answered[robot_id] = True
        self.counters[robot_id].answered += 1
        return True

    @property
    def complete(self) -> bool:
        """Every robot answered the open step."""
        return bool(self.answered.all())

    def close(self) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
        """End the open step: the (N, 2) commands to run (zero for robots that did not answer)
        and the ids of the robots that missed it."""
        missed = np.flatnonzero(~self.answered)
        for i in missed:
            self.counters[int(i)].missed += 1
        self.commands[missed] = 0.0
        return self.commands.copy(), missed
