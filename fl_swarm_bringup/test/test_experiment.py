"""``fl-swarm experiment paper``: the plan and its data files, resuming, the report of real runs."""

from __future__ import annotations

import json
import os
import re
import shutil
import signal
import subprocess
import time
from collections.abc import Callable
from importlib import resources
from pathlib import Path
from typing import Any

import pytest
import yaml
from PIL import Image

from fl_swarm_agent.config import AgentConfig, FederatedConfig, apply_overrides, to_dict
from fl_swarm_agent.run_log import EPISODES_CSV, CsvLog, EpisodeRecord, read_records
from fl_swarm_bringup import experiment
from fl_swarm_bringup.experiment import (
    CONFIGURATIONS,
    FIGURES,
    PAPER_RESULTS,
    RECIPES,
    ExperimentError,
    check_plan,
    exploration_end,
    exploration_note,
    gradient_steps_per_network,
    plan_experiment,
    run_state,
)
from fl_swarm_bringup.experiment.paper import read_paper
from fl_swarm_bringup.experiment.plan import read_plan_data

REPO = Path(__file__).resolve().parents[2]
CONFIG_DIR = REPO / "fl_swarm_bringup" / "config"


def test_paper_plan_is_five_configurations_times_three_seeds_at_the_papers_scale():
    # Execute
    plan = plan_experiment("paper")

    # Assert
    defaults = AgentConfig()
    assert (plan.robots, plan.episodes, plan.steps) == (4, 120, 1024)
    assert plan.is_paper_scale and plan.overrides == () and plan.config_file is None
    assert defaults.federated.sync_period == 0  # T_wa derived from the budget ...
    assert defaults.federated.budget_bytes == 132_000_000  # ... of 132 MB
    assert plan.evaluation_episodes == 50  # the protocol's test episodes (the paper ran 20)
    assert len(plan.runs) == 15 and len({r.name for r in plan.runs}) == 15
    by_configuration = {
        c.key: sorted(r.seed for r in plan.runs if r.configuration == c.key) for c in CONFIGURATIONS
    }
    assert by_configuration == {k: [0, 1, 2] for k in by_configuration}
    strategies = {(r.strategy, r.tau) for r in plan.runs}
    assert strategies == {
        ("iddpg", None),
        ("snddpg", None),
        ("seddpg", None),
        ("flddpg", FederatedConfig().soft_update_tau),
        ("flddpg", 0.0),
    }


def test_shorter_plans_say_they_are_not_the_papers_scale():
    # Execute
    shorter = plan_experiment("paper", episodes=10, steps=64, seeds=1)
    make_run = plan_experiment("make_run", seeds=1, config_dir=CONFIG_DIR)
    smoke = plan_experiment("smoke", only=["flddpg_hard"])

    # Assert
    assert (shorter.episodes, shorter.steps, len(shorter.runs)) == (10, 64, 5)
    assert not shorter.is_paper_scale
    make_run_yaml = experiment.load_learning(CONFIG_DIR / "make_run.yaml").training
    assert (make_run.episodes, make_run.steps) == (
        make_run_yaml.episodes,
        make_run_yaml.steps_per_episode,
    )
    assert not make_run.is_paper_scale
    assert [r.name for r in smoke.runs] == ["flddpg-hard-s0", "flddpg-hard-s1", "flddpg-hard-s2"]


def test_train_arguments_resolve_to_the_planned_configuration():
    # Prepare
    from fl_swarm_bringup import cli
    from fl_swarm_bringup.run_config import resolve_config

    plan = plan_experiment("smoke", seeds=2, only=["flddpg_hard"])
    run = plan.runs[1]

    # Execute
    argv = experiment.train_argv(plan, run, Path("/tmp/x"), graph=False)
    resolved = resolve_config(cli.build_parser().parse_args(argv))

    # Assert
    expected = apply_overrides(AgentConfig(), list(plan.overrides))
    assert resolved.learning.federated.strategy == "flddpg"
    assert resolved.learning.federated.soft_update_tau == 0.0
    assert resolved.learning.seed == 1
    assert resolved.learning.network == expected.network
    assert resolved.learning.training.episodes == plan.episodes
    assert resolved.run_dir == Path("/tmp/x/flddpg-hard-s1")
    assert "--in-process" in argv
    assert "--in-process" not in experiment.train_argv(plan, run, Path("/tmp/x"), graph=True)


def test_unknown_scale_and_configuration_are_refused():
    with pytest.raises(ExperimentError, match="scale"):
        plan_experiment("huge")
    with pytest.raises(ExperimentError, match="configuration"):
        plan_experiment("smoke", only=["fedprox"])


def test_run_state_follows_the_files_a_run_leaves(tmp_path):
    # Prepare
    run_dir = tmp_path / "run"
    states = [run_state(run_dir)]

    # Execute
    run_dir.mkdir()
    states.append(run_state(run_dir))
    (run_dir / "summary.json").write_text("{}")
    states.append(run_state(run_dir))
    (run_dir / "evaluation.json").write_text("{}")
    states.append(run_state(run_dir))

    # Assert
    assert states == ["pending", "unfinished", "trained", "done"]


def test_gradient_steps_per_network_count_the_servers_one_network_once(tmp_path):
    # Prepare: two robots of 100 and 300 steps, a gradient step every 5 steps.
    config = apply_overrides(AgentConfig(), ["ddpg.train_every=5"])
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(to_dict(config)))
    for robot_id, steps in ((0, 100), (1, 300)):
        log = CsvLog(tmp_path / f"robot_{robot_id}" / EPISODES_CSV, EpisodeRecord)
        for episode, part in enumerate((steps // 2, steps - steps // 2)):
            log.write(EpisodeRecord(robot_id, episode, -1.0, part, "timeout", 1.0, 1.0, 0, 0))
        log.close()

    # Execute
    own_networks = gradient_steps_per_network(tmp_path, "flddpg")
    server_network = gradient_steps_per_network(tmp_path, "snddpg")

    # Assert: 400 transitions; two networks share them, the server's one network takes all.
    assert own_networks == pytest.approx(400 / 2 / 5)
    assert server_network == pytest.approx(400 / 5)


def test_short_runs_with_the_papers_exploration_schedule_are_warned_with_a_decay_that_fits():
    # Prepare
    short = plan_experiment("paper", steps=250, only=["flddpg"])

    # Execute
    note = exploration_note(short)
    fitted = plan_experiment("paper", steps=250, only=["flddpg"], fit_exploration=True)

    # Assert: 0.9 × 0.99997^30,000 = 37 %, against the paper's 2 % after 120 × 1024 steps;
    # the fitted decay takes 0.9 to the paper's 2.26 % in 30,000 steps.
    assert "37 %" in note and "2 %" in note and "30,000" in note
    assert "exploration.random_action_decay=0.999877" in note
    assert fitted.overrides[-1] == "exploration.random_action_decay=0.999877"
    assert exploration_note(fitted) is None
    assert exploration_note(plan_experiment("paper", only=["flddpg"])) is None
    assert exploration_note(plan_experiment("make_run", config_dir=CONFIG_DIR)) is None
    gaussian = ["exploration.kind=gaussian"]
    assert exploration_note(plan_experiment("paper", steps=250, extra_overrides=gaussian)) is None
    with pytest.raises(ExperimentError, match="random-action"):
        plan_experiment("paper", steps=250, extra_overrides=gaussian, fit_exploration=True)


def test_exploration_end_follows_each_robots_own_transitions(tmp_path):
    # Prepare: ε halves every step; robots of 1 and 3 steps end at 0.45 and 0.1125.
    config = apply_overrides(AgentConfig(), ["exploration.random_action_decay=0.5"])
    (tmp_path / "config.yaml").write_text(yaml.safe_dump(to_dict(config)))
    for robot_id, steps in ((0, 1), (1, 3)):
        with CsvLog(tmp_path / f"robot_{robot_id}" / EPISODES_CSV, EpisodeRecord) as log:
            log.write(EpisodeRecord(robot_id, 0, -1.0, steps, "timeout", 1.0, 1.0, 0, 0))

    # Execute
    level = exploration_end(tmp_path)

    # Assert
    assert level == pytest.approx((0.45 + 0.1125) / 2)


def test_the_summed_time_counts_every_finished_run_and_skips_unknown_evaluation_times():
    # Prepare: an evaluation written before run timing was kept has no run wall time
    results = {
        "configurations": {
            "iddpg": {
                "runs": [
                    {"training_wall_time_s": 3600.0, "run_wall_time_s": 3900.0},
                    {"training_wall_time_s": 1800.0, "run_wall_time_s": float("nan")},
                ]
            },
            "flddpg": {"runs": [{"training_wall_time_s": 600.0, "run_wall_time_s": 660.0}]},
        }
    }

    # Execute
    text = experiment.compute_total_text(results)

    # Assert
    assert "3 finished runs: 1:40:00 of training, 1:16:00 with evaluation over the 2 runs" in text


def test_a_folder_of_another_scale_is_refused(tmp_path):
    # Prepare
    check_plan(tmp_path, plan_experiment("smoke", seeds=1))

    # Execute / Assert
    with pytest.raises(ExperimentError, match="another scale"):
        check_plan(tmp_path, plan_experiment("smoke", seeds=1, episodes=3))


RUN_TIMEOUT_S = 600
"""How long an ``fl-swarm`` command may take before the test calls it hung: the 40 × 100 smoke
run of the resume test took over 120 s while a loaded-machine check and its two CPU hogs shared
the two cores (85-103 s in loaded CI runs before)."""


def fl_swarm(*args: str) -> subprocess.CompletedProcess[str]:
    """The installed ``fl-swarm``, as a user runs it."""
    return subprocess.run(
        [str(experiment.fl_swarm_executable()), *args],
        capture_output=True,
        text=True,
        timeout=RUN_TIMEOUT_S,
        check=False,
    )


@pytest.fixture(scope="module")
def smoke_experiment(tmp_path_factory):
    """Two tiny real runs (IDDPG and FLDDPG, 1 seed) trained, evaluated and reported."""
    out = tmp_path_factory.mktemp("experiment")
    result = fl_swarm(
        "experiment", "paper", "--scale", "smoke", "--seeds", "1", "--only", "iddpg", "flddpg",
        "--jobs", "2", "--out", str(out),
    )  # fmt: skip
    assert result.returncode == 0, result.stderr
    return out, result


@pytest.mark.slow
def test_report_of_two_real_runs_states_the_scale_and_the_papers_numbers(smoke_experiment):
    # Prepare
    out, result = smoke_experiment

    # Execute
    results = json.loads((out / "results.json").read_text())
    markdown = (out / "results.md").read_text()

    # Assert
    assert "Not the paper's scale" in markdown
    assert "Runs finished: 2 of 2." in markdown
    assert "Time summed over the 2 finished runs: " in markdown
    assert set(results["configurations"]) == {"iddpg", "flddpg"}
    for key in ("iddpg", "flddpg"):
        (run,) = results["configurations"][key]["runs"]
        summary = json.loads((out / "runs" / f"{run['run']}" / "summary.json").read_text())
        assert run["final_average_reward"] == pytest.approx(summary["final_average_reward"])
        assert results["configurations"][key]["paper"]["success_rate"] == (
            PAPER_RESULTS[key].success_rate
        )
        assert f"(paper {100 * PAPER_RESULTS[key].success_rate:.0f} %)" in markdown
        evaluation = json.loads((out / "runs" / f"{run['run']}" / "evaluation.json").read_text())
        train_layout = run["training_layout"]
        assert run["collision_train"] == evaluation["layouts"][train_layout]["collision_rate"]
        assert run["stalled_train"] == evaluation["layouts"][train_layout]["stalled_rate"]
        swarm = evaluation["layouts"]["eval_real_4x3-swarm"]
        assert run["success_unseen_swarm"] == swarm["success_rate"]
        assert run["success_intervals"]["success_unseen_swarm"] == swarm["success_interval_95"]
        assert run["training_collision_last"] == summary["training_collision_rate_last"]
    assert "| collisions, training arenas |" in markdown
    assert "| gradient steps per trained network" in markdown
    assert f"Command: `{(out / 'command.txt').read_text().strip()}`" in markdown
    assert results["configurations"]["iddpg"]["stats"]["megabytes_per_robot"]["mean"] == 0
    assert results["configurations"]["flddpg"]["stats"]["megabytes_per_robot"]["mean"] > 0
    assert "iddpg-s0" in result.stderr and "flddpg-s0" in result.stderr
    for name in FIGURES.values():
        with Image.open(out / name) as image:
            assert image.size[0] > 100 and image.getextrema() != ((255, 255),) * 4


@pytest.mark.slow
def test_a_rerun_skips_finished_runs_and_restarts_unfinished_ones(smoke_experiment, tmp_path):
    # Prepare: a copy of the finished experiment whose FLDDPG run lost its summary mid-way.
    out = tmp_path / "experiment"
    shutil.copytree(smoke_experiment[0], out)
    finished = out / "runs" / "iddpg-s0" / "summary.json"
    before = finished.stat().st_mtime_ns
    half = out / "runs" / "flddpg-s0"
    (half / "summary.json").unlink()
    (half / "left_over").write_text("from the interrupted run")

    # Execute
    result = fl_swarm("experiment", "paper", "--scale", "smoke", "--seeds", "1", "--out", str(out),
                      "--only", "iddpg", "flddpg")  # fmt: skip

    # Assert
    assert result.returncode == 0, result.stderr
    assert "skipping iddpg-s0" in result.stderr
    assert "flddpg-s0: unfinished run found; restarting it from scratch" in result.stderr
    assert finished.stat().st_mtime_ns == before
    assert run_state(half) == "done" and not (half / "left_over").exists()
    (kept,) = (out / "interrupted").iterdir()
    assert kept.name.startswith("flddpg-s0-") and str(kept) in result.stderr
    assert (kept / "left_over").read_text() == "from the interrupted run"
    assert (kept / "experiment.log").read_text().startswith("$ fl-swarm train")
    first, second = (out / "command.txt").read_text().splitlines()
    assert "--jobs 2" in first and "--jobs" not in second
    markdown = (out / "results.md").read_text()
    assert f"Commands, in the order they ran:\n\n- `{first}`\n- `{second}`" in markdown


def kill_when(
    command: list[str], ready: Callable[[], bool], what: str, *, timeout_s: float
) -> None:
    """Start ``command`` in its own process group and SIGKILL the whole group, as a machine
    shutdown would, as soon as ``ready()``; fails if it ends or times out before."""
    process = subprocess.Popen(command, start_new_session=True, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + timeout_s
        while not ready():
            assert process.poll() is None, f"the run ended before {what}"
            assert time.monotonic() < deadline, f"no {what} within {timeout_s:g} s"
            time.sleep(0.1)
    finally:
        os.killpg(process.pid, signal.SIGKILL)
        process.wait()


@pytest.mark.slow
def test_a_run_killed_mid_training_resumes_from_its_snapshot_on_rerun(tmp_path):
    # Prepare: an experiment whose one run is killed (SIGKILL, the whole process group, as a
    # machine shutdown would) once it has snapshotted itself and trained on after that.
    out = tmp_path / "experiment"
    command = [
        str(experiment.fl_swarm_executable()), "experiment", "paper", "--scale", "smoke",
        "--seeds", "1", "--only", "flddpg", "--episodes", "20", "--steps", "100",
        "--snapshot-every", "1", "--out", str(out),
    ]  # fmt: skip
    run_dir = out / "runs" / "flddpg-s0"
    pointer = run_dir / "snapshot" / "latest.json"
    first_snapshot: list[str] = []

    def second_snapshot_committed() -> bool:
        if not pointer.is_file():
            return False
        first_snapshot[:1] = first_snapshot[:1] or [pointer.read_text()]
        return pointer.read_text() != first_snapshot[0]

    kill_when(command, second_snapshot_committed, "two snapshots", timeout_s=RUN_TIMEOUT_S)
    assert run_state(run_dir) == "unfinished"

    # Execute
    result = fl_swarm(*command[1:])

    # Assert
    assert result.returncode == 0, result.stderr
    assert "flddpg-s0: unfinished; resuming it from its snapshot step_" in result.stderr
    assert not (out / "interrupted").exists()
    assert run_state(run_dir) == "done" and not (run_dir / "snapshot").exists()
    summary = json.loads((run_dir / "summary.json").read_text())
    (resume,) = summary["resumes"]
    assert resume["step"] > 0 and summary["resumed_from_elapsed_s"] == resume["elapsed_s"]
    for robot in (0, 1):
        episodes = list(read_records(run_dir / f"robot_{robot}" / EPISODES_CSV, EpisodeRecord))
        assert [e.episode for e in episodes] == list(range(20))
    log = (out / "logs" / "flddpg-s0.log").read_text()
    first_command, second_command = [line for line in log.splitlines() if line.startswith("$ ")]
    assert "--resume" not in first_command and second_command.endswith("--resume")
    assert "resumed from snapshot step_" in log
    timing = json.loads((run_dir / experiment.RUN_TIMING_JSON).read_text())
    assert timing["wall_time_s"] > summary["resumed_from_elapsed_s"]


@pytest.mark.slow
@pytest.mark.ros
def test_a_graph_run_killed_mid_training_resumes_from_its_nodes_checkpoints_on_rerun(tmp_path):
    # Prepare: a --graph experiment killed (SIGKILL, its whole process group) once every robot
    # has checkpointed after episode 10 (the agents' default period).
    out = tmp_path / "experiment"
    command = [
        str(experiment.fl_swarm_executable()), "experiment", "paper", "--graph", "--scale",
        "smoke", "--seeds", "1", "--only", "flddpg", "--episodes", "16", "--steps", "40",
        "--out", str(out),
    ]  # fmt: skip
    run_dir = out / "runs" / "flddpg-s0"

    def every_robot_checkpointed() -> bool:
        return all(
            (run_dir / f"robot_{robot}" / "checkpoints" / "latest").is_file() for robot in (0, 1)
        )

    kill_when(command, every_robot_checkpointed, "every robot's checkpoint", timeout_s=240)
    assert run_state(run_dir) == "unfinished"

    # Execute
    result = fl_swarm(*command[1:])

    # Assert
    assert result.returncode == 0, result.stderr
    assert "flddpg-s0: unfinished; resuming it from its nodes' checkpoints (robot_0_ep0010" in (
        result.stderr
    )
    assert run_state(run_dir) == "done" and not (out / "interrupted").exists()
    assert json.loads((run_dir / "summary.json").read_text())["resumed"] is True
    for robot in (0, 1):
        episodes = list(read_records(run_dir / f"robot_{robot}" / EPISODES_CSV, EpisodeRecord))
        assert [e.episode for e in episodes] == list(range(16))
    agent_log = (run_dir / "logs" / "agent_node_0.log").read_text()
    assert "resumed from" in agent_log and "after episode 10" in agent_log


@pytest.mark.slow
def test_report_only_lists_the_runs_that_did_not_finish(smoke_experiment, tmp_path):
    # Prepare: the plan grows by a configuration that never ran.
    out = tmp_path / "experiment"
    shutil.copytree(smoke_experiment[0], out)
    plan = json.loads((out / "plan.json").read_text())
    plan["runs"].append(
        {"name": "seddpg-s0", "configuration": "seddpg", "strategy": "seddpg", "seed": 0,
         "tau": None}
    )  # fmt: skip
    (out / "plan.json").write_text(json.dumps(plan))

    # Execute
    from fl_swarm_bringup import cli

    code = cli.main(["experiment", "paper", "--report-only", "--out", str(out)])

    # Assert
    assert code == 0
    markdown = (out / "results.md").read_text()
    assert "Runs finished: 2 of 3." in markdown
    assert "Not finished (not in any number below): seddpg-s0." in markdown
    assert "## SEDDPG\n\nNo finished run." in markdown


@pytest.mark.slow
def test_the_report_adds_success_under_the_papers_time_limit_once_a_run_has_it(
    smoke_experiment, tmp_path
):
    # Prepare: the smoke runs (20-step episodes); the report has no paper-limit column yet.
    out = tmp_path / "experiment"
    shutil.copytree(smoke_experiment[0], out)
    assert "success (train, 1024 steps)" not in (out / "results.md").read_text()
    from fl_swarm_bringup import cli

    flddpg = out / "runs" / "flddpg-s0"
    steps = str(experiment.PAPER_LIMIT_STEPS)
    assert cli.main(["evaluate", str(flddpg), "--episodes", "1", "--steps", steps]) == 0

    # Execute
    code = cli.main(["experiment", "paper", "--report-only", "--out", str(out)])

    # Assert: FLDDPG's column holds its long evaluation's rate; IDDPG, never evaluated so, has none.
    assert code == 0
    long = json.loads((flddpg / experiment.PAPER_LIMIT_JSON).read_text())["layouts"]
    results = json.loads((out / "results.json").read_text())["configurations"]
    ours = results["flddpg"]["stats"]["success_unseen_paper_limit"]
    assert ours["n"] == 1
    assert ours["mean"] == pytest.approx(long["eval_real_4x3-solo"]["success_rate"])
    assert results["iddpg"]["stats"]["success_train_paper_limit"]["n"] == 0
    header = next(
        line for line in (out / "results.md").read_text().splitlines() if "configuration" in line
    )
    assert f"success (train, {steps} steps)" in header


def test_a_recipe_changes_every_runs_learning_but_not_the_scale(tmp_path):
    # Execute
    improved = plan_experiment("paper", recipe="improved")
    tuned = plan_experiment("paper", recipe="improved", extra_overrides=["ddpg.gamma=0.98"])

    # Assert: the paper's lengths and seeds, the recipe's overrides on every run's command line.
    assert improved.is_paper_scale and improved.recipe == "improved"
    assert improved.overrides == RECIPES["improved"].overrides != ()
    argv = experiment.train_argv(improved, improved.runs[0], tmp_path, graph=False)
    for override in RECIPES["improved"].overrides:
        assert argv[argv.index(override) - 1] == "--set"
    assert not tuned.is_paper_scale and tuned.overrides[-1] == "ddpg.gamma=0.98"
    assert "improved recipe" in improved.describe()


def test_the_v_floor_recipe_is_the_improved_one_with_a_minimum_speed():
    plan = plan_experiment("paper", recipe="improved_v_floor")
    config = apply_overrides(AgentConfig(), list(plan.overrides))

    assert set(RECIPES["improved"].overrides) < set(plan.overrides)
    assert config.network.action_low[0] == pytest.approx(0.05)
    assert config.network.action_low[1] == AgentConfig().network.action_low[1]


def test_a_folder_of_another_recipe_is_refused_and_old_folders_are_the_papers(tmp_path):
    # Prepare: a plan.json from before recipes existed.
    check_plan(tmp_path, plan_experiment("smoke", seeds=1))
    plan_json = tmp_path / "plan.json"
    data = json.loads(plan_json.read_text())
    del data["recipe"]
    plan_json.write_text(json.dumps(data))

    # Execute / Assert
    check_plan(tmp_path, plan_experiment("smoke", seeds=1))
    with pytest.raises(ExperimentError, match="another scale"):
        check_plan(tmp_path, plan_experiment("smoke", seeds=1, recipe="improved"))
    with pytest.raises(ExperimentError, match="recipe"):
        plan_experiment("smoke", recipe="magic")


def shipped(name: str) -> Any:
    """A data file of the experiment as it ships, parsed."""
    text = resources.files("fl_swarm_bringup.experiment").joinpath(name).read_text()
    return yaml.safe_load(text)


def test_the_data_files_hold_the_recipes_with_their_reasons_and_the_papers_numbers():
    # Execute
    plan_data = read_plan_data(shipped("recipes.yaml"), "recipes.yaml")
    paper = read_paper(shipped("paper.yaml"), "paper.yaml")

    # Assert: what the module constants hold, read once; the text's "approximately 60 %".
    assert plan_data.recipes == RECIPES and plan_data.configurations == CONFIGURATIONS
    assert all(recipe.description for recipe in RECIPES.values())
    assert "γ = 0.99" in RECIPES["improved"].why and RECIPES["paper"].overrides == ()
    soft = next(c for c in CONFIGURATIONS if c.key == "flddpg")
    assert soft.tau == FederatedConfig().soft_update_tau
    assert soft.label == f"FLDDPG (soft, τ = {soft.tau:g})"
    assert (paper.seeds, paper.evaluation_episodes, paper.results) == (3, 20, PAPER_RESULTS)
    assert paper.results["flddpg"].completion_time_s == pytest.approx(
        0.6 * paper.results["seddpg"].completion_time_s
    )
    assert paper.results["iddpg"].completion_time_s is None


def _set(path: str, value: object) -> Callable[[Any], None]:
    """An edit of parsed YAML: the dotted ``path`` (list items by index) set to ``value``."""

    def edit(data: Any) -> None:
        *parents, last = [int(p) if p.isdigit() else p for p in path.split(".")]
        for part in parents:
            data = data[part]
        data[last] = value

    return edit


def _drop(path: str) -> Callable[[Any], None]:
    def edit(data: Any) -> None:
        *parents, last = path.split(".")
        for part in parents:
            data = data[part]
        del data[last]

    return edit


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_set("recipes.improved.overides", []), "recipes.improved: unknown key(s) overides"),
        (_drop("recipes.improved.description"), "recipes.improved: missing field(s) description"),
        (_drop("scales"), "missing field(s) scales"),
        (
            _set("scales.smoke.evaluation_episodes", "one"),
            "scales.smoke.evaluation_episodes: expected an integer, got str 'one'",
        ),
        (
            _set("recipes.improved.overrides", ["ddpg.gama=0.9"]),
            "recipes.improved.overrides: unknown key 'ddpg.gama'",
        ),
        (_set("recipes.improved.overrides", "ddpg.gamma=0.9"), "overrides: expected a list"),
        (_set("configurations.0.strategy", "fedprox"), "configurations[0].strategy: unknown"),
        (_set("configurations.3.tau", "soft"), "configurations[3].tau: expected a number"),
        (_set("configurations.4.label", "{t}"), "configurations[4].label: '{t}'"),
        (
            _set("recipes.improved_v_floor.extends", "better"),
            "recipes.improved_v_floor.extends: 'better' is not a recipe above it",
        ),
        (_set("main_comparison", ["fedprox"]), "main_comparison: unknown configuration(s)"),
        (_drop("recipes.paper"), "recipes: missing 'paper'"),
    ],
)
def test_a_malformed_recipes_file_is_refused_naming_the_file_and_the_entry(edit, message):
    # Prepare
    data = shipped("recipes.yaml")
    edit(data)

    # Execute / Assert
    with pytest.raises(ExperimentError, match=re.escape(message)) as raised:
        read_plan_data(data, "bad.yaml")
    assert str(raised.value).startswith("bad.yaml: ")


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (_set("seed", 3), "bad.yaml: unknown key(s) seed"),
        (_drop("results.flddpg.success_rate"), "results.flddpg: missing field(s) success_rate"),
        (_set("results.fedprox", {}), "results.fedprox: not a strategy"),
        (_set("results.iddpg.failed_agents", "1.2"), "results.iddpg.failed_agents: expected a"),
        (_set("evaluation_episodes", 0), "must be >= 1"),
    ],
)
def test_a_malformed_paper_file_is_refused_naming_the_file_and_the_entry(edit, message):
    # Prepare
    data = shipped("paper.yaml")
    edit(data)

    # Execute / Assert
    with pytest.raises(ExperimentError, match=re.escape(message)):
        read_paper(data, "bad.yaml")


# -- the Ray backend (a local Ray instance on loopback, started and stopped by fl-swarm) -------


def _episode_rows(run_dir: Path) -> list[tuple[Any, ...]]:
    return [
        (e.robot_id, e.episode, e.reward, e.steps, e.outcome)
        for robot in (0, 1)
        for e in read_records(run_dir / f"robot_{robot}" / EPISODES_CSV, EpisodeRecord)
    ]


@pytest.mark.slow
def test_the_smoke_experiment_through_ray_gives_the_local_pools_results(smoke_experiment, tmp_path):
    # Prepare
    local, _ = smoke_experiment
    out = tmp_path / "experiment-ray"

    # Execute: the same command, each run a Ray task.
    result = fl_swarm(
        "experiment", "paper", "--scale", "smoke", "--seeds", "1", "--only", "iddpg", "flddpg",
        "--backend", "ray", "--out", str(out),
    )  # fmt: skip

    # Assert: the runs are deterministic, so every episode, evaluation and report figure is the
    # local pool's; the files came back from the workers' own folders.
    assert result.returncode == 0, result.stderr
    for name in ("iddpg-s0", "flddpg-s0"):
        ours, theirs = out / "runs" / name, local / "runs" / name
        assert _episode_rows(ours) == _episode_rows(theirs)
        a, b = (json.loads((d / "evaluation.json").read_text()) for d in (ours, theirs))
        assert a["layouts"] == b["layouts"]
        assert "(on a Ray worker)" in (out / "logs" / f"{name}.log").read_text()
        assert not (ours / "train.lock").exists()
    ray_results, local_results = (
        json.loads((d / "results.json").read_text()) for d in (out, local)
    )
    for key in ("iddpg", "flddpg"):
        (mine,), (theirs,) = (
            r["configurations"][key]["runs"] for r in (ray_results, local_results)
        )
        differ = {k for k in mine if mine[k] != theirs[k]}
        assert differ <= {"run_wall_time_s", "training_wall_time_s"}, differ  # only the clock


def _processes() -> dict[int, tuple[int, str]]:
    """pid → (parent pid, command line) of every process."""
    found = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode()
                ppid = int((entry / "stat").read_text().rsplit(")", 1)[1].split()[1])
            except (OSError, ValueError, IndexError):
                continue
            found[int(entry.name)] = (ppid, cmdline)
    return found


@pytest.mark.slow
def test_a_ray_task_whose_worker_dies_is_retried_from_the_heads_snapshot(tmp_path):
    # Prepare: a Ray experiment of one run that snapshots itself every second.
    out = tmp_path / "experiment"
    command = [
        str(experiment.fl_swarm_executable()), "experiment", "paper", "--scale", "smoke",
        "--seeds", "1", "--only", "flddpg", "--episodes", "20", "--steps", "100",
        "--snapshot-every", "1", "--backend", "ray", "--out", str(out),
    ]  # fmt: skip
    held = out / "runs" / "flddpg-s0" / "snapshot" / "latest.json"
    process = subprocess.Popen(command, stderr=subprocess.PIPE, text=True)
    try:
        # Execute: once the head holds a snapshot (sent back by the worker), SIGKILL the Ray
        # worker process running the task (its fl-swarm goes with it).
        deadline = time.monotonic() + RUN_TIMEOUT_S
        while not held.is_file():
            assert process.poll() is None, process.stderr.read()
            assert time.monotonic() < deadline, "the head never received a snapshot"
            time.sleep(0.2)
        processes = _processes()
        (worker,) = {
            ppid
            for ppid, cmdline in processes.values()
            if " train " in cmdline and "flddpg-s0" in cmdline and "--in-process" in cmdline
        }
        os.kill(worker, signal.SIGKILL)
        _, stderr = process.communicate(timeout=RUN_TIMEOUT_S)
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()

    # Assert: retried, resumed from the head's snapshot, every episode logged exactly once.
    assert process.returncode == 0, stderr
    assert "flddpg-s0: its worker was lost" in stderr
    assert "flddpg-s0: unfinished; resuming it from its snapshot step_" in stderr
    run_dir = out / "runs" / "flddpg-s0"
    assert run_state(run_dir) == "done"
    for robot in (0, 1):
        episodes = list(read_records(run_dir / f"robot_{robot}" / EPISODES_CSV, EpisodeRecord))
        assert [e.episode for e in episodes] == list(range(20))
    summary = json.loads((run_dir / "summary.json").read_text())
    assert len(summary["resumes"]) == 1
    log = (out / "logs" / "flddpg-s0.log").read_text()
    assert [
        line.endswith("--resume (on a Ray worker)")
        for line in log.splitlines()
        if line.startswith("$ ")
    ] == [False, True]
