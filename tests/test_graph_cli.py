"""``fl-swarm train``'s command line: options reach the run's configuration, and ``--resume``
keeps the configuration the run was trained with. Pure: nothing is started."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from fl_swarm_bringup import cli
from fl_swarm_bringup.run_config import (
    CONFIG_YAML,
    LaunchError,
    RunConfig,
    prepare_run_dir,
    resolve_config,
    resolve_resumed_config,
)


def resolve(*argv: str) -> RunConfig:
    return resolve_config(cli.build_parser().parse_args(["train", *argv]))


def test_train_options_reach_the_resolved_config(tmp_path):
    # Prepare: a config file that sets every option to something else.
    config = tmp_path / "run.yaml"
    config.write_text(
        yaml.safe_dump(
            {
                "federated": {
                    "strategy": "iddpg",
                    "soft_update_tau": 0.9,
                    "sync_period": 7,
                    "budget_bytes": 5,
                    "encoding": "int8",
                }
            }
        )
    )
    # Execute
    run = resolve(
        "--config", str(config), "--strategy", "seddpg", "--tau", "0.25",
        "--sync-period", "3", "--budget-mb", "1.5", "--encoding", "float16",
        "--robots", "3", "--episodes", "9", "--steps", "64", "--seed", "11",
        "--runs-dir", str(tmp_path), "--name", "options",
    )  # fmt: skip
    # Assert: the command line wins over the file; --budget-mb is in bytes.
    federated, training = run.learning.federated, run.learning.training
    assert federated.strategy == "seddpg"
    assert federated.soft_update_tau == 0.25
    assert federated.sync_period == 3
    assert federated.budget_bytes == 1_500_000
    assert federated.encoding == "float16"
    assert (training.num_robots, training.episodes, training.steps_per_episode) == (3, 9, 64)
    assert run.learning.seed == 11 and run.sim.seed == 11 and run.sim.num_robots == 3
    assert run.run_dir == tmp_path / "options"
    # --set comes last: it beats the shortcut.
    last = resolve("--tau", "0.25", "--set", "federated.soft_update_tau=0.5")
    assert last.learning.federated.soft_update_tau == 0.5


def saved_run(tmp_path: Path) -> tuple[RunConfig, str]:
    """A run directory as `fl-swarm train` leaves it, trained with non-default options."""
    run = resolve(
        "--tau", "0.25", "--robots", "2", "--set", "ddpg.batch_size=16",
        "--set", "sim.layout=eval_real_4x3", "--runs-dir", str(tmp_path), "--name", "r",
    )  # fmt: skip
    prepare_run_dir(run, resume=False)
    return run, (run.run_dir / CONFIG_YAML).read_text()


def resumed(tmp_path: Path, *argv: str) -> RunConfig:
    args = ["train", "--resume", "--runs-dir", str(tmp_path), "--name", "r", *argv]
    return resolve_resumed_config(cli.build_parser().parse_args(args))


def test_resume_keeps_the_saved_config(tmp_path):
    saved, text = saved_run(tmp_path)
    # Without options, or repeating the same ones, a resumed run is the saved one.
    for argv in ((), ("--tau", "0.25", "--robots", "2", "--set", "sim.layout=eval_real_4x3")):
        run = resumed(tmp_path, *argv)
        assert run.learning == saved.learning and run.sim == saved.sim, argv
        prepare_run_dir(run, resume=True)
        assert (saved.run_dir / CONFIG_YAML).read_text() == text


def test_resume_refuses_options_that_change_the_saved_config(tmp_path, capsys):
    _, text = saved_run(tmp_path)
    # Execute: the whole command, as typed.
    code = cli.main(
        [
            "train", "--resume", "--runs-dir", str(tmp_path), "--name", "r",
            "--tau", "0.5", "--set", "ddpg.batch_size=8", "--set", "sim.layout=train_4x4",
        ]
    )  # fmt: skip
    # Assert: refused before anything started, naming each changed setting; config.yaml kept.
    err = capsys.readouterr().err
    assert code == 1
    assert "federated.soft_update_tau: 0.25 -> 0.5" in err
    assert "ddpg.batch_size: 16 -> 8" in err
    assert "sim.layout: 'eval_real_4x3' -> 'train_4x4'" in err
    assert "graph run on ROS_DOMAIN_ID" not in err
    assert (tmp_path / "r" / CONFIG_YAML).read_text() == text


def test_resume_refuses_a_config_file_that_differs_and_a_run_that_is_not_there(tmp_path):
    saved_run(tmp_path)
    other = tmp_path / "other.yaml"
    other.write_text(yaml.safe_dump({"federated": {"soft_update_tau": 0.25}}))
    with pytest.raises(LaunchError, match=r"ddpg\.batch_size: 16 -> "):
        resumed(tmp_path, "--config", str(other), "--robots", "2")
    with pytest.raises(LaunchError, match="not found"):
        resolve_resumed_config(
            cli.build_parser().parse_args(
                ["train", "--resume", "--runs-dir", str(tmp_path), "--name", "nothing"]
            )
        )
    with pytest.raises(LaunchError, match="--name"):
        resolve_resumed_config(cli.build_parser().parse_args(["train", "--resume"]))
