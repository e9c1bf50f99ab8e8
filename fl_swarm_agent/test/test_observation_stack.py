"""What the policy sees beyond the paper's observation: a short history of sector scans and the
previous command (``observation.history``, ``observation.previous_action``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fl_swarm_agent.config import AgentConfig, ConfigError, ObservationConfig, apply_overrides
from fl_swarm_agent.navigation import check_policy_size
from fl_swarm_agent.observation import ObservationStack, ScanGeometry
from fl_swarm_agent.robot import RobotController

GEOMETRY = ScanGeometry(
    angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12, range_max=3.5
)


def task(value: float, distance: float = 1.5, angle: float = 0.25) -> np.ndarray:
    """A task observation whose 24 sectors all read ``value``."""
    return np.array([value] * 24 + [distance, angle], dtype=np.float32)


def test_the_papers_settings_pass_the_task_observation_through() -> None:
    stack = ObservationStack(ObservationConfig(), action_dim=2)
    first, second = task(0.1), task(0.2)
    assert stack.start(first) is first
    assert stack.push(second, np.array([0.1, 0.2])) is second
    assert ObservationConfig().policy_size(2) == 26


def test_history_stacks_the_newest_scan_first_and_starts_from_the_first_scan_repeated() -> None:
    # Prepare: three scans of history and the previous command.
    config = ObservationConfig(history=3, previous_action=True)
    stack = ObservationStack(config, action_dim=2)

    # Execute
    start = stack.start(task(0.1, distance=2.0))
    after_one = stack.push(task(0.2, distance=1.9), np.array([0.2, -0.5]))
    after_two = stack.push(task(0.3, distance=1.8, angle=-0.1), np.array([0.1, 0.4]))

    # Assert: 3 × 24 sectors, goal distance and angle, previous [v, ω].
    assert config.policy_size(2) == 3 * 24 + 2 + 2 == after_two.shape[0]
    assert after_two.dtype == np.float32
    sectors = start[:72].reshape(3, 24)
    assert np.all(sectors == np.float32(0.1))
    assert list(start[72:]) == [2.0, np.float32(0.25), 0.0, 0.0]  # standing at the start
    assert [float(row[0]) for row in after_one[:72].reshape(3, 24)] == pytest.approx(
        [0.2, 0.1, 0.1]
    )
    assert [float(row[0]) for row in after_two[:72].reshape(3, 24)] == pytest.approx(
        [0.3, 0.2, 0.1]
    )
    assert after_two[72:].tolist() == pytest.approx([1.8, -0.1, 0.1, 0.4])
    assert after_one[72:].tolist() == pytest.approx([1.9, 0.25, 0.2, -0.5])


def test_the_previous_command_alone_is_appended_after_the_goal() -> None:
    stack = ObservationStack(ObservationConfig(previous_action=True), action_dim=2)
    stack.start(task(0.0))
    observation = stack.push(task(0.5), np.array([0.25, 1.0]))
    assert observation.shape == (28,)
    assert observation[:24].tolist() == [0.5] * 24
    assert observation[24:].tolist() == pytest.approx([1.5, 0.25, 0.25, 1.0])


def test_a_stack_refuses_wrong_shapes_and_a_push_before_a_start() -> None:
    stack = ObservationStack(ObservationConfig(history=2), action_dim=2)
    with pytest.raises(RuntimeError, match="start"):
        stack.push(task(0.1), np.zeros(2))
    with pytest.raises(ValueError, match=r"expected \(26,\)"):
        stack.start(np.zeros(27, dtype=np.float32))
    with_command = ObservationStack(ObservationConfig(previous_action=True), action_dim=2)
    with_command.start(task(0.1))
    with pytest.raises(ValueError, match=r"expected \(2,\)"):
        with_command.push(task(0.1), np.zeros(3))


def test_a_network_that_does_not_take_the_observation_is_refused_with_the_size_it_needs() -> None:
    config = apply_overrides(AgentConfig(), ["observation.history=2"])
    with pytest.raises(ConfigError, match=r"network.obs_dim is 26 .* set network.obs_dim=50"):
        check_policy_size(config)
    with pytest.raises(ConfigError, match=r"network\.obs_dim=50"):
        RobotController(0, config, clock=lambda: 0.0)
    check_policy_size(apply_overrides(config, ["network.obs_dim=50"]))
    with pytest.raises(ConfigError, match=r"observation\.history must be > 0"):
        apply_overrides(AgentConfig(), ["observation.history=0"])


def test_the_robot_learns_from_chained_observations_that_carry_the_command_it_sent() -> None:
    # Prepare: two scans of history and the previous command, 28 + 24 = 52 inputs.
    config = apply_overrides(
        AgentConfig(),
        [
            "observation.history=2",
            "observation.previous_action=true",
            "network.obs_dim=52",
            "network.hidden_sizes=[16,16]",
            "ddpg.learning_starts=1000",
            "federated.strategy=iddpg",
            "training.steps_per_episode=6",
        ],
    )
    robot = RobotController(0, config, clock=lambda: 0.0)
    commands = []

    # Execute: the robot drives along x towards its goal, an obstacle nearing on one beam.
    for k in range(7):
        ranges = np.full(360, np.inf, dtype=np.float32)
        ranges[90] = 0.8 - 0.1 * k
        decision = robot.on_observation(ranges, GEOMETRY, (0.05 * k, 0.0, 0.0), (3.0, 0.0), k / 10)
        commands.append(decision.command)

    # Assert: six transitions; each one's next observation is the following one's observation,
    # carries the command sent at that step, and holds the scan before it as its older half.
    replay = robot.agent.replay
    assert len(replay) == 6 and replay.obs.shape[1] == 52
    for k in range(6):
        obs, next_obs = replay.obs[k], replay.next_obs[k]
        assert next_obs[-2:].tolist() == pytest.approx(list(commands[k]))
        assert replay.action[k].tolist() == pytest.approx(list(commands[k]))
        assert np.array_equal(next_obs[24:48], obs[:24])
        if k < 5:
            assert np.array_equal(next_obs, replay.obs[k + 1])
    assert replay.obs[0][-2:].tolist() == [0.0, 0.0]
    assert np.array_equal(replay.obs[0][:24], replay.obs[0][24:48])
    assert replay.truncated[5] == 1.0
