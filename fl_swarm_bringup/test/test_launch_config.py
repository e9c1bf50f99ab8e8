"""The launch files' arguments as a run and as a robot, without ROS (``launch_config``).

The launch files themselves, started with the real ``ros2 launch``, are tested in
tests/test_launch.py.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from fl_swarm_bringup import cli
from fl_swarm_bringup.launch_config import (
    federated_parameters,
    launch_bool,
    resolve_launch_run,
    robot_identity,
    start_run,
    train_argv,
)
from fl_swarm_bringup.run_config import CONFIG_YAML, LaunchError, resolve_config
from fl_swarm_bringup.run_lock import claim_run, run_holder

PACKAGE = Path(__file__).resolve().parents[1]
MAKE_RUN = PACKAGE / "config" / "make_run.yaml"


def test_launch_arguments_become_the_train_options_of_the_same_names_and_empty_ones_vanish():
    # Prepare
    arguments = {
        "config": "/cfg/run.yaml",
        "robots": "3",
        "strategy": "",
        "episodes": " 5 ",
        "steps": "",
        "seed": "11",
        "run_dir": "/tmp/runs/demo",
    }

    # Execute
    argv = train_argv(arguments)

    # Assert
    assert argv == [
        "train", "--config", "/cfg/run.yaml", "--robots", "3", "--episodes", "5",
        "--seed", "11", "--runs-dir", "/tmp/runs", "--name", "demo",
    ]  # fmt: skip


def test_a_launch_run_is_the_run_fl_swarm_train_resolves_from_the_same_options(tmp_path):
    # Prepare: the same run written as launch arguments and, by hand, as a command line.
    arguments = {
        "config": str(MAKE_RUN),
        "robots": "2",
        "strategy": "seddpg",
        "episodes": "7",
        "steps": "40",
        "seed": "3",
        "run_dir": str(tmp_path / "runs" / "a"),
    }
    by_hand = [
        "train", "--config", str(MAKE_RUN), "--strategy", "seddpg", "--robots", "2",
        "--episodes", "7", "--steps", "40", "--seed", "3",
        "--runs-dir", str(tmp_path / "runs"), "--name", "a",
    ]  # fmt: skip

    # Execute
    launched = resolve_launch_run(arguments)
    expected = resolve_config(cli.build_parser().parse_args(by_hand))

    # Assert: the same learning tree, simulator and run directory.
    assert launched.to_yaml() == expected.to_yaml()
    assert launched.run_dir == expected.run_dir == tmp_path / "runs" / "a"
    assert launched.learning.training.num_robots == 2
    assert launched.learning.federated.strategy == "seddpg"


def test_without_run_dir_the_run_is_named_as_fl_swarm_train_names_it():
    # Execute
    run = resolve_launch_run({"config": str(MAKE_RUN), "seed": "4", "strategy": "iddpg"})

    # Assert: runs/<time>-<strategy>-s<seed> under the current directory.
    assert run.run_dir.parent == Path("runs")
    assert run.run_dir.name.endswith("-iddpg-s4")


def test_an_empty_config_means_the_learning_defaults():
    # Execute
    run = resolve_launch_run({"config": "", "run_dir": "/tmp/x"})

    # Assert: the paper's scale (fl_swarm_agent's defaults), not make_run.yaml's.
    assert (run.learning.training.episodes, run.learning.training.steps_per_episode) == (120, 1024)


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        ({"robots": "two"}, "--robots two"),
        ({"strategy": "fedprox"}, "--strategy fedprox"),
    ],
)
def test_an_argument_fl_swarm_train_would_refuse_is_a_launch_error_naming_it(
    arguments, named, capsys
):
    # Execute
    with pytest.raises(LaunchError) as error:
        resolve_launch_run({"config": str(MAKE_RUN), **arguments})

    # Assert: the launch error names the option; argparse said why just before.
    assert named in str(error.value)
    assert "invalid" in capsys.readouterr().err


def test_start_run_writes_the_config_and_holds_the_run_until_released(tmp_path):
    # Prepare
    run_dir = tmp_path / "run"

    # Execute
    launched = start_run({"config": str(MAKE_RUN), "robots": "2", "run_dir": str(run_dir)})
    holder = run_holder(run_dir)
    launched.claim.release()

    # Assert
    assert holder == os.getpid()
    assert (run_dir / CONFIG_YAML).read_text() == launched.run.to_yaml()
    assert run_holder(run_dir) is None


def test_start_run_refuses_a_run_directory_in_use_or_already_written(tmp_path):
    # Prepare
    busy, written = tmp_path / "busy", tmp_path / "written"
    claim = claim_run(busy)
    written.mkdir()
    (written / "episodes.csv").write_text("old run\n")

    # Execute / Assert
    with pytest.raises(LaunchError, match="being written by process"):
        start_run({"config": str(MAKE_RUN), "run_dir": str(busy)})
    claim.release()
    with pytest.raises(LaunchError, match="exists and is not empty"):
        start_run({"config": str(MAKE_RUN), "run_dir": str(written)})
    assert run_holder(written) is None  # the refused launch let go of it


def test_federated_parameters_carry_the_transport_and_the_keys_absolute_path(tmp_path, monkeypatch):
    # Prepare
    monkeypatch.chdir(tmp_path)
    Path("swarm.key").write_bytes(os.urandom(32))
    Path("swarm.key").chmod(0o600)

    # Execute
    plain = federated_parameters("dds", "")
    keyed = federated_parameters("chunked", "swarm.key")

    # Assert
    assert plain == {"transport": "dds"}
    assert keyed == {"transport": "chunked", "swarm_key_file": str(tmp_path / "swarm.key")}


@pytest.mark.parametrize(
    ("transport", "key", "message"),
    [("radio", "", "transport:='radio'"), ("dds", "/no/such.key", "cannot read swarm key")],
)
def test_a_bad_transport_or_key_is_a_launch_error(transport, key, message):
    with pytest.raises(LaunchError, match=message):
        federated_parameters(transport, key)


@pytest.mark.parametrize(
    ("namespace", "robot_id", "expected"),
    [
        ("robot_2", "", ("/robot_2", 2)),
        ("/robot_3/", "3", ("/robot_3", 3)),
        ("tb2_left", "4", ("/tb2_left", 4)),
    ],
)
def test_a_robots_namespace_and_id_come_from_each_other(namespace, robot_id, expected):
    assert robot_identity(namespace, robot_id) == expected


@pytest.mark.parametrize(
    ("namespace", "robot_id", "message"),
    [
        ("robot_1", "2", "disagree"),
        ("tb2_left", "", "give robot_id"),
        ("robot_0", "-1", ">= 0"),
        ("robot_0", "zero", "must be an integer"),
        ("", "0", "must not be empty"),
    ],
)
def test_a_robot_identity_that_cannot_be_right_is_refused(namespace, robot_id, message):
    with pytest.raises(LaunchError, match=message):
        robot_identity(namespace, robot_id)


def test_launch_booleans_read_as_launch_reads_them_and_anything_else_is_refused():
    assert [launch_bool("x", v) for v in ("true", "True", "1", "false", "0", "")] == [
        True, True, True, False, False, False,
    ]  # fmt: skip
    with pytest.raises(LaunchError, match="kobuki:='maybe'"):
        launch_bool("kobuki", "maybe")
