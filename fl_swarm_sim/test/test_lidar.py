"""Lidar ranges against analytically known walls, boxes and robots, to 1 mm."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fl_swarm_sim.arena import Arena, ArenaConfig
from fl_swarm_sim.kinematics import BURGER_LIDAR_OFFSET_M, BURGER_RADIUS_M
from fl_swarm_sim.layouts import parse_layout
from fl_swarm_sim.lidar import LDS_01, RPLIDAR_A2, LidarConfig

MM = 1e-3
SENSOR_BACK = -BURGER_LIDAR_OFFSET_M[0]  # the LDS-01 sits 32 mm behind the base centre


def room(obstacles: list[dict[str, object]] | None = None, rooms: int = 1) -> object:
    return parse_layout(
        {
            "name": "test",
            "arenas": [
                {"name": f"r{k}", "size": [4.0, 4.0], "obstacles": obstacles or []}
                for k in range(rooms)
            ],
        }
    )


def scan_at(
    pose: tuple[float, float, float],
    obstacles: list[dict[str, object]] | None = None,
    lidar: LidarConfig = LDS_01,
) -> np.ndarray:
    with Arena(ArenaConfig(num_robots=1, layout=room(obstacles), lidar=lidar)) as arena:
        arena.set_episode(0, pose, (3.5, 3.5))
        return arena.observe().ranges[0]


def test_walls_of_an_empty_room_at_known_distances() -> None:
    # Execute: robot at (1, 2) facing +x; the sensor is at (0.968, 2).
    ranges = scan_at((1.0, 2.0, 0.0))

    # Assert: beam k points k degrees counter-clockwise from forward.
    sx = 1.0 - SENSOR_BACK
    assert ranges.shape == (360,) and ranges.dtype == np.float32
    assert ranges[0] == pytest.approx(4.0 - sx, abs=MM)
    assert ranges[90] == pytest.approx(2.0, abs=MM)
    assert ranges[180] == pytest.approx(sx, abs=MM)
    assert ranges[270] == pytest.approx(2.0, abs=MM)
    assert ranges[45] == pytest.approx(2.0 / math.sin(math.radians(45)), abs=MM)
    assert ranges[20] == pytest.approx((4.0 - sx) / math.cos(math.radians(20)), abs=MM)
    # 30°: the wall is 3.501 m away along the beam, just beyond the LDS-01's 3.5 m.
    assert ranges[30] == np.inf


def test_heading_rotates_the_scan() -> None:
    # Execute: facing +y, the sensor sits 32 mm below the base centre.
    ranges = scan_at((1.0, 2.0, math.pi / 2))

    # Assert
    assert ranges[0] == pytest.approx(4.0 - (2.0 - SENSOR_BACK), abs=MM)
    assert ranges[90] == pytest.approx(1.0, abs=MM)  # looking towards -x
    assert ranges[270] == pytest.approx(3.0, abs=MM)


def test_axis_aligned_and_rotated_boxes() -> None:
    # Prepare
    sx = 1.0 - SENSOR_BACK
    square = [{"center": [2.5, 2.0], "size": [0.4, 0.4]}]
    diamond = [{"center": [2.5, 2.0], "size": [0.4, 0.4], "yaw_deg": 45.0}]

    # Execute
    flat = scan_at((1.0, 2.0, 0.0), square)
    corner = scan_at((1.0, 2.0, 0.0), diamond)

    # Assert: the face at x = 2.3; the 45° box's corner at x = 2.5 - 0.2·√2.
    assert flat[0] == pytest.approx(2.3 - sx, abs=MM)
    assert corner[0] == pytest.approx(2.5 - 0.2 * math.sqrt(2.0) - sx, abs=MM)
    # Beam 5° up hits the square's face x = 2.3 at y = 2 + tan(5°)·(2.3 - sx) < 2.2.
    assert flat[5] == pytest.approx((2.3 - sx) / math.cos(math.radians(5)), abs=MM)


def test_no_hit_is_plus_inf_and_too_close_is_minus_inf() -> None:
    # Prepare: a 1 m lidar in the middle of a 4 m room sees nothing.
    short = LidarConfig(num_beams=360, range_min=0.12, range_max=1.0)

    # Execute
    middle = scan_at((2.0, 2.0, 0.0), lidar=short)
    # Backing onto the wall y = 0: the sensor (32 mm behind the centre) is 73 mm from it.
    touching = scan_at((2.0, 0.105, math.pi / 2))

    # Assert
    assert np.isposinf(middle).all()
    assert touching[180] == -np.inf  # 0.073 m < range_min
    assert touching[0] == pytest.approx(4.0 - 0.073, abs=MM) or touching[0] == np.inf
    assert np.isfinite(touching[90])


def test_other_robots_are_seen_only_in_a_shared_arena() -> None:
    # Prepare
    shared = ArenaConfig(num_robots=2, layout=room(rooms=1))
    apart = ArenaConfig(num_robots=2, layout=room(rooms=2))
    scans = {}
    for name, cfg in (("shared", shared), ("apart", apart)):
        with Arena(cfg) as arena:
            arena.set_episode(0, (1.0, 2.0, 0.0), (3.5, 3.5))
            arena.set_episode(1, (2.0, 2.0, math.pi), (0.5, 0.5))
            scans[name] = arena.observe().ranges

    # Assert: robot 0's sensor at 0.968 sees robot 1's cylinder at 2 - r.
    assert scans["shared"][0, 0] == pytest.approx(2.0 - BURGER_RADIUS_M - 0.968, abs=MM)
    # Robot 1 faces -x and its sensor is at 2.032; robot 0's body ends at 1.105.
    assert scans["shared"][1, 0] == pytest.approx(2.032 - 1.105, abs=MM)
    assert scans["apart"][0, 0] == pytest.approx(4.0 - 0.968, abs=MM)


def test_rplidar_profile_has_720_beams_and_10_m_range() -> None:
    # Execute
    ranges = scan_at((1.0, 2.0, 0.0), lidar=RPLIDAR_A2)

    # Assert
    assert ranges.shape == (720,)
    assert ranges[0] == pytest.approx(3.032, abs=MM)
    # Beam 60 = 30° (0.5° spacing): the wall 3.501 m away, out of the LDS-01's reach.
    assert ranges[60] == pytest.approx(3.032 / math.cos(math.radians(30)), abs=MM)
    assert np.isfinite(ranges).all()  # a closed 4 m room is always within 10 m


def test_noise_is_gaussian_and_seeded() -> None:
    # Prepare
    noisy = LidarConfig(noise_std=0.01)

    def scans(seed: int) -> np.ndarray:
        with Arena(ArenaConfig(num_robots=1, layout=room(), lidar=noisy, seed=seed)) as arena:
            arena.set_episode(0, (1.0, 2.0, 0.0), (3.5, 3.5))
            return np.stack([arena.observe().ranges[0] for _ in range(20)])

    clean = scan_at((1.0, 2.0, 0.0))

    # Execute
    a, b, c = scans(1), scans(1), scans(2)

    # Assert
    finite = np.isfinite(clean)  # beams beyond range_max stay +inf, noise or not
    assert np.isposinf(a[:, ~finite]).all()
    inside = clean < 3.4  # noise may push a hit near 3.5 m out of range (then +inf)
    error = (a[:, inside] - clean[inside]).ravel()
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)
    assert abs(error.mean()) < 0.001
    assert error.std() == pytest.approx(0.01, rel=0.1)


def test_bad_lidar_configs_are_rejected() -> None:
    with pytest.raises(ValueError, match="num_beams"):
        LidarConfig(num_beams=0)
    with pytest.raises(ValueError, match="range_min < range_max"):
        LidarConfig(range_min=4.0, range_max=3.5)
    with pytest.raises(ValueError, match="noise_std"):
        LidarConfig(noise_std=-1.0)
