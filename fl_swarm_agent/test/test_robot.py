"""The robot's episode cycle, driven by hand-made scans and poses."""

import math

import numpy as np
import pytest

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.observation import ScanGeometry
from fl_swarm_agent.robot import Phase, RobotController
from fl_swarm_msgs_py.wire import GlobalModel, ModelUpload, RoundStatus

GEOMETRY = ScanGeometry(
    angle_min=0.0, angle_increment=2 * math.pi / 360, range_min=0.12, range_max=3.5
)
OPEN_SPACE = np.full(360, np.inf, dtype=np.float32)


def small_config(*extra: str) -> AgentConfig:
    return apply_overrides(
        AgentConfig(),
        [
            "network.hidden_sizes=[16,16]",
            "ddpg.batch_size=8",
            "ddpg.learning_starts=8",
            "training.steps_per_episode=20",
            "training.episodes=3",
            "training.num_robots=2",
            "federated.min_participants=2",
            "federated.budget_bytes=0",
            "federated.round_timeout_s=5.0",
            *extra,
        ],
    )


class FakeClock:
    """Wall time the test moves by hand (only the sync patience reads it)."""

    def __init__(self):
        self.now = 0.0

    def __call__(self):
        return self.now


def controller(*extra: str, mode="train") -> tuple[RobotController, FakeClock]:
    clock = FakeClock()
    return RobotController(0, small_config(*extra), mode=mode, clock=clock), clock


def drive(robot, poses, ranges=OPEN_SPACE, goal=(2.0, 0.0), t0=0.0):
    decisions = []
    for k, pose in enumerate(poses):
        decisions.append(robot.on_observation(ranges, GEOMETRY, pose, goal, t0 + 0.1 * k))
    return decisions


def test_reaching_the_goal_ends_the_episode_with_the_goal_reward():
    robot, _ = controller("federated.strategy=iddpg")
    decisions = drive(robot, [(1.5, 0.0, 0.0), (1.7, 0.0, 0.0), (1.9, 0.0, 0.0)])
    record = decisions[-1].episode
    assert record is not None and record.outcome == "goal" and record.steps == 2
    # r_p = 4 * (0.5 - 0.1) over two steps, plus R_g = 100; no obstacle in range.
    assert record.reward == pytest.approx(100.0 + 4.0 * 0.4)
    assert decisions[-1].command == (0.0, 0.0)
    assert robot.agent.replay.done[1] == 1.0
    assert robot.phase is Phase.AWAITING_RESET
    assert robot.on_observation(OPEN_SPACE, GEOMETRY, (0, 0, 0), (2, 0), 1.0).reset_requested


def test_a_near_obstacle_is_a_collision_and_terminal():
    robot, _ = controller("federated.strategy=iddpg")
    wall = OPEN_SPACE.copy()
    wall[0] = 0.125  # below collision_distance 0.13
    robot.on_observation(OPEN_SPACE, GEOMETRY, (0.0, 0.0, 0.0), (2.0, 0.0), 0.0)
    decision = robot.on_observation(wall, GEOMETRY, (0.01, 0.0, 0.0), (2.0, 0.0), 0.1)
    assert decision.episode.outcome == "collision"
    assert decision.episode.reward < -100.0  # R_c plus the approaching penalty
    assert robot.agent.replay.done[0] == 1.0


def test_the_time_limit_truncates_without_a_terminal_flag():
    robot, _ = controller("federated.strategy=iddpg")
    decisions = drive(robot, [(0.0, 0.0, 0.0)] * 21)
    assert decisions[-1].episode.outcome == "timeout"
    assert decisions[-1].episode.steps == 20
    assert robot.agent.replay.done[:20].sum() == 0
    assert robot.agent.replay.truncated[19] == 1.0


def test_flddpg_waits_for_the_global_model_then_resets():
    robot, _ = controller("federated.strategy=flddpg", "federated.soft_update_tau=0.0")
    decisions = drive(robot, [(0.0, 0.0, 0.0)] * 21)
    (upload,) = decisions[-1].outgoing
    assert isinstance(upload, ModelUpload) and upload.round == 1
    # Waiting: zero commands, nothing learnt, no reset yet.
    steps_before = robot.agent.steps
    waiting = drive(robot, [(0.0, 0.0, 0.0)] * 3)
    assert all(d.command == (0.0, 0.0) and not d.reset_requested for d in waiting)
    assert robot.agent.steps == steps_before
    # A hard (τ = 0) global model replaces the weights; then the robot asks for a reset.
    average = {k: np.full_like(v, 0.5) for k, v in upload.tensors.items()}
    model = GlobalModel(round=1, strategy="flddpg", tensors=average, contributors=(0, 1))
    assert robot.on_download(model)
    assert all(np.all(v == 0.5) for v in robot.agent.get_weights().values())
    assert robot.on_observation(OPEN_SPACE, GEOMETRY, (0, 0, 0), (2, 0), 9.0).reset_requested


def test_a_round_closed_without_this_robot_releases_it():
    robot, _ = controller("federated.strategy=flddpg")
    drive(robot, [(0.0, 0.0, 0.0)] * 21)
    assert robot.phase is Phase.AWAITING_SYNC
    robot.on_download(RoundStatus(round=1, state="aggregated", expected=(0, 1), received=(1,)))
    assert robot.phase is Phase.AWAITING_RESET


def test_a_lost_round_is_given_up_after_the_patience():
    robot, clock = controller("federated.strategy=flddpg")
    drive(robot, [(0.0, 0.0, 0.0)] * 21)
    clock.now = 9.0  # < 2 × round_timeout_s
    drive(robot, [(0.0, 0.0, 0.0)])
    assert robot.phase is Phase.AWAITING_SYNC
    clock.now = 10.5
    (decision,) = drive(robot, [(0.0, 0.0, 0.0)])
    assert decision.reset_requested and robot.sync_timeouts == 1


def test_eval_mode_neither_learns_nor_uploads_and_finishes():
    robot, _ = controller("federated.strategy=flddpg", mode="eval")
    for _ in range(3):
        decisions = drive(robot, [(0.0, 0.0, 0.0)] * 21)
        assert decisions[-1].outgoing == []
        if robot.phase is not Phase.FINISHED:
            assert robot.on_observation(OPEN_SPACE, GEOMETRY, (0, 0, 0), (2, 0), 0).reset_requested
    assert robot.phase is Phase.FINISHED
    assert robot.agent.steps == 0 and len(robot.agent.replay) == 0


def test_a_saved_controller_resumes_with_identical_decisions(tmp_path):
    from fl_swarm_agent.robot import load_controller, save_controller

    # Prepare: one robot through an episode and its round; save it between episodes.
    robot, _ = controller("federated.strategy=flddpg", "federated.soft_update_tau=0.5")
    drive(robot, [(0.1 * k, 0.0, 0.0) for k in range(21)])
    upload = robot.strategy.last_sent_round
    model = GlobalModel(
        round=upload,
        strategy="flddpg",
        tensors={k: v * 0.5 for k, v in robot.agent.get_weights().items()},
        contributors=(0, 1),
    )
    assert robot.on_download(model)
    save_controller(robot, tmp_path / "ckpt")
    resumed, _ = controller("federated.strategy=flddpg", "federated.soft_update_tau=0.5")
    load_controller(resumed, tmp_path / "ckpt")
    # Execute: both continue with the same observations.
    poses = [(0.05 * k, 0.01 * k, 0.02 * k) for k in range(25)]
    original = drive(robot, poses, t0=5.0)
    again = drive(resumed, poses, t0=5.0)
    # Assert
    assert [d.command for d in original] == [d.command for d in again]
    assert resumed.episodes_done == robot.episodes_done == 2
    assert resumed.ledger.spent() == robot.ledger.spent() > 0
    assert resumed.strategy.last_sent_round == robot.strategy.last_sent_round == 2
    assert resumed.phase is robot.phase is Phase.AWAITING_SYNC
    for name, value in robot.agent.get_weights().items():
        assert np.array_equal(value, resumed.agent.get_weights()[name])


def test_a_resumed_controller_remembers_the_rounds_closed_without_it(tmp_path):
    from fl_swarm_agent.robot import load_controller, save_controller

    # Prepare: a slow robot hears rounds 1 and 2 close without it during its first episode, so
    # its round-1 upload is over at once; it is saved between episodes.
    robot, _ = controller("federated.strategy=flddpg")
    for round_ in (1, 2):
        status = RoundStatus(round=round_, state="aggregated", expected=(0, 1), received=(1,))
        robot.on_download(status)
    drive(robot, [(0.0, 0.0, 0.0)] * 21)
    assert robot.phase is Phase.AWAITING_RESET and robot.strategy.last_sent_round == 1
    save_controller(robot, tmp_path / "ckpt")
    resumed, _ = controller("federated.strategy=flddpg")
    load_controller(resumed, tmp_path / "ckpt")
    # Execute: both play their next episode and upload to round 2, closed already.
    for each in (robot, resumed):
        assert each.on_observation(OPEN_SPACE, GEOMETRY, (0, 0, 0), (2, 0), 5.0).reset_requested
        drive(each, [(0.0, 0.0, 0.0)] * 21, t0=5.1)
    # Assert: neither waits for a download that will not come.
    assert resumed.strategy.last_sent_round == robot.strategy.last_sent_round == 2
    assert resumed.phase is robot.phase is Phase.AWAITING_RESET


def test_a_round_announced_closed_without_this_robot_is_not_waited_for():
    robot, _ = controller("federated.strategy=flddpg")
    robot.on_download(RoundStatus(round=1, state="aggregated", expected=(0, 1), received=(1,)))
    drive(robot, [(0.0, 0.0, 0.0)] * 21)
    assert robot.phase is Phase.AWAITING_RESET and robot.sync_timeouts == 0


def test_a_finished_robot_stays_finished_after_giving_up_its_last_round():
    robot, clock = controller("federated.strategy=flddpg", "training.episodes=1")
    drive(robot, [(0.0, 0.0, 0.0)] * 21)
    assert robot.phase is Phase.AWAITING_SYNC
    clock.now = 100.0  # far past the patience
    decisions = drive(robot, [(0.0, 0.0, 0.0)] * 30)
    assert robot.phase is Phase.FINISHED and robot.episodes_done == 1
    assert all(d.episode is None and d.command == (0.0, 0.0) for d in decisions)
