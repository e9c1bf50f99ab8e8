"""Exploration: Gaussian and Ornstein-Uhlenbeck action noise with decay, and the authors'
random-action scheme (a uniformly random action with a probability that starts at 0.9 and is
multiplied by 0.99997 after every explored step).

Every object draws from a ``numpy.random.Generator`` it is given, so a robot's seed fixes it, and
exposes ``get_state()`` / ``set_state()`` (JSON-able) for checkpoints.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from fl_swarm_agent.config import ExplorationConfig

FloatArray = NDArray[np.float64]


class Exploration(Protocol):
    """Turns the policy's action into the action executed while training."""

    def perturb(self, action: FloatArray, rng: np.random.Generator) -> FloatArray: ...
    def reset(self) -> None: ...
    def get_state(self) -> dict[str, Any]: ...
    def set_state(self, state: dict[str, Any]) -> None: ...


class _Bounded:
    def __init__(self, low: FloatArray, high: FloatArray) -> None:
        self.low = np.asarray(low, dtype=np.float64)
        self.high = np.asarray(high, dtype=np.float64)
        self.half_range = (self.high - self.low) / 2.0

    def _clip(self, action: FloatArray) -> FloatArray:
        return np.clip(action, self.low, self.high)


class NoExploration(_Bounded):
    """The policy's action unchanged."""

    def perturb(self, action: FloatArray, rng: np.random.Generator) -> FloatArray:
        return self._clip(action)

    def reset(self) -> None:
        pass

    def get_state(self) -> dict[str, Any]:
        return {}

    def set_state(self, state: dict[str, Any]) -> None:
        pass

    def __repr__(self) -> str:
        return "NoExploration()"


class RandomActionExploration(_Bounded):
    """With probability ε a uniform random action in the bounds; ε ← max(ε·decay, minimum)."""

    def __init__(
        self, *, low: FloatArray, high: FloatArray, start: float, decay: float, minimum: float
    ) -> None:
        super().__init__(low, high)
        self.epsilon = start
        self.decay = decay
        self.minimum = minimum

    def perturb(self, action: FloatArray, rng: np.random.Generator) -> FloatArray:
        random_action = rng.uniform(self.low, self.high)
        chosen = random_action if rng.random() < self.epsilon else action
        self.epsilon = max(self.epsilon * self.decay, self.minimum)
        return self._clip(np.asarray(chosen, dtype=np.float64))

    def reset(self) -> None:
        pass

    def get_state(self) -> dict[str, Any]:
        return {"epsilon": self.epsilon}

    def set_state(self, state: dict[str, Any]) -> None:
        self.epsilon = float(state["epsilon"])

    def __repr__(self) -> str:
        return (
            f"RandomActionExploration(epsilon={self.epsilon:.5f}, decay={self.decay}, "
            f"minimum={self.minimum})"
        )


class GaussianNoise(_Bounded):
    """a + N(0, (σ·half_range)²), clipped; σ ← max(σ·decay, minimum) per explored step."""

    def __init__(
        self, *, low: FloatArray, high: FloatArray, sigma: float, decay: float, minimum: float
    ) -> None:
        super().__init__(low, high)
        self.sigma = sigma
        self.decay = decay
        self.minimum = minimum

    def perturb(self, action: FloatArray, rng: np.random.Generator) -> FloatArray:
        noise = rng.normal(0.0, 1.0, size=self.low.shape) * self.sigma * self.half_range
        self.sigma = max(self.sigma * self.decay, self.minimum)
        return self._clip(action + noise)

    def reset(self) -> None:
        pass

    def get_state(self) -> dict[str, Any]:
        return {"sigma": self.sigma}

    def set_state(self, state: dict[str, Any]) -> None:
        self.sigma = float(state["sigma"])

    def __repr__(self) -> str:
        return f"GaussianNoise(sigma={self.sigma:.5f}, decay={self.decay}, minimum={self.minimum})"


class OrnsteinUhlenbeckNoise(_Bounded):
    """Temporally correlated noise x ← x + θ(0 - x)dt + σ√dt·N(0, 1), scaled by half_range.

    The process restarts at 0 at every episode start (:meth:`reset`).
    """

    def __init__(
        self,
        *,
        low: FloatArray,
        high: FloatArray,
        sigma: float,
        theta: float,
        dt: float,
        decay: float,
        minimum: float,
    ) -> None:
        super().__init__(low, high)
        self.sigma = sigma
        self.theta = theta
        self.dt = dt
        self.decay = decay
        self.minimum = minimum
        self.state = np.zeros_like(self.low)

    def perturb(self, action: FloatArray, rng: np.random.Generator) -> FloatArray:
        gauss = rng.normal(0.0, 1.0, size=self.low.shape)
        self.state = (
            self.state - self.theta * self.state * self.dt + self.sigma * np.sqrt(self.dt) * gauss
        )
        self.sigma = max(self.sigma * self.decay, self.minimum)
        return self._clip(action + self.state * self.half_range)

    def reset(self) -> None:
        self.state = np.zeros_like(self.low)

    def get_state(self) -> dict[str, Any]:
        return {"sigma": self.sigma, "state": self.state.tolist()}

    def set_state(self, state: dict[str, Any]) -> None:
        self.sigma = float(state["sigma"])
        self.state = np.asarray(state["state"], dtype=np.float64)

    def __repr__(self) -> str:
        return (
            f"OrnsteinUhlenbeckNoise(sigma={self.sigma:.5f}, theta={self.theta}, dt={self.dt}, "
            f"decay={self.decay}, minimum={self.minimum})"
        )


def make_exploration(
    config: ExplorationConfig, low: FloatArray, high: FloatArray
) -> RandomActionExploration | GaussianNoise | OrnsteinUhlenbeckNoise | NoExploration:
    """The exploration object ``config.kind`` names."""
    if config.kind == "random_action":
        return RandomActionExploration(
            low=low,
            high=high,
            start=config.random_action_start,
            decay=config.random_action_decay,
            minimum=config.random_action_min,
        )
    if config.kind == "gaussian":
        return GaussianNoise(
            low=low,
            high=high,
            sigma=config.sigma,
            decay=config.sigma_decay,
            minimum=config.sigma_min,
        )
    if config.kind == "ornstein_uhlenbeck":
        return OrnsteinUhlenbeckNoise(
            low=low,
            high=high,
            sigma=config.sigma,
            theta=config.ou_theta,
            dt=config.ou_dt,
            decay=config.sigma_decay,
            minimum=config.sigma_min,
        )
    return NoExploration(low, high)


def exploration_after(config: ExplorationConfig, steps: int) -> float:
    """How much a robot still explores after ``steps`` explored steps: the random-action
    probability ε (``random_action``), σ (``gaussian``, ``ornstein_uhlenbeck``) or 0 (``none``).

    The closed form of the per-step decay the exploration objects apply, so a run's logs (its
    transition count) say how random its last episodes were.
    """
    if config.kind == "random_action":
        start, decay, floor = (
            config.random_action_start,
            config.random_action_decay,
            config.random_action_min,
        )
    elif config.kind in ("gaussian", "ornstein_uhlenbeck"):
        start, decay, floor = config.sigma, config.sigma_decay, config.sigma_min
    else:
        return 0.0
    return max(start * decay ** max(steps, 0), floor)


def decay_reaching(start: float, end: float, steps: int) -> float:
    """The per-step multiplier that takes ``start`` to ``end`` in ``steps`` explored steps.

    E.g. the paper's ε (0.9 × 0.99997 per step) ends its 120 × 1024 steps at 0.022; a run of
    30k steps reaches that end with ``decay_reaching(0.9, 0.022, 30_000)`` = 0.999876.
    """
    if not (start > 0.0 and end > 0.0 and steps > 0):
        raise ValueError(f"need start > 0, end > 0 and steps > 0, got {start}, {end}, {steps}")
    return float((end / start) ** (1.0 / steps))
