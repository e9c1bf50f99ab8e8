"""One robot's files in a run directory, the same for the agent node and the in-process runner.

``<run_dir>/robot_<i>/``:

- ``episodes.csv`` and ``communication.csv`` (:mod:`fl_swarm_agent.run_log`), flushed per row;
- ``checkpoints/robot_<i>_ep<E>_step<S>/`` (:func:`fl_swarm_agent.robot.save_controller`) and
  ``checkpoints/latest`` naming the newest one;
- ``tensorboard/``: event files with ``charts/episodic_return``, ``charts/episode_steps``,
  ``losses/critic``, ``losses/actor``, ``comm/bytes_sent``, ``comm/bytes_received``.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

from fl_swarm_agent.checkpoint import checkpoint_name
from fl_swarm_agent.robot import RobotController, load_controller, save_controller
from fl_swarm_agent.run_log import (
    COMMUNICATION_CSV,
    EPISODES_CSV,
    CsvLog,
    EpisodeRecord,
    TransferRecord,
)

LATEST = "latest"


def robot_dir(run_dir: Path, robot_id: int) -> Path:
    return run_dir / f"robot_{robot_id}"


class RobotRunFiles:
    """Writes a robot's logs, checkpoints and TensorBoard events under ``run_dir``."""

    def __init__(self, run_dir: Path, robot_id: int, *, tensorboard: bool = True) -> None:
        self.directory = robot_dir(run_dir, robot_id)
        self.checkpoints = self.directory / "checkpoints"
        self.robot_id = robot_id
        self._episodes = CsvLog(self.directory / EPISODES_CSV, EpisodeRecord)
        self._transfers = CsvLog(self.directory / COMMUNICATION_CSV, TransferRecord)
        self._ledger_rows_logged = 0
        self._writer: Any = None
        if tensorboard:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.directory / "tensorboard"))

    def log_episode(self, record: EpisodeRecord, losses: dict[str, float] | None) -> None:
        self._episodes.write(record)
        if self._writer is not None:
            step = record.episode
            self._writer.add_scalar("charts/episodic_return", record.reward, step)
            self._writer.add_scalar("charts/episode_steps", record.steps, step)
            self._writer.add_scalar("comm/bytes_sent", record.bytes_sent, step)
            self._writer.add_scalar("comm/bytes_received", record.bytes_received, step)
            for name, value in (losses or {}).items():
                self._writer.add_scalar(f"losses/{name}", value, step)
            self._writer.flush()

    def log_transfers(self, controller: RobotController, wall_time_s: float) -> None:
        """Write the ledger rows charged since the last call."""
        rows = controller.ledger.rows()
        for row in rows[self._ledger_rows_logged :]:
            self._transfers.write(
                TransferRecord(
                    wall_time_s=wall_time_s,
                    robot_id=int(str(row["robot_id"])),
                    direction=str(row["direction"]),
                    kind=str(row["kind"]),
                    round=int(str(row["round"])),
                    bytes=int(str(row["bytes"])),
                )
            )
        self._ledger_rows_logged = len(rows)

    def save_controller(self, controller: RobotController) -> Path:
        name = checkpoint_name(self.robot_id, controller.episodes_done, controller.agent.steps)
        path = save_controller(controller, self.checkpoints / name)
        pointer = self.checkpoints / (LATEST + ".tmp")
        pointer.write_text(name + "\n")
        os.replace(pointer, self.checkpoints / LATEST)
        return path

    def latest_checkpoint(self) -> Path | None:
        pointer = self.checkpoints / LATEST
        if not pointer.is_file():
            return None
        path = self.checkpoints / pointer.read_text().strip()
        return path if path.is_dir() else None

    def load_controller(self, controller: RobotController, path: Path) -> None:
        load_controller(controller, path)
        # What the checkpoint's ledger holds was logged before the restart.
        self._ledger_rows_logged = len(controller.ledger.rows())

    def close(self) -> None:
        self._episodes.close()
        self._transfers.close()
        if self._writer is not None:
            self._writer.close()
