"""Held-out episode sets: named seeds whose starts and goals no training seed draws, and that
differ between sets, layouts and robots."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from fl_swarm_sim.arena import Arena, ArenaConfig
from fl_swarm_sim.episode_sets import HELD_OUT_SETS, MAX_RUN_SEED, held_out_seed


def episodes(config: ArenaConfig, count: int) -> list[tuple[float, ...]]:
    """The first ``count`` (start x, y, yaw, goal x, y) of every robot, rounded to 0.1 mm."""
    out = []
    with Arena(config) as arena:
        arena.reset()
        for _ in range(count):
            for pose, goal in zip(arena.poses, arena.goals, strict=True):
                out.append(tuple(round(float(v), 4) for v in (*pose, *goal)))
            arena.reset_robots(range(arena.num_robots))
    return out


def test_train_validation_and_test_episodes_are_disjoint() -> None:
    base = ArenaConfig(num_robots=4, layout="train_4x4")
    train = {e for seed in range(5) for e in episodes(dataclasses.replace(base, seed=seed), 20)}
    held_out = {
        name: episodes(dataclasses.replace(base, seed=held_out_seed(name, "train_4x4")), 20)
        for name in HELD_OUT_SETS
    }
    for name, mine in held_out.items():
        assert len(set(mine)) == len(mine) == 80, name  # 20 distinct episodes per robot
        assert not train & set(mine), name
    assert not set(held_out["validation"]) & set(held_out["test"])


def test_a_held_out_set_is_the_same_for_every_run_and_its_own_per_layout_and_robot() -> None:
    seed = held_out_seed("test", "eval_real_4x3")
    assert seed == held_out_seed("test", "eval_real_4x3")
    words = {
        held_out_seed(name, layout, robot)
        for name in HELD_OUT_SETS
        for layout in ("train_4x4", "eval_real_4x3")
        for robot in (None, 0, 1, 2, 3)
    }
    assert len(words) == 2 * 2 * 5
    # Robots evaluated one at a time each get their own episodes.
    solo = [
        episodes(
            ArenaConfig(
                num_robots=1, layout="eval_real_4x3", seed=held_out_seed("test", "eval_real_4x3", r)
            ),
            5,
        )
        for r in range(4)
    ]
    assert len({e for robot in solo for e in robot}) == 20


def test_training_seeds_are_checked_against_the_train_range() -> None:
    ArenaConfig(seed=MAX_RUN_SEED)
    for bad in (-1, MAX_RUN_SEED + 1):
        with pytest.raises(ValueError, match="seed must be in"):
            ArenaConfig(seed=bad)
    with pytest.raises(ValueError, match="held-out episode sets"):
        held_out_seed("train", "train_4x4")  # type: ignore[arg-type]
    assert np.random.SeedSequence(held_out_seed("validation", "x")).entropy is not None


def test_the_sim_node_serves_a_held_out_set_by_name() -> None:
    from fl_swarm_sim.node_config import SimNodeConfig

    config = SimNodeConfig.from_values({"episode_set": "test", "layout": "eval_real_4x3"})
    assert config.to_arena_config().seed == held_out_seed("test", "eval_real_4x3")
    assert SimNodeConfig.from_values({"seed": 7}).to_arena_config().seed == 7
