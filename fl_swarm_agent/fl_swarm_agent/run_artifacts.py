"""One robot's files in a run directory, the same for the agent node and the in-process runner.

``<run_dir>/robot_<i>/``:

- ``episodes.csv`` and ``communication.csv`` (:mod:`fl_swarm_agent.run_log`), flushed per row;
- ``checkpoints/robot_<i>_ep<E>_step<S>/`` (:func:`fl_swarm_agent.robot.save_controller`) and
  ``checkpoints/latest`` naming the newest one;
- after a resume, ``episodes.lost.csv`` and ``communication.lost.csv``: the rows logged after
  the checkpoint it resumed from (the episodes and transfers the restart lost and redoes), so
  the two logs above hold each episode and transfer once, in the order of the resumed run;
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
    RecordT,
    TransferRecord,
    read_records,
)

LATEST = "latest"
LOST_SUFFIX = ".lost.csv"
"""``episodes.csv`` → ``episodes.lost.csv``: rows a resume moved out of a log."""


def robot_dir(run_dir: Path, robot_id: int) -> Path:
    return run_dir / f"robot_{robot_id}"


def latest_checkpoint(run_dir: Path, robot_id: int) -> Path | None:
    """The checkpoint ``checkpoints/latest`` names, if it is there (readable while the robot's
    process writes: the pointer is replaced atomically after its checkpoint is complete)."""
    checkpoints = robot_dir(run_dir, robot_id) / "checkpoints"
    pointer = checkpoints / LATEST
    if not pointer.is_file():
        return None
    path = checkpoints / pointer.read_text().strip()
    return path if path.is_dir() else None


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
        return latest_checkpoint(self.directory.parent, self.robot_id)

    def load_controller(self, controller: RobotController, path: Path) -> None:
        """Resume ``controller`` from the checkpoint ``path`` and cut the logs back to it.

        The rows logged after the checkpoint (episodes and transfers a ``kill -9`` lost, which
        the robot plays again) move to ``*.lost.csv``, and so does nothing of a row the kill
        tore (it would swallow the next row written).
        """
        load_controller(controller, path)
        self.cut_back_to(controller)

    def cut_back_to(self, controller: RobotController) -> None:
        """Cut the logs back to what a restored ``controller`` has done (see
        :meth:`load_controller`): its episodes and its ledger's transfers, in that order."""
        # What the restored ledger holds was logged before the restart, row for row.
        self._ledger_rows_logged = len(controller.ledger.rows())
        self._episodes = _cut_back(self._episodes, EpisodeRecord, controller.episodes_done)
        self._transfers = _cut_back(self._transfers, TransferRecord, self._ledger_rows_logged)

    def close(self) -> None:
        self._episodes.close()
        self._transfers.close()
        if self._writer is not None:
            self._writer.close()


def _cut_back(log: CsvLog[RecordT], record_type: type[RecordT], keep: int) -> CsvLog[RecordT]:
    """Keep the first ``keep`` whole records of ``log``'s file, move the others to the
    ``*.lost.csv`` beside it, drop a torn row; returns the log reopened for appending."""
    path = log.path
    log.close()
    records = list(read_records(path, record_type))
    if records[keep:]:
        with CsvLog(path.with_name(path.stem + LOST_SUFFIX), record_type) as lost:
            for record in records[keep:]:
                lost.write(record)
    temporary = path.with_name(path.name + ".tmp")
    temporary.unlink(missing_ok=True)
    with CsvLog(temporary, record_type) as kept:
        for record in records[:keep]:
            kept.write(record)
    os.replace(temporary, path)
    return CsvLog(path, record_type)
