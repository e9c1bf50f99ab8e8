"""``fl-swarm export`` and ``fl-swarm demo``: a run's actor as a package with a model card, and
the demo of a package in the unseen arena."""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch

from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.policy_package import load_policy
from fl_swarm_bringup import cli
from fl_swarm_bringup.evaluation import final_policies
from fl_swarm_bringup.policy import (
    MAX_PACKAGE_BYTES,
    best_robot_on_validation,
    policy_function,
    shipped_policy_dir,
)
from fl_swarm_bringup.recording import read_recording
from fl_swarm_bringup.run_config import load_run_config
from fl_swarm_msgs_py import topics

torch.set_num_threads(1)
TINY = [
    "--robots", "2", "--episodes", "1", "--steps", "20",
    "--set", "network.hidden_sizes=[32,32]", "--set", "ddpg.batch_size=16",
    "--set", "ddpg.learning_starts=16", "--set", "ddpg.algorithm=td3",
    "--set", "observation.previous_action=true", "--set", "network.obs_dim=28",
]  # fmt: skip


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    runs = tmp_path_factory.mktemp("runs")
    assert cli.main(["train", "--in-process", *TINY, "--runs-dir", str(runs), "--name", "t"]) == 0
    return runs / "t"


@pytest.fixture(scope="module")
def exported(tiny_run: Path) -> Path:
    out = tiny_run.parent / "policy"
    command = ["export", str(tiny_run), "--robot", "1", "--out", str(out), "--episodes", "1"]
    assert cli.main(command) == 0
    return out


def test_export_writes_the_actor_evaluates_it_and_writes_its_card(
    tiny_run: Path, exported: Path
) -> None:
    # Execute
    package = load_policy(exported)

    # Assert: robot 1's actor exactly, small, and a card made of the evaluation's numbers.
    learning, _ = load_run_config(tiny_run / "config.yaml")
    agent = DDPGAgent(learning, robot_id=1)
    agent.load(str(final_policies(tiny_run, 2)[1]), restore_global_rng=False)
    obs = np.random.default_rng(1).uniform(size=28).astype(np.float32)
    assert np.array_equal(policy_function(package)(obs), agent.policy(obs))
    assert package.learning == learning
    card = json.loads((exported / "card.json").read_text())
    evaluation = json.loads((exported / "evaluation.json").read_text())
    assert card["robot"] == 1 and card["algorithm"] == "td3" and card["package_bytes"] < 100_000
    assert set(card["test"]) == {"train_4x4", "eval_real_4x3-solo", "eval_real_4x3-swarm"}
    for key, entry in card["test"].items():
        assert entry["success_rate"] == evaluation["layouts"][key]["success_rate"]
    assert evaluation["episode_set"] == "test"
    text = (exported / "MODEL_CARD.md").read_text()
    assert "fl-swarm export" in text and "| eval_real_4x3-swarm |" in text
    assert f"--config {tiny_run / 'config.yaml'}" in card["training_command"]


def test_the_demo_runs_a_package_in_the_unseen_arena_with_every_robot(
    exported: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    capsys.readouterr()

    demo = ["demo", "--policy", str(exported), "--episodes", "1", "--out", str(tmp_path)]
    code = cli.main([*demo, "--record"])

    printed = capsys.readouterr().out
    assert code == 0
    assert "episodes reached the goal" in printed and "2 robots at once" in printed
    assert (tmp_path / "eval_eval_real_4x3-swarm.gif").stat().st_size > 0
    assert (tmp_path / "eval_eval_real_4x3-swarm.png").stat().st_size > 0
    results = json.loads((tmp_path / "demo.json").read_text())
    assert results["episode_set"] == "test"
    # The recording reads back: both robots' scans and commands, their one episode each.
    recording = read_recording(tmp_path / "eval_eval_real_4x3-swarm.mcap")
    assert recording.metadata["mode"] == "swarm" and "recording" in printed
    for robot, steps in enumerate(_steps(tmp_path / "eval_eval_real_4x3-swarm.csv")):
        assert recording.counts[topics.robot_topic(robot, topics.SCAN)] > steps
        assert recording.counts[topics.robot_topic(robot, topics.CMD_VEL)] >= steps
    assert (tmp_path / results["layouts"]["eval_real_4x3-swarm"]["recording_picture"]).is_file()


def _steps(path: Path) -> list[int]:
    """Each robot's steps in its one logged episode."""
    with path.open() as stream:
        rows = sorted(csv.DictReader(stream), key=lambda row: int(row["robot_id"]))
    return [int(row["steps"]) for row in rows]


def test_best_chooses_on_validation_and_demo_refuses_what_is_not_a_package(
    tiny_run: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with pytest.raises(Exception, match="--set validation"):
        best_robot_on_validation(tiny_run)
    (tiny_run / "evaluation-validation.json").write_text(
        json.dumps(
            {
                "layouts": {
                    "train_4x4": {"per_robot_success": {"0": 0.5, "1": 0.7}},
                    "eval_real_4x3-solo": {"per_robot_success": {"0": 0.6, "1": 0.5}},
                }
            }
        )
    )
    assert best_robot_on_validation(tiny_run) == 1
    (tiny_run / "evaluation-validation.json").unlink()
    assert cli.main(["demo", "--policy", str(tmp_path)]) == 1
    assert "is not a policy package" in capsys.readouterr().err


def test_the_shipped_policy_is_a_small_package_the_demo_can_run() -> None:
    shipped = shipped_policy_dir()
    package = load_policy(shipped)
    size = sum(p.stat().st_size for p in shipped.iterdir() if p.is_file())
    assert size <= MAX_PACKAGE_BYTES
    card = json.loads((shipped / "card.json").read_text())
    assert card["test"] and card["training_command"] and card["export_command"]
    evaluation = json.loads((shipped / "evaluation.json").read_text())
    assert evaluation["episode_set"] == "test" and card["chosen_on"] == "validation"
    for key, figures in card["test"].items():  # the card's numbers are its evaluation's
        assert figures["success_rate"] == evaluation["layouts"][key]["success_rate"]
    obs = np.zeros(package.learning.network.obs_dim, dtype=np.float32)
    assert policy_function(package)(obs).shape == (2,)
