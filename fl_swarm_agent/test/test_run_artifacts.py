"""A robot's run files across a restart: the logs agree with the checkpoint it resumes from."""

import numpy as np

from fl_swarm_agent.budget import model_tensors
from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.robot import RobotController
from fl_swarm_agent.run_artifacts import RobotRunFiles, robot_dir
from fl_swarm_agent.run_log import (
    COMMUNICATION_CSV,
    EPISODES_CSV,
    EpisodeRecord,
    TransferRecord,
    read_records,
)
from fl_swarm_msgs_py.wire import ModelUpload

CONFIG: AgentConfig = apply_overrides(
    AgentConfig(), ["network.hidden_sizes=[8,8]", "federated.budget_bytes=0"]
)


def episode(index: int, reward: float) -> EpisodeRecord:
    return EpisodeRecord(0, index, reward, 10, "timeout", 1.0, 2.0, 0, 0)


def upload(round_: int) -> ModelUpload:
    tensors = {n: np.zeros(a.shape, np.float32) for n, a in model_tensors(CONFIG).items()}
    return ModelUpload(
        robot_id=0, round=round_, strategy="flddpg", tensors=tensors, num_samples=1, metrics={}
    )


def play(files: RobotRunFiles, controller: RobotController, index: int, reward: float) -> None:
    """What the node logs for one episode: its record, then its upload of the next round."""
    files.log_episode(episode(index, reward), None)
    controller.ledger.charge(0, "up", "flddpg", upload(index + 1))
    files.log_transfers(controller, 1.0)
    controller.episodes_done = index + 1


def test_a_resumed_robot_logs_each_episode_and_transfer_once(tmp_path):
    # Prepare: episode 0 and its upload, a checkpoint, then episode 1 and its upload, a row
    # torn by the kill, and no checkpoint.
    first = RobotController(0, CONFIG, clock=lambda: 0.0)
    files = RobotRunFiles(tmp_path, 0, tensorboard=False)
    play(files, first, 0, -1.0)
    files.save_controller(first)
    play(files, first, 1, -2.0)
    files.close()
    directory = robot_dir(tmp_path, 0)
    with open(directory / EPISODES_CSV, "a") as log:
        log.write("0,2,-3.0,1")

    # Execute: a new process resumes from the checkpoint and plays episode 1 again.
    second = RobotController(0, CONFIG, clock=lambda: 0.0)
    files = RobotRunFiles(tmp_path, 0, tensorboard=False)
    checkpoint = files.latest_checkpoint()
    assert checkpoint is not None
    files.load_controller(second, checkpoint)
    play(files, second, 1, -5.0)
    files.close()

    # Assert: the logs hold the checkpoint's history and then the redone episode, once each;
    # what the restart lost is kept beside them.
    episodes = list(read_records(directory / EPISODES_CSV, EpisodeRecord))
    assert [(e.episode, e.reward) for e in episodes] == [(0, -1.0), (1, -5.0)]
    transfers = list(read_records(directory / COMMUNICATION_CSV, TransferRecord))
    assert [(t.direction, t.round) for t in transfers] == [("up", 1), ("up", 2)]
    assert [r["round"] for r in second.ledger.rows()] == [1, 2]
    lost = list(read_records(directory / "episodes.lost.csv", EpisodeRecord))
    assert [(e.episode, e.reward) for e in lost] == [(1, -2.0)]
    lost_transfers = list(read_records(directory / "communication.lost.csv", TransferRecord))
    assert [(t.direction, t.round) for t in lost_transfers] == [("up", 2)]


def test_resuming_from_the_newest_checkpoint_keeps_every_log_row(tmp_path):
    # Prepare
    controller = RobotController(0, CONFIG, clock=lambda: 0.0)
    files = RobotRunFiles(tmp_path, 0, tensorboard=False)
    play(files, controller, 0, -1.0)
    play(files, controller, 1, -2.0)
    files.save_controller(controller)
    files.close()
    # Execute
    files = RobotRunFiles(tmp_path, 0, tensorboard=False)
    checkpoint = files.latest_checkpoint()
    assert checkpoint is not None
    files.load_controller(RobotController(0, CONFIG, clock=lambda: 0.0), checkpoint)
    files.close()
    # Assert
    directory = robot_dir(tmp_path, 0)
    assert [e.episode for e in read_records(directory / EPISODES_CSV, EpisodeRecord)] == [0, 1]
    assert len(list(read_records(directory / COMMUNICATION_CSV, TransferRecord))) == 2
    assert not (directory / "episodes.lost.csv").exists()
    assert not (directory / "communication.lost.csv").exists()
