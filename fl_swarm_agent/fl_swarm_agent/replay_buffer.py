"""Preallocated replay memory (NumPy) that keeps terminal and time-limit ends apart.

``terminated`` marks a true end of the task (goal reached or collision): the TD target must not
bootstrap from it. ``truncated`` marks the time limit T: the episode stops, but the state is not
terminal, so the target still bootstraps. Only ``terminated`` enters the learner's ``(1 - done)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

FloatArray = NDArray[np.float32]

EXPERIENCE_KEYS = ("obs", "action", "reward", "next_obs", "done")
"""Tensor names of an experience batch (the wire's ExperienceUpload keys); done = terminated."""


@dataclass(frozen=True)
class Transition:
    """One control step of one robot: (s, a, r, s') plus how the step ended."""

    obs: NDArray[np.floating]
    """(obs_dim,) observation s_t."""
    action: NDArray[np.floating]
    """(action_dim,) action a_t actually sent to the robot."""
    reward: float
    """r_t."""
    next_obs: NDArray[np.floating]
    """(obs_dim,) observation s_{t+1}."""
    terminated: bool
    """Goal reached or collision: no bootstrapping from s_{t+1}."""
    truncated: bool = False
    """Time limit reached: the episode ends but s_{t+1} is not terminal."""


@dataclass(frozen=True)
class Batch:
    """A sampled mini-batch, float32 arrays with leading dimension B."""

    obs: FloatArray
    action: FloatArray
    reward: FloatArray
    next_obs: FloatArray
    done: FloatArray
    """1.0 for a terminal transition (goal or collision), else 0.0 (also at the time limit)."""


class ReplayBuffer:
    """Ring buffer of ``capacity`` transitions, preallocated as float32 arrays."""

    def __init__(self, *, capacity: int, obs_dim: int, action_dim: int) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be > 0, got {capacity}")
        self.capacity = capacity
        self.obs_dim = obs_dim
        self.action_dim = action_dim
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.action = np.zeros((capacity, action_dim), dtype=np.float32)
        self.reward = np.zeros((capacity,), dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.done = np.zeros((capacity,), dtype=np.float32)
        self.truncated = np.zeros((capacity,), dtype=np.float32)
        self.position = 0
        """Index the next transition is written to."""
        self.size = 0
        """Transitions currently held (≤ capacity)."""
        self.total_added = 0
        """Transitions ever added (monotonic; marks 'gathered since the last sync')."""

    def __len__(self) -> int:
        return self.size

    def add(self, transition: Transition) -> None:
        """Store one transition, overwriting the oldest when full."""
        i = self.position
        self.obs[i] = transition.obs
        self.action[i] = transition.action
        self.reward[i] = transition.reward
        self.next_obs[i] = transition.next_obs
        self.done[i] = float(transition.terminated)
        self.truncated[i] = float(transition.truncated)
        self._advance(1)

    def add_batch(self, arrays: Mapping[str, NDArray[np.floating]]) -> int:
        """Store a batch keyed like :data:`EXPERIENCE_KEYS`; returns how many were stored."""
        n = self._check_batch(arrays)
        if n == 0:
            return 0
        if n > self.capacity:  # only the newest fit
            arrays = {k: np.asarray(arrays[k])[-self.capacity :] for k in EXPERIENCE_KEYS}
            n = self.capacity
        idx = (self.position + np.arange(n)) % self.capacity
        self.obs[idx] = arrays["obs"]
        self.action[idx] = arrays["action"]
        self.reward[idx] = np.asarray(arrays["reward"]).reshape(n)
        self.next_obs[idx] = arrays["next_obs"]
        self.done[idx] = np.asarray(arrays["done"]).reshape(n)
        self.truncated[idx] = 0.0
        self._advance(n)
        return n

    def _check_batch(self, arrays: Mapping[str, NDArray[np.floating]]) -> int:
        missing = [k for k in EXPERIENCE_KEYS if k not in arrays]
        if missing:
            raise ValueError(f"experience batch lacks {missing}")
        n = int(np.asarray(arrays["reward"]).reshape(-1).shape[0])
        expected = {
            "obs": (n, self.obs_dim),
            "action": (n, self.action_dim),
            "next_obs": (n, self.obs_dim),
            "reward": (n,),
            "done": (n,),
        }
        for key, shape in expected.items():
            got = np.shape(arrays[key])
            if got != shape and not (len(shape) == 1 and got == (n, 1)):
                raise ValueError(f"experience '{key}' has shape {got}, expected {shape}")
        return n

    def _advance(self, n: int) -> None:
        self.position = (self.position + n) % self.capacity
        self.size = min(self.size + n, self.capacity)
        self.total_added += n

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """Uniform sample with replacement of ``batch_size`` stored transitions."""
        if self.size == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        idx = rng.integers(0, self.size, size=batch_size)
        return self.gather(idx)

    def gather(self, idx: NDArray[np.integer]) -> Batch:
        return Batch(
            obs=self.obs[idx],
            action=self.action[idx],
            reward=self.reward[idx],
            next_obs=self.next_obs[idx],
            done=self.done[idx],
        )

    def latest(self, count: int) -> dict[str, FloatArray]:
        """The newest ``min(count, size)`` transitions, oldest first, keyed by EXPERIENCE_KEYS."""
        n = min(count, self.size)
        idx = (self.position - n + np.arange(n)) % self.capacity
        return {
            "obs": self.obs[idx].copy(),
            "action": self.action[idx].copy(),
            "reward": self.reward[idx].copy(),
            "next_obs": self.next_obs[idx].copy(),
            "done": self.done[idx].copy(),
        }

    def added_since(self, marker: int) -> dict[str, FloatArray]:
        """Transitions added after ``total_added`` was ``marker`` (those still held)."""
        return self.latest(self.total_added - marker)

    def state_arrays(self) -> dict[str, FloatArray]:
        """The stored content (only the filled part) for a checkpoint."""
        n = self.size
        return {
            "obs": self.obs[:n].copy(),
            "action": self.action[:n].copy(),
            "reward": self.reward[:n].copy(),
            "next_obs": self.next_obs[:n].copy(),
            "done": self.done[:n].copy(),
            "truncated": self.truncated[:n].copy(),
        }

    def state_counters(self) -> dict[str, int]:
        return {"position": self.position, "size": self.size, "total_added": self.total_added}

    def load_state(
        self, arrays: Mapping[str, NDArray[np.floating]], counters: Mapping[str, int]
    ) -> None:
        """Restore what :meth:`state_arrays` and :meth:`state_counters` returned."""
        n = int(counters["size"])
        if n > self.capacity:
            raise ValueError(f"checkpoint holds {n} transitions, capacity is {self.capacity}")
        for key in ("obs", "action", "reward", "next_obs", "done", "truncated"):
            target = getattr(self, key)
            target[:n] = arrays[key]
            target[n:] = 0.0
        self.position = int(counters["position"])
        self.size = n
        self.total_added = int(counters["total_added"])
