"""The paper's training and evaluation metrics, pure functions on reward curves.

Training (rewards as an (agents, episodes) array of per-episode total reward):

- r_avg: the average over agents of each episode's reward, (episodes,).
- N_ci, catastrophic interference: the number of consecutive-episode changes of r_avg whose
  magnitude exceeds ``fraction`` (50 %) of the range max(r_avg) - min(r_avg) over the training.
  Interpretation: "the average reward changes" is read as |r_avg[e+1] - r_avg[e]| between
  consecutive episodes, in either direction (the paper does not say whether only drops count; a
  sudden jump up is as much a sign of instability, and :func:`catastrophic_interference` takes
  ``drops_only`` for the other reading).
- N_fa, failed agents: an agent failed when |mean of its first k episodes - mean of its last k|
  < 1 and max - min of its per-episode reward < 1.5, i.e. it never learned anything and its
  reward barely moved. "Beginning" and "end" are the first and last ``k`` episodes (default 10,
  a tenth of the paper's M = 120); max and min are over its raw per-episode rewards. The paper's
  N_fa is the average over training instances: :func:`mean_failed_agents`.

Evaluation:

- ρ_s, success rate: fraction of evaluation episodes that reached the goal without collision
  within the time limit.
- t_comp, completion time: mean time of the successful episodes (NaN when there is none).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray


def average_reward(rewards: ArrayLike) -> NDArray[np.float64]:
    """(episodes,) mean over agents of an (agents, episodes) reward array."""
    r = np.asarray(rewards, dtype=np.float64)
    if r.ndim != 2:
        raise ValueError(f"rewards must be (agents, episodes), got shape {r.shape}")
    mean: NDArray[np.float64] = r.mean(axis=0)
    return mean


def catastrophic_interference(
    average: ArrayLike, *, fraction: float = 0.5, drops_only: bool = False
) -> int:
    """N_ci: consecutive-episode changes larger than ``fraction`` × (max - min) of ``average``."""
    r = np.asarray(average, dtype=np.float64).reshape(-1)
    if r.size < 2:
        return 0
    threshold = fraction * float(r.max() - r.min())
    change = np.diff(r)
    change = -change if drops_only else np.abs(change)
    return int(np.count_nonzero(change > threshold))


def failed_agents(
    rewards: ArrayLike,
    *,
    k: int = 10,
    start_end_tolerance: float = 1.0,
    range_tolerance: float = 1.5,
) -> list[int]:
    """Indices of the failed agents of one training instance (see the module docstring)."""
    r = np.asarray(rewards, dtype=np.float64)
    if r.ndim != 2:
        raise ValueError(f"rewards must be (agents, episodes), got shape {r.shape}")
    k = max(1, min(k, r.shape[1]))
    begin = r[:, :k].mean(axis=1)
    end = r[:, -k:].mean(axis=1)
    spread = r.max(axis=1) - r.min(axis=1)
    failed = (np.abs(end - begin) < start_end_tolerance) & (spread < range_tolerance)
    return [int(i) for i in np.flatnonzero(failed)]


def mean_failed_agents(instances: Sequence[ArrayLike], **kwargs: float) -> float:
    """N_fa: failed agents per training instance, averaged over instances."""
    if not instances:
        return math.nan
    return float(np.mean([len(failed_agents(r, **kwargs)) for r in instances]))  # type: ignore[arg-type]


@dataclass(frozen=True)
class EvaluationEpisode:
    """Outcome of one evaluation episode of one robot."""

    reached_goal: bool
    collided: bool
    time_s: float
    """Time from start to the end of the episode [s]."""
    timed_out: bool = False

    @property
    def success(self) -> bool:
        return self.reached_goal and not self.collided and not self.timed_out


def success_rate(episodes: Sequence[EvaluationEpisode]) -> float:
    """ρ_s in [0, 1]; NaN for no episodes."""
    if not episodes:
        return math.nan
    return sum(e.success for e in episodes) / len(episodes)


WILSON_Z_95 = 1.959963984540054
"""The standard normal quantile of a two-sided 95 % interval."""


def wilson_interval(successes: int, trials: int, z: float = WILSON_Z_95) -> tuple[float, float]:
    """The Wilson score interval of a success rate (95 % by default): unlike the normal
    approximation it stays inside [0, 1] and is honest at 0 or all successes. (NaN, NaN) for no
    trials."""
    if not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials, got {successes} of {trials}")
    if trials == 0:
        return math.nan, math.nan
    p = successes / trials
    z2n = z * z / trials
    centre = (p + z2n / 2) / (1 + z2n)
    half = z * math.sqrt(p * (1 - p) / trials + z2n / (4 * trials)) / (1 + z2n)
    low = 0.0 if successes == 0 else max(0.0, centre - half)  # exact at the ends, not 1 - 1e-16
    high = 1.0 if successes == trials else min(1.0, centre + half)
    return low, high


def completion_time(episodes: Sequence[EvaluationEpisode]) -> float:
    """t_comp: mean time of successful episodes [s]; NaN if none succeeded."""
    times = [e.time_s for e in episodes if e.success]
    return float(np.mean(times)) if times else math.nan
