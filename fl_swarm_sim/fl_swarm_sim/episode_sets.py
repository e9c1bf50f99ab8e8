"""Named, disjoint sets of episodes (starts, headings and goals) per layout.

An arena's starts and goals come from its seed (:class:`~fl_swarm_sim.arena.ArenaConfig`):

- ``train``: the run's own seed, what training samples (a small integer, below 2**63);
- ``validation``: for choosing anything (recipes, checkpoints, hyper-parameters);
- ``test``: reported, never used to choose anything.

The ``validation`` and ``test`` seeds do not depend on the run: every run, seed and recipe is
measured on the same episodes. They are four 32-bit words ``[tag, set, layout, robot]``, the
tag a fixed constant, so no run seed (one or two words) can produce the same random stream, and the
two sets never share a stream with each other, another layout, or another robot's solo stream.
"""

from __future__ import annotations

import zlib
from typing import Literal, get_args

EpisodeSet = Literal["train", "validation", "test"]
EPISODE_SETS: tuple[EpisodeSet, ...] = get_args(EpisodeSet)
HELD_OUT_SETS: tuple[EpisodeSet, ...] = ("validation", "test")
"""The sets no training run samples: the ones evaluation uses."""

MAX_RUN_SEED = 2**63 - 1
"""Largest training seed (a ROS int64 parameter); two 32-bit words at most."""

_TAG = 0x464C5357  # "FLSW": a fourth word no run seed has
ALL_ROBOTS = 0xFFFFFFFF
"""The ``robot`` word of a set whose robots share one arena world (each robot's stream is then
the arena's own per-robot child stream)."""


def _word(text: str) -> int:
    return zlib.crc32(text.encode())


def held_out_seed(
    episode_set: EpisodeSet, layout: str, robot: int | None = None
) -> tuple[int, ...]:
    """The arena seed (a NumPy ``SeedSequence`` entropy) of ``episode_set`` in ``layout``.

    ``robot=None``: one world with every robot of the evaluation (robot ``i`` draws from the
    arena's child stream ``i``). ``robot=k``: a world of robot ``k`` alone, its own stream, so
    robots evaluated one at a time get distinct episodes."""
    if episode_set not in HELD_OUT_SETS:
        raise ValueError(f"held-out episode sets are {HELD_OUT_SETS}, got {episode_set!r}")
    if robot is not None and not 0 <= robot < ALL_ROBOTS:
        raise ValueError(f"robot must be in [0, {ALL_ROBOTS}), got {robot}")
    return (
        _TAG,
        EPISODE_SETS.index(episode_set),
        _word(layout),
        ALL_ROBOTS if robot is None else robot,
    )


def check_run_seed(seed: int) -> int:
    """A training seed, checked to lie in the ``train`` set's range."""
    if not 0 <= seed <= MAX_RUN_SEED:
        raise ValueError(f"seed must be in [0, {MAX_RUN_SEED}], got {seed}")
    return seed
