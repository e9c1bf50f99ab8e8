"""Shipping a run directory while it runs (``ray_backend.pack_run``): never a copy whose
committed snapshot is half there."""

from __future__ import annotations

import io
import json
import tarfile
from pathlib import Path

import pytest

from fl_swarm_bringup.experiment import ray_backend
from fl_swarm_bringup.experiment.data import ExperimentError
from fl_swarm_bringup.experiment.ray_backend import pack_run, unpack_run


def _commit(run: Path, name: str, *, whole: bool) -> None:
    step = run / "snapshot" / name
    step.mkdir(parents=True, exist_ok=True)
    (step / "observation.safetensors").write_bytes(b"x")
    if whole:
        (step / "swarm.json").write_text("{}")
    (run / "snapshot" / "latest.json").write_text(json.dumps({"snapshot": name}))


def _names(archive: bytes) -> set[str]:
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        return set(tar.getnames())


def test_a_whole_snapshot_is_packed_and_unpacked(tmp_path: Path) -> None:
    run = tmp_path / "run"
    (run / "robot_0").mkdir(parents=True)
    (run / "episodes.csv").write_text("a\n")
    (run / "train.lock").write_text("")
    _commit(run, "step_0000010", whole=True)

    archive = pack_run(run)
    unpack_run(archive, tmp_path / "copy")

    assert "snapshot/step_0000010/swarm.json" in _names(archive)
    assert "train.lock" not in _names(archive)
    assert (tmp_path / "copy" / "episodes.csv").read_text() == "a\n"


def test_a_snapshot_caught_half_written_is_packed_again_once_it_is_whole(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # Prepare: latest.json already names a snapshot whose swarm.json is not there yet (what a
    # walk that listed it early and read latest.json late sees); it completes while pack waits.
    run = tmp_path / "run"
    _commit(run, "step_0000020", whole=False)
    waits = []

    def finish_the_snapshot(seconds: float) -> None:
        waits.append(seconds)
        (run / "snapshot" / "step_0000020" / "swarm.json").write_text("{}")

    monkeypatch.setattr(ray_backend.time, "sleep", finish_the_snapshot)

    # Execute
    archive = pack_run(run)

    # Assert
    assert len(waits) == 1
    assert "snapshot/step_0000020/swarm.json" in _names(archive)


def test_a_snapshot_that_stays_half_written_is_refused(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    run = tmp_path / "run"
    _commit(run, "step_0000030", whole=False)
    monkeypatch.setattr(ray_backend.time, "sleep", lambda seconds: None)
    with pytest.raises(ExperimentError, match="latest snapshot stayed incomplete"):
        pack_run(run)
