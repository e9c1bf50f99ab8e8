"""Arena physics and episodes: kinematics, contacts, goals, time limits, seeded resets."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fl_swarm_sim.arena import Arena, ArenaConfig
from fl_swarm_sim.kinematics import BURGER_RADIUS_M, DiffDriveLimits, integrate_unicycle
from fl_swarm_sim.layouts import parse_layout
from fl_swarm_sim.sampling import PlacementError, clearance_to_solids

FAST = DiffDriveLimits(linear_accel=math.inf, angular_accel=math.inf)


def empty_rooms(rooms: int, obstacles: list[dict[str, object]] | None = None) -> object:
    return parse_layout(
        {
            "name": "t",
            "arenas": [
                {"name": f"r{k}", "size": [4.0, 4.0], "obstacles": obstacles or []}
                for k in range(rooms)
            ],
        }
    )


def test_unicycle_arc_is_exact() -> None:
    # Prepare: a full circle at v = 0.2, ω = 1 in 100 steps.
    pose = np.array([[1.0, 1.0, 0.0]])
    vel = np.array([[0.2, 1.0]])
    dt = 2 * math.pi / 100

    # Execute
    half = pose
    for k in range(100):
        pose = integrate_unicycle(pose, vel, dt)
        if k == 49:
            half = pose

    # Assert: back at the start; half way the robot is 2r = 0.4 m up, facing -x.
    np.testing.assert_allclose(pose[0], [1.0, 1.0, 0.0], atol=1e-9)
    np.testing.assert_allclose(half[0, :2], [1.0, 1.4], atol=1e-9)
    assert abs(abs(half[0, 2]) - math.pi) < 1e-9


def test_commands_are_clamped_and_acceleration_limited() -> None:
    # Prepare
    with Arena(ArenaConfig(num_robots=1, layout=empty_rooms(1))) as arena:
        arena.set_episode(0, (1.0, 2.0, 0.0), (3.5, 3.5))

        # Execute: ask for 1 m/s and 10 rad/s.
        first = arena.step([[1.0, 10.0]])
        for _ in range(10):
            later = arena.step([[1.0, 0.0]])

    # Assert: 0.1 s at 2.5 m/s² reaches 0.25 > 0.22 → clamped to the hardware limit.
    assert first.velocities[0, 0] == pytest.approx(0.22)
    assert first.velocities[0, 1] == pytest.approx(0.32)  # 3.2 rad/s² × 0.1 s
    assert later.velocities[0, 0] == pytest.approx(0.22)


def test_driving_into_a_wall_is_a_collision_at_the_wall() -> None:
    # Prepare: 0.99 m from the east wall (x = 4), facing it.
    cfg = ArenaConfig(num_robots=1, layout=empty_rooms(1), limits=FAST)
    with Arena(cfg) as arena:
        arena.set_episode(0, (3.01 - BURGER_RADIUS_M, 2.0, 0.0), (0.5, 0.5))

        # Execute
        steps = 0
        obs = arena.observe()
        while not obs.done[0] and steps < 100:
            obs = arena.step([[0.2, 0.0]])
            steps += 1
        after = arena.step([[0.2, 0.0]])

    # Assert: 0.99 m at 0.2 m/s = 4.95 s → step 50; stopped < one physics step (4 mm) short.
    assert obs.collided[0] and not obs.reached_goal[0]
    assert steps == 50
    front = obs.poses[0, 0] + BURGER_RADIUS_M
    assert 4.0 - 0.2 / 50 - 1e-9 <= front < 4.0
    np.testing.assert_array_equal(after.poses, obs.poses)  # finished robots ignore commands
    assert after.velocities[0, 0] == 0.0
    assert after.episode_steps[0] == obs.episode_steps[0]


def test_robots_in_a_shared_arena_collide_with_each_other_but_not_across_arenas() -> None:
    # Prepare
    results = {}
    for rooms in (1, 2):
        with Arena(ArenaConfig(num_robots=2, layout=empty_rooms(rooms), limits=FAST)) as arena:
            arena.set_episode(0, (1.0, 2.0, 0.0), (0.3, 3.7))
            arena.set_episode(1, (2.0, 2.0, math.pi), (3.7, 0.3))
            for _ in range(20):  # 2 s towards each other at 0.2 m/s
                obs = arena.step([[0.2, 0.0], [0.2, 0.0]])
            results[rooms] = obs

    # Assert: the 0.79 m gap closes at 0.4 m/s in < 2 s; in separate rooms nothing is hit.
    assert results[1].collided.tolist() == [True, True]
    gap = results[1].poses[1, 0] - results[1].poses[0, 0]
    assert 2 * BURGER_RADIUS_M < gap <= 2 * BURGER_RADIUS_M + 2 * 0.2 / 50 + 1e-9
    assert results[2].collided.tolist() == [False, False]


def test_unfrozen_robot_is_blocked_by_a_wall_but_can_back_away() -> None:
    # Prepare
    cfg = ArenaConfig(num_robots=1, layout=empty_rooms(1), freeze_done_robots=False)
    with Arena(cfg) as arena:
        arena.set_episode(0, (3.8, 2.0, 0.0), (0.5, 0.5))

        # Execute
        pushing = [arena.step([[0.22, 0.0]]) for _ in range(20)]
        backing = [arena.step([[-0.22, 0.0]]) for _ in range(10)]

    # Assert: pressed against the wall for many steps without getting through it.
    assert pushing[-1].collided[0]
    assert pushing[-1].poses[0, 0] + BURGER_RADIUS_M < 4.0
    assert pushing[-1].poses[0, 0] == pytest.approx(pushing[-5].poses[0, 0], abs=0.005)
    assert backing[-1].poses[0, 0] < pushing[-1].poses[0, 0] - 0.1
    assert backing[-1].collided[0]  # latched until reset
    assert backing[-1].episode_steps[0] == 30


def test_box_obstacle_collision() -> None:
    # Prepare: a rotated box in the way.
    layout = empty_rooms(1, [{"center": [2.5, 2.0], "size": [0.3, 0.3], "yaw_deg": 30.0}])
    with Arena(ArenaConfig(num_robots=1, layout=layout)) as arena:
        arena.set_episode(0, (1.0, 2.0, 0.0), (3.7, 2.0))

        # Execute
        for _ in range(100):
            obs = arena.step([[0.22, 0.0]])
            if obs.done[0]:
                break

    # Assert: stopped at the box, nowhere near the goal behind it.
    assert obs.collided[0]
    assert 2.0 < obs.poses[0, 0] < 2.5 - 0.15


def test_goal_reached_within_radius_and_time_limit() -> None:
    # Prepare
    cfg = ArenaConfig(num_robots=2, layout=empty_rooms(2), limits=FAST, max_episode_steps=30)
    with Arena(cfg) as arena:
        arena.set_episode(0, (1.0, 2.0, 0.0), (1.55, 2.0))
        arena.set_episode(1, (1.0, 2.0, 0.0), (3.0, 3.0))
        history = [arena.step([[0.2, 0.0], [0.0, 0.0]]) for _ in range(45)]

    # Assert: robot 0 is 0.2 m from its goal after 0.35 m = 1.75 s, during step 18, and
    # stops at the first physics step inside (x = 1 + 88 · 0.004).
    reached_at = next(k for k, o in enumerate(history) if o.reached_goal[0]) + 1
    assert reached_at == 18
    assert history[-1].reached_goal[0] and not history[-1].timed_out[0]
    assert history[-1].poses[0, 0] == pytest.approx(1.352, abs=1e-9)
    timeout_at = next(k for k, o in enumerate(history) if o.timed_out[1]) + 1
    assert timeout_at == 30 and history[-1].episode_steps[1] == 30
    assert not history[-1].collided.any()


def test_resets_are_deterministic_and_per_robot_independent() -> None:
    # Prepare
    def starts(seed: int, reset_robot_0_extra: int) -> np.ndarray:
        with Arena(ArenaConfig(num_robots=4, seed=seed)) as arena:
            arena.reset()
            for _ in range(reset_robot_0_extra):
                arena.reset_robots([0])
            obs = arena.reset_robots([1, 2, 3])
            return np.hstack([obs.poses, obs.goals])

    # Execute
    a, b, c = starts(7, 0), starts(7, 0), starts(8, 0)
    d = starts(7, 5)

    # Assert
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)
    np.testing.assert_array_equal(a[1:], d[1:])  # robot 0's resets do not shift the others
    assert not np.array_equal(a[0], d[0])


def test_sampled_starts_and_goals_are_clear_and_far_apart() -> None:
    # Prepare
    cfg = ArenaConfig(num_robots=4, layout="eval_real_4x3", seed=3)
    clearance = cfg.robot_radius + cfg.spawn_margin
    with Arena(cfg) as arena:
        spec = arena.layout.arenas[0]
        for k in range(50):
            # Execute
            obs = arena.reset() if k % 2 == 0 else arena.reset_robots([k % 4])

            # Assert
            assert (clearance_to_solids(obs.poses[:, :2], spec) >= clearance).all()
            assert (clearance_to_solids(obs.goals, spec) >= clearance).all()
            dist = np.linalg.norm(obs.poses[:, :2] - obs.goals, axis=1)
            assert (dist >= cfg.min_start_goal_distance).all()
            gaps = np.linalg.norm(obs.poses[:, None, :2] - obs.poses[None, :, :2], axis=2)
            assert (gaps[~np.eye(4, dtype=bool)] >= 2 * cfg.robot_radius + cfg.spawn_margin).all()
            assert not obs.collided.any() and not obs.done.any()
            assert obs.episode_steps.tolist() == [0, 0, 0, 0] or k % 2


def test_placement_fails_clearly_in_an_impossible_room() -> None:
    layout = parse_layout({"name": "t", "arenas": [{"name": "tiny", "size": [0.3, 0.3]}]})
    with pytest.raises(PlacementError, match="too small"):
        Arena(ArenaConfig(num_robots=1, layout=layout)).reset()


def test_several_worlds_live_in_one_process() -> None:
    # Prepare
    a = Arena(ArenaConfig(num_robots=1, layout=empty_rooms(1), seed=1))
    b = Arena(ArenaConfig(num_robots=1, layout="train_4x4", seed=1))
    try:
        a.set_episode(0, (1.0, 2.0, 0.0), (3.0, 3.0))
        b.reset()

        # Execute
        scan_a = a.observe().ranges
        b.step([[0.2, 0.0]])
        b.close()
        again = a.observe().ranges

        # Assert
        np.testing.assert_array_equal(scan_a, again)
    finally:
        a.close()
        b.close()


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"num_robots": 0}, "num_robots"),
        ({"physics_rate_hz": 25.0}, "whole multiple"),
        ({"physics_rate_hz": 5.0}, "whole multiple"),
        ({"control_rate_hz": -1.0}, "control_rate_hz"),
        ({"max_episode_steps": -1}, "max_episode_steps"),
    ],
)
def test_bad_arena_configs_are_rejected(kwargs: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message):
        ArenaConfig(**kwargs)  # type: ignore[arg-type]


def test_step_checks_its_input_and_state() -> None:
    with Arena(ArenaConfig(num_robots=2, layout=empty_rooms(2))) as arena:
        with pytest.raises(RuntimeError, match="call reset"):
            arena.step(np.zeros((2, 2)))
        arena.reset()
        with pytest.raises(ValueError, match=r"shape \(2, 2\)"):
            arena.step(np.zeros((3, 2)))


def test_a_world_of_one_robot_of_a_swarm_gives_it_that_robots_room_and_episodes() -> None:
    # Prepare: the whole four-robot world, and robot 2 alone in a world of its own.
    seed = (7, 8, 9, 10)
    whole = Arena(ArenaConfig(num_robots=4, layout="train_4x4", seed=seed))
    alone = Arena(ArenaConfig(num_robots=1, layout="train_4x4", seed=seed, first_robot_id=2))

    # Execute: three episodes each (placements only).
    starts_whole = [whole.reset().poses[2]] + [whole.reset_robots([2]).poses[2] for _ in range(2)]
    starts_alone = [alone.reset().poses[0]] + [alone.reset_robots([0]).poses[0] for _ in range(2)]

    # Assert: the same room and the same starts (goals come from the same draws).
    assert alone.arena_index.tolist() == [2]
    np.testing.assert_array_equal(np.array(starts_whole), np.array(starts_alone))
    with pytest.raises(ValueError, match="first_robot_id"):
        ArenaConfig(first_robot_id=-1)
    whole.close()
    alone.close()


def test_a_goal_reach_keeps_goals_near_their_starts_and_clear_of_every_solid() -> None:
    # Prepare: the training rooms (obstacles in them), robots 0 and 2 with a reach of 1.3 m.
    cfg = ArenaConfig(num_robots=4, seed=5)
    clearance = cfg.robot_radius + cfg.spawn_margin
    reach = {0: 1.3, 2: 1.3}
    with Arena(cfg) as arena:
        farthest_free = 0.0
        for k in range(40):
            # Execute
            obs = (
                arena.reset(goal_reach=reach)
                if k == 0
                else arena.reset_robots(range(4), goal_reach=reach)
            )

            # Assert: within [min_start_goal_distance, reach] and clear; the others anywhere.
            dist = np.linalg.norm(obs.poses[:, :2] - obs.goals, axis=1)
            assert (dist[[0, 2]] <= 1.3).all() and (dist >= cfg.min_start_goal_distance).all()
            for i in range(4):
                spec = arena.layout.arenas[arena.arena_index[i]]
                assert clearance_to_solids(obs.goals[i : i + 1], spec)[0] >= clearance
            farthest_free = max(farthest_free, float(dist[[1, 3]].max()))
        assert farthest_free > 1.3  # without a reach, goals do go farther


def test_a_reach_below_the_minimum_start_goal_distance_is_refused() -> None:
    with (
        Arena(ArenaConfig(num_robots=1, seed=0)) as arena,
        pytest.raises(PlacementError, match="below min_distance"),
    ):
        arena.reset(goal_reach={0: 0.5})
