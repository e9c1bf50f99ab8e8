from __future__ import annotations

import math

import numpy as np
import pytest

from fl_swarm_agent import observation as observation_module
from fl_swarm_agent.config import ObservationConfig, RewardConfig
from fl_swarm_agent.observation import (
    ScanGeometry,
    build_observation,
    goal_polar,
    laser_features,
    laser_features_and_nearest,
    min_valid_range,
    sector_minima,
)
from fl_swarm_agent.reward import StepOutcome, compute_reward, step_outcome

SIM = ScanGeometry(angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12, range_max=3.5)
RPLIDAR = ScanGeometry(
    angle_min=-math.pi, angle_increment=2 * math.pi / 720, range_min=0.2, range_max=10.0
)
CLIP_RANGE = ObservationConfig().clip_range


def _sector_of(angle: float) -> int:
    """Sector index of a direction with the default 24 sectors over [-π, π)."""
    return int(((angle + math.pi) % (2 * math.pi)) // (2 * math.pi / 24))


@pytest.mark.parametrize("geometry", [SIM, RPLIDAR], ids=["360 beams", "720 beams"])
def test_a_single_thin_obstacle_beam_is_kept(geometry: ScanGeometry) -> None:
    # Prepare: free space everywhere, one beam at +50° sees an obstacle at 0.4 m.
    beams = round(2 * math.pi / geometry.angle_increment)
    ranges = np.full(beams, 3.0)
    beam = round((math.radians(50) - geometry.angle_min) / geometry.angle_increment) % beams
    ranges[beam] = 0.4

    # Execute
    features = laser_features(ranges, geometry, ObservationConfig())

    # Assert: exactly that sector reads 1 - 0.4/0.8 = 0.5, the others 0.
    expected = np.zeros(24, dtype=np.float32)
    expected[_sector_of(math.radians(50))] = 0.5
    np.testing.assert_allclose(features, expected, atol=1e-6)


def test_rep117_special_values() -> None:
    # Prepare: 24 beams over the circle, one per sector, starting at -π.
    geometry = ScanGeometry(
        angle_min=-math.pi, angle_increment=2 * math.pi / 24, range_min=0.2, range_max=3.5
    )
    ranges = np.full(24, 0.4)
    ranges[0] = np.inf  # no return → far → 0
    ranges[1] = -np.inf  # too close → 0 m → 1
    ranges[2] = np.nan  # invalid, sector has no other beam → far → 0
    ranges[3] = 0.0  # below range_min: invalid (driver's "no return") → 0
    ranges[4] = 12.0  # above range_max → no return → 0
    ranges[5] = 0.2  # exactly range_min is valid → 0.75

    # Execute
    features = laser_features(ranges, geometry, ObservationConfig())

    # Assert
    np.testing.assert_allclose(features[:6], [0.0, 1.0, 0.0, 0.0, 0.0, 0.75], atol=1e-6)
    np.testing.assert_allclose(features[6:], 0.5, atol=1e-6)
    assert min_valid_range(ranges, geometry) == 0.0


def test_nan_is_ignored_in_the_minimum() -> None:
    geometry = ScanGeometry(
        angle_min=-math.pi, angle_increment=2 * math.pi / 48, range_min=0.1, range_max=3.5
    )
    ranges = np.full(48, 1.0)
    ranges[0], ranges[1] = np.nan, 0.6  # same sector
    assert sector_minima(ranges, geometry)[0] == pytest.approx(0.6)


def test_odd_angle_range_and_clockwise_scan() -> None:
    # Prepare: a 270° scan from -135°, clockwise listed (negative increment, starts at +135°).
    beams = 271
    clockwise = ScanGeometry(
        angle_min=math.radians(135), angle_increment=-math.radians(1), range_min=0.05, range_max=4.0
    )
    ranges = np.full(beams, 2.0)
    ranges[135] = 0.2  # beam 135 points at 0° (straight ahead)

    # Execute
    minima = sector_minima(ranges, clockwise)

    # Assert: straight ahead (0 rad) is the start of sector 12; the 90° behind have no beams.
    assert minima[12] == pytest.approx(0.2)
    behind = [_sector_of(math.radians(a)) for a in (-179, -150, 150, 179)]
    assert all(math.isinf(minima[i]) for i in behind)
    # Beams cover [-135°, +135°] inclusive: sectors 3 ([-135°, -120°)) to 21 ([135°, 150°)).
    assert np.flatnonzero(np.isfinite(minima)).tolist() == list(range(3, 22))


def test_scan_starting_at_zero_maps_back_half_to_negative_angles() -> None:
    ranges = np.full(360, 3.0)
    ranges[270] = 0.3  # 270° = -90° (right side)
    minima = sector_minima(ranges, SIM)
    assert int(np.argmin(minima)) == _sector_of(-math.pi / 2) == 6


def test_goal_polar_and_wrapping() -> None:
    # Execute
    ahead = goal_polar((1.0, 1.0, 0.0), (4.0, 5.0))
    behind_left = goal_polar((0.0, 0.0, -3.0), (-1.0, 0.1))

    # Assert
    assert ahead == pytest.approx((5.0, math.atan2(4, 3)))
    assert behind_left[0] == pytest.approx(math.hypot(1.0, 0.1))
    assert behind_left[1] == pytest.approx(math.atan2(0.1, -1.0) + 3.0 - 2 * math.pi)
    assert -math.pi <= behind_left[1] < math.pi


def test_observation_layout() -> None:
    obs = build_observation(
        np.full(360, 3.0), SIM, (0.0, 0.0, math.pi / 2), (0.0, 2.0), ObservationConfig()
    )
    assert obs.shape == (26,) and obs.dtype == np.float32
    np.testing.assert_allclose(obs[24:], [2.0, 0.0], atol=1e-6)


def test_reward_free_space_approaching() -> None:
    # Prepare: 5 cm closer, nothing within 0.8 m.
    laser = np.zeros(24)

    # Execute
    terms = compute_reward(
        previous_goal_distance=1.00,
        goal_distance=0.95,
        laser=laser,
        outcome=StepOutcome(False, False),
        config=RewardConfig(),
        clip_range=CLIP_RANGE,
    )

    # Assert: r_p = 4.0 × 0.05 = 0.2, no other term.
    assert terms.progress == pytest.approx(0.2)
    assert (terms.goal, terms.collision, terms.approach) == (0.0, 0.0, 0.0)
    assert terms.total == pytest.approx(0.2)


def test_reward_moving_away_near_an_obstacle() -> None:
    # Prepare: 2.5 cm farther; nearest sector reads 0.5 (obstacle at 0.4 m).
    laser = np.zeros(24)
    laser[3] = 0.5
    laser[4] = 0.25

    # Execute
    terms = compute_reward(
        previous_goal_distance=1.0,
        goal_distance=1.025,
        laser=laser,
        outcome=StepOutcome(False, False),
        config=RewardConfig(),
        clip_range=CLIP_RANGE,
    )

    # Assert: r_p = -4 × 0.025 = -0.1; r_a = -exp(0.5 log 2) = -√2.
    assert terms.progress == pytest.approx(-0.1)
    assert terms.approach == pytest.approx(-math.sqrt(2.0))
    assert terms.total == pytest.approx(-0.1 - math.sqrt(2.0))


def test_approach_scale_multiplies_only_the_approach_penalty() -> None:
    laser = np.zeros(24)
    laser[7] = 1.0  # touching: the paper's -exp(log 2) = -2

    terms = compute_reward(
        previous_goal_distance=1.0,
        goal_distance=0.975,
        laser=laser,
        outcome=StepOutcome(False, False),
        config=RewardConfig(approach_scale=0.1),
        clip_range=CLIP_RANGE,
    )

    assert terms.approach == pytest.approx(-0.2)
    assert terms.progress == pytest.approx(0.1)


def test_reward_goal_and_collision_terms() -> None:
    config = RewardConfig()
    touching = np.zeros(24)
    touching[0] = 1.0
    goal = compute_reward(
        previous_goal_distance=0.25,
        goal_distance=0.15,
        laser=np.zeros(24),
        outcome=step_outcome(0.15, 2.0, config),
        config=config,
        clip_range=CLIP_RANGE,
    )
    crash = compute_reward(
        previous_goal_distance=1.0,
        goal_distance=1.0,
        laser=touching,
        outcome=step_outcome(1.0, 0.1, config),
        config=config,
        clip_range=CLIP_RANGE,
    )
    assert goal.total == pytest.approx(100.0 + 0.4)
    assert crash.total == pytest.approx(-100.0 - 2.0)
    assert step_outcome(0.15, 2.0, config).terminated and step_outcome(1.0, 0.1, config).terminated
    assert not step_outcome(0.25, 0.2, config).terminated


@pytest.mark.parametrize("nearest_m", [0.15, 0.4, 0.79, 0.81, 2.0, 3.4])
def test_a_shorter_approach_range_penalises_as_the_paper_does_within_its_reach(nearest_m) -> None:
    # Prepare: one obstacle at nearest_m, seen by a 3.5 m observation and by the paper's 0.8 m.
    config = ObservationConfig(clip_range=3.5)
    wide = laser_features(np.full(360, nearest_m), SIM, config)
    paper = laser_features(np.full(360, nearest_m), SIM, ObservationConfig())

    def approach(laser, clip_range, reward_config):
        return compute_reward(
            previous_goal_distance=1.0,
            goal_distance=1.0,
            laser=laser,
            outcome=StepOutcome(False, False),
            config=reward_config,
            clip_range=clip_range,
        ).approach

    # Execute
    seeing_far = approach(wide, 3.5, RewardConfig(approach_range=CLIP_RANGE))
    as_paper = approach(paper, CLIP_RANGE, RewardConfig())
    unlimited = approach(wide, 3.5, RewardConfig())

    # Assert: the same r_a as the paper's; without approach_range it reaches 3.5 m.
    assert seeing_far == pytest.approx(as_paper, abs=1e-6)
    assert (seeing_far < 0) == (nearest_m < CLIP_RANGE)
    assert unlimited < 0


def test_an_approach_range_beyond_the_observation_is_refused() -> None:
    from fl_swarm_agent.config import AgentConfig, ConfigError, apply_overrides

    with pytest.raises(ConfigError, match=r"reward\.approach_range"):
        apply_overrides(AgentConfig(), ["reward.approach_range=1.5"])
    config = apply_overrides(
        AgentConfig(), ["observation.clip_range=3.5", "reward.approach_range=0.8"]
    )
    assert config.reward.approach_range == 0.8


def _reference_sector_minima(
    ranges: np.ndarray, geometry: ScanGeometry, sectors: int, start: float, end: float
) -> np.ndarray:
    """The obvious, slow definition: each valid beam into its sector, the minimum per sector."""
    minima = np.full(sectors, np.inf)
    for i, value in enumerate(ranges.astype(np.float64)):
        if math.isnan(value) or (math.isfinite(value) and value < geometry.range_min):
            continue  # invalid: ignored
        value = 0.0 if value == -math.inf else value
        value = math.inf if value > geometry.range_max else value
        angle = geometry.angle_min + i * geometry.angle_increment
        k = math.floor(((angle - start) % (2 * math.pi)) / ((end - start) / sectors))
        if 0 <= k < sectors:
            minima[k] = min(minima[k], value)
    return minima


def test_the_fast_sector_path_equals_the_definition_on_random_scans(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    cleanings = []
    clean = observation_module.clean_ranges
    monkeypatch.setattr(
        observation_module, "clean_ranges", lambda *a: cleanings.append(1) or clean(*a)
    )
    rng = np.random.default_rng(11)
    trials, uncleaned = 300, 0
    for trial in range(trials):
        beams = int(rng.integers(1, 400))
        increment = float(rng.choice([1.0, -1.0])) * 2 * math.pi / beams * rng.uniform(0.3, 1.0)
        geometry = ScanGeometry(
            float(rng.uniform(-4, 4)), increment, rng.uniform(0, 0.3), rng.uniform(1, 5)
        )
        # Half the scans hold no reading below range_min: the path that needs no cleaning.
        valid_only = trial % 2 == 1
        low = geometry.range_min if valid_only else -0.5
        ranges = rng.uniform(low, 6.0, size=beams).astype(np.float32)
        for special in (np.inf, np.nan) if valid_only else (np.inf, -np.inf, np.nan, 0.0):
            ranges[rng.random(beams) < 0.05] = special
        if trial % 3 == 0:  # a full circle of sectors, as the paper's observation has
            start, end = -math.pi, math.pi
        else:
            start = float(rng.uniform(-math.pi, 0.0))
            end = start + float(rng.uniform(0.5, 2 * math.pi))
        config = ObservationConfig(
            num_sectors=int(rng.integers(1, 40)),
            sector_angle_min=start,
            sector_angle_max=end,
            clip_range=float(rng.choice([0.8, 6.0])),  # also beyond range_max
        )
        expected = _reference_sector_minima(ranges, geometry, config.num_sectors, start, end)
        cleaned_before = len(cleanings)
        features, nearest = laser_features_and_nearest(ranges, geometry, config)
        uncleaned += len(cleanings) == cleaned_before
        np.testing.assert_allclose(
            sector_minima(
                ranges,
                geometry,
                num_sectors=config.num_sectors,
                sector_angle_min=start,
                sector_angle_max=end,
            ),
            expected,
            rtol=0,
            atol=1e-12,
        )
        clipped = np.minimum(expected, config.clip_range)
        np.testing.assert_array_equal(
            features, (1.0 - clipped / config.clip_range).astype(np.float32)
        )
        assert nearest == min_valid_range(ranges, geometry)
    # A full circle, valid readings only and clip_range within range_max: one trial in twelve.
    assert uncleaned >= trials // 15, "the path that skips cleaning was hardly tested"


def test_the_authors_code_reward_pays_forty_per_metre_a_hundred_at_the_goal_minus_ten_on_a_crash():
    # Prepare: an obstacle in range (the paper's approach term would be active).
    config = RewardConfig(kind="fl4sr_code")
    laser = np.zeros(24)
    laser[3] = 0.5
    moving = StepOutcome(reached_goal=False, collided=False)

    # Execute
    step = compute_reward(
        previous_goal_distance=1.0, goal_distance=0.9, laser=laser, outcome=moving,
        config=config, clip_range=CLIP_RANGE,
    )  # fmt: skip
    goal = compute_reward(
        previous_goal_distance=0.25, goal_distance=0.15, laser=laser,
        outcome=StepOutcome(reached_goal=True, collided=False), config=config,
        clip_range=CLIP_RANGE,
    )  # fmt: skip
    crash = compute_reward(
        previous_goal_distance=1.0, goal_distance=1.02, laser=laser,
        outcome=StepOutcome(reached_goal=False, collided=True), config=config,
        clip_range=CLIP_RANGE,
    )  # fmt: skip

    # Assert: 40·Δd, no approach term; +100 and -10 on the terminal steps.
    assert step.total == pytest.approx(40 * 0.1) and step.approach == 0.0
    assert goal.total == pytest.approx(100 + 40 * 0.1)
    assert crash.total == pytest.approx(-10 - 40 * 0.02)


@pytest.mark.parametrize("kind", ["paper", "fl4sr_code"])
def test_a_step_cost_is_taken_from_every_step_of_either_reward(kind: str) -> None:
    laser = np.zeros(24)
    outcome = StepOutcome(reached_goal=False, collided=False)
    free, costly = (
        compute_reward(
            previous_goal_distance=1.0,
            goal_distance=0.95,
            laser=laser,
            outcome=outcome,
            config=RewardConfig(kind=kind, step_cost=cost),
            clip_range=CLIP_RANGE,
        )
        for cost in (0.0, 0.05)
    )
    assert costly.step == -0.05 and free.step == 0.0
    assert costly.total == pytest.approx(free.total - 0.05)
