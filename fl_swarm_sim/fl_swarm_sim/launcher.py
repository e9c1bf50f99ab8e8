"""``fl-swarm``: train, evaluate and compare simulated swarms.

``fl-swarm train`` starts the sim node, N agent nodes and the aggregator as separate OS
processes — the executables ``ros2 run`` would start, found through the ament index — on a ROS
domain no other run uses, with discovery limited to this machine. ``--in-process`` runs the same
components in one process without ROS (:mod:`fl_swarm_sim.in_process`), for fast experiments.

Every run writes a run directory::

    runs/<name>/config.yaml          the resolved configuration (learning + sim)
    runs/<name>/robot_<i>/           per robot: episodes.csv, communication.csv, checkpoints/,
                                     tensorboard/ (and the node's log in logs/)
    runs/<name>/aggregator/          the aggregator's ledger and checkpoints (graph runs)
    runs/<name>/episodes.csv         all robots' episodes, merged
    runs/<name>/communication.csv    every federated transfer with its exact size
    runs/<name>/summary.json         the paper's metrics, bytes, wall time
    runs/<name>/*.png                reward curve, per-robot rewards, bytes, outcomes

``fl-swarm evaluate RUN`` runs evaluation episodes (default 20 per robot) of the trained policies
in the training layout and in the unseen evaluation layout; ``fl-swarm compare RUN...`` puts
runs side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
from collections.abc import Callable, Mapping, Sequence
from datetime import datetime
from pathlib import Path
from typing import Any

import yaml

from fl_swarm_agent.config import AgentConfig, ConfigError, apply_overrides, from_dict, to_dict
from fl_swarm_agent.run_log import EpisodeRecord
from fl_swarm_msgs_py.isolation import isolate_ros_environment
from fl_swarm_msgs_py.transport import DDS, TRANSPORTS, transport_parameter_problem
from fl_swarm_sim.node_config import ConfigError as SimConfigError
from fl_swarm_sim.node_config import SimNodeConfig
from fl_swarm_sim.reports import EVALUATION_JSON, SUMMARY_JSON, episodes_done, write_report
from fl_swarm_sim.run_lock import LOCK_FILE, RunBusyError, RunClaim, claim_run
from fl_swarm_sim.supervisor import ChildFailedError, ProcessSpec, Supervisor

DEFAULT_RUNS_DIR = Path("runs")
CONFIG_YAML = "config.yaml"


class LaunchError(RuntimeError):
    """The run cannot start or did not finish; the message says why and where to look."""


# ------------------------------------------------------------------------------ configuration
@dataclasses.dataclass
class RunConfig:
    """Everything a run needs: the learning tree, the simulator's parameters, the run's name."""

    learning: AgentConfig
    sim: SimNodeConfig
    run_dir: Path

    def to_yaml(self) -> str:
        data = to_dict(self.learning)
        data["sim"] = dataclasses.asdict(self.sim)
        return str(yaml.safe_dump(data, sort_keys=False))


def load_run_config(path: Path | None) -> tuple[AgentConfig, dict[str, Any]]:
    """A YAML file with the learning tree at the top and an optional ``sim:`` section."""
    if path is None:
        return AgentConfig(), {}
    data = yaml.safe_load(path.read_text()) or {}
    if not isinstance(data, dict):
        raise LaunchError(f"{path}: expected a mapping at the top level")
    sim = data.pop("sim", {}) or {}
    try:
        return from_dict(data), dict(sim)
    except ConfigError as error:
        raise LaunchError(f"{path}: {error}") from error


def resolve_config(
    args: argparse.Namespace, base: tuple[AgentConfig, dict[str, Any]] | None = None
) -> RunConfig:
    """Config file (or ``base``: a learning tree and sim values), then the command-line
    shortcuts, then ``--set`` overrides, validated."""
    learning, sim_values = base if base is not None else load_run_config(args.config)
    sim_values = dict(sim_values)
    shortcuts = {
        "federated.strategy": args.strategy,
        "training.num_robots": args.robots,
        "training.episodes": args.episodes,
        "training.steps_per_episode": args.steps,
        "seed": args.seed,
        "federated.soft_update_tau": args.tau,
        "federated.sync_period": args.sync_period,
        "federated.encoding": args.encoding,
        "federated.budget_bytes": None if args.budget_mb is None else int(args.budget_mb * 1e6),
    }
    overrides = [f"{key}={value}" for key, value in shortcuts.items() if value is not None]
    for item in args.set or []:
        key, _, value = item.partition("=")
        if key.startswith("sim."):
            sim_values[key.removeprefix("sim.")] = yaml.safe_load(value)
        else:
            overrides.append(item)
    try:
        learning = apply_overrides(learning, overrides)
    except ConfigError as error:
        raise LaunchError(str(error)) from error
    if learning.federated.min_participants > learning.training.num_robots:
        learning = apply_overrides(
            learning, [f"federated.min_participants={learning.training.num_robots}"]
        )
    if args.layout:
        sim_values["layout"] = args.layout
    # One source for the facts both sides need: the learning tree's robots, seed and rate.
    sim_values.update(
        num_robots=learning.training.num_robots,
        seed=learning.seed,
        control_rate_hz=1.0 / learning.training.control_period,
        max_episode_steps=0,  # episodes are the agents' business
        mode="lockstep",
    )
    try:
        sim = SimNodeConfig.from_values(sim_values)
    except (SimConfigError, TypeError) as error:
        raise LaunchError(f"sim: {error}") from error
    name = args.name or (
        f"{datetime.now():%Y%m%d-%H%M%S}-{learning.federated.strategy}-s{learning.seed}"
    )
    return RunConfig(learning=learning, sim=sim, run_dir=Path(args.runs_dir) / name)


def config_differences(saved: RunConfig, new: RunConfig) -> list[str]:
    """``key: saved -> new`` for every learning or sim setting in which ``new`` differs."""
    before, after = _flat(yaml.safe_load(saved.to_yaml())), _flat(yaml.safe_load(new.to_yaml()))
    return [
        f"{key}: {before.get(key, '(unset)')!r} -> {after.get(key, '(unset)')!r}"
        for key in sorted(before.keys() | after.keys())
        if before.get(key) != after.get(key)
    ]


def _flat(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in tree.items():
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[prefix + key] = value
    return out


def resolve_resumed_config(args: argparse.Namespace) -> RunConfig:
    """The configuration of ``--resume --name NAME``: the run's saved ``config.yaml``.

    Options given with ``--resume`` apply on top of it (or ``--config`` replaces it) but must
    not change anything: the checkpoints were learnt with the saved settings, and resuming them
    under others would mix two experiments in one run directory. A LaunchError names every
    setting that differs.
    """
    if not args.name:
        raise LaunchError("--resume continues the run named by --name; give its --name")
    run_dir = Path(args.runs_dir) / args.name
    saved_path = run_dir / CONFIG_YAML
    if not saved_path.is_file():
        raise LaunchError(f"--resume: {saved_path} not found; is {run_dir} a run directory?")
    learning, sim_values = load_run_config(saved_path)
    try:
        saved_sim = SimNodeConfig.from_values(sim_values)
    except (SimConfigError, TypeError) as error:
        raise LaunchError(f"{saved_path}: sim: {error}") from error
    saved = RunConfig(learning=learning, sim=saved_sim, run_dir=run_dir)
    run = resolve_config(args, base=None if args.config else (learning, sim_values))
    differences = config_differences(saved, run)
    if differences:
        raise LaunchError(
            f"--resume: the options differ from the run's saved {saved_path}:\n  "
            + "\n  ".join(differences)
            + "\na resumed run keeps the configuration it was trained with; drop these options "
            "or start a new run (another --name)"
        )
    return run


# ------------------------------------------------------------------------------ progress
class Progress:
    """A one-line progress bar over all robots' episodes, with live metrics."""

    def __init__(self, total: int, *, stream: Any = None, min_interval_s: float = 0.5) -> None:
        self.total = max(1, total)
        self.stream = stream or sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self.started = time.monotonic()
        self.min_interval_s = min_interval_s if self.tty else 10.0
        self._last_print = -math.inf
        self._last_done = -1

    def update(
        self,
        done: int,
        average_reward: float,
        success: float,
        megabytes: float,
        force: bool = False,
    ) -> None:
        now = time.monotonic()
        if not force and (done == self._last_done or now - self._last_print < self.min_interval_s):
            return
        self._last_print, self._last_done = now, done
        elapsed = now - self.started
        fraction = min(1.0, done / self.total)
        left = elapsed / fraction - elapsed if fraction > 0 else math.nan
        width = 28
        bar = "#" * int(width * fraction) + "." * (width - int(width * fraction))
        line = (
            f"[{bar}] {done}/{self.total} episodes | avg reward {average_reward:8.1f} | "
            f"success {100 * success:3.0f}% | {megabytes:7.2f} MB | "
            f"{_clock(elapsed)} elapsed, ~{_clock(left)} left"
        )
        if self.tty:
            print("\r" + line, end="", file=self.stream, flush=True)
        else:
            print(line, file=self.stream, flush=True)

    def note(self, text: str) -> None:
        """A line of its own (an event), without breaking the bar."""
        print(("\n" if self.tty else "") + f"fl-swarm: {text}", file=self.stream, flush=True)
        self._last_print = -math.inf

    def close(self) -> None:
        if self.tty:
            print(file=self.stream, flush=True)


def _clock(seconds: float) -> str:
    if not math.isfinite(seconds):
        return "--:--"
    minutes, secs = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}:{minutes:02d}:{secs:02d}" if hours else f"{minutes:02d}:{secs:02d}"


class LiveMetrics:
    """Rolling numbers for the progress bar, fed one finished episode at a time."""

    def __init__(self, window: int = 20) -> None:
        self.window = window
        self.rewards: list[float] = []
        self.successes: list[bool] = []
        self._bytes_by_robot: dict[int, int] = {}

    def add(self, record: EpisodeRecord) -> None:
        self.rewards.append(record.reward)
        self.successes.append(record.outcome == "goal")
        # Each record carries its robot's cumulative federated bytes.
        self._bytes_by_robot[record.robot_id] = record.bytes_sent + record.bytes_received

    @property
    def megabytes(self) -> float:
        return sum(self._bytes_by_robot.values()) / 1e6

    @property
    def average_reward(self) -> float:
        tail = self.rewards[-self.window :]
        return sum(tail) / len(tail) if tail else math.nan

    @property
    def success(self) -> float:
        tail = self.successes[-self.window :]
        return sum(tail) / len(tail) if tail else 0.0


# ------------------------------------------------------------------------------ train
def prepare_run_dir(run: RunConfig, *, resume: bool) -> None:
    """Create the run directory and write its ``config.yaml``; a resumed run keeps its own
    (:func:`resolve_resumed_config` made sure ``run`` equals it)."""
    if (
        run.run_dir.exists()
        and not resume
        and any(path.name != LOCK_FILE for path in run.run_dir.iterdir())
    ):
        raise LaunchError(f"{run.run_dir} exists and is not empty: pick --name or use --resume")
    run.run_dir.mkdir(parents=True, exist_ok=True)
    if not (resume and (run.run_dir / CONFIG_YAML).is_file()):
        (run.run_dir / CONFIG_YAML).write_text(run.to_yaml())


def _swarm_key(path: str) -> bytes | None:
    """The key of ``--swarm-key`` (None without one); a LaunchError if it is unusable."""
    if not path:
        return None
    from fl_swarm_msgs_py.swarm_key import SwarmKeyError, load_swarm_key

    try:
        swarm_key = load_swarm_key(path)
    except SwarmKeyError as error:
        raise LaunchError(f"--swarm-key: {error}") from error
    for warning in swarm_key.warnings:
        print(f"fl-swarm: warning: {warning}", file=sys.stderr)
    return swarm_key.key


DEFAULT_SNAPSHOT_EVERY_S = 120.0
"""How often an in-process run snapshots itself: an interruption loses at most ~2 min of it,
and a save at the paper's sizes takes ~0.2 s (benchmarks/bench_snapshot.py)."""


def train_in_process(
    run: RunConfig,
    *,
    swarm_key_file: str = "",
    resume: bool = False,
    snapshot_every_s: float = DEFAULT_SNAPSHOT_EVERY_S,
) -> dict[str, Any]:
    """Train ``run`` in one process, snapshotting it every ``snapshot_every_s`` seconds (0: no
    snapshots); ``resume``: go on from its latest snapshot (:mod:`fl_swarm_sim.snapshot`)."""
    import torch

    from fl_swarm_agent.run_artifacts import RobotRunFiles
    from fl_swarm_sim.in_process import InProcessSwarm
    from fl_swarm_sim.snapshot import (
        SnapshotError,
        SnapshotSchedule,
        discard_snapshots,
        latest_snapshot,
    )

    auth_key = _swarm_key(swarm_key_file)
    if (run.run_dir / SUMMARY_JSON).is_file():
        raise LaunchError(f"{run.run_dir} is a finished run ({SUMMARY_JSON}): nothing to resume")

    torch.set_num_threads(run.learning.training.torch_threads)
    total = run.learning.training.episodes * run.learning.training.num_robots
    progress = Progress(total)
    live = LiveMetrics()

    def on_episode(record: EpisodeRecord) -> None:
        live.add(record)
        progress.update(len(live.rewards), live.average_reward, live.success, live.megabytes)

    swarm = InProcessSwarm(
        run.learning,
        run.sim.to_arena_config(),
        run_dir=run.run_dir,
        on_episode=on_episode,
        auth_key=auth_key,
        snapshots=SnapshotSchedule(every_s=snapshot_every_s) if snapshot_every_s else None,
    )
    if resume:
        try:
            if latest_snapshot(run.run_dir) is None:
                raise SnapshotError(
                    f"{run.run_dir} holds no snapshot: the run stopped before its first one "
                    f"(taken every {snapshot_every_s:g} s); train it again under a new --name"
                )
            resumed = swarm.resume()
        except SnapshotError as error:
            swarm.close()
            raise LaunchError(f"--resume: {error}") from error
        for record in swarm.result.episodes:
            live.add(record)
        progress.note(
            f"resumed from snapshot {resumed.snapshot}: step {resumed.step}, "
            f"{len(live.rewards)} of {total} episodes done, {_clock(resumed.elapsed_s)} trained"
        )
    result = swarm.run()
    progress.update(
        len(live.rewards), live.average_reward, live.success, live.megabytes, force=True
    )
    progress.close()
    for controller in result.controllers:
        files = RobotRunFiles(run.run_dir, controller.robot_id, tensorboard=False)
        files.save_controller(controller)
        files.close()
    extra: dict[str, Any] = {"steps": result.steps}
    if result.resumes:
        extra["resumes"] = [dataclasses.asdict(resume) for resume in result.resumes]
        # The training before the last resume, which this process did not redo.
        extra["resumed_from_elapsed_s"] = result.resumes[-1].elapsed_s
    summary = finish_run(run, result.wall_time_s, "in-process", **extra)
    discard_snapshots(run.run_dir)  # the final checkpoints and the summary replace them
    return summary


def node_argv(
    package: str, executable: str, namespace: str | None, params: dict[str, Any]
) -> list[str]:
    """The command line ``ros2 run <package> <executable> --ros-args ...`` would execute."""
    from fl_swarm_msgs_py.executables import ExecutableNotFoundError, find_node_executable

    try:
        argv = [str(find_node_executable(package, executable)), "--ros-args"]
    except ExecutableNotFoundError as error:
        raise LaunchError(str(error)) from error
    if namespace:
        argv += ["-r", f"__ns:={namespace}"]
    for name, value in params.items():
        argv += ["-p", f"{name}:={_ros_param_value(value)}"]
    return argv


def _ros_param_value(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, list | tuple):
        return "[" + ",".join(f"'{item}'" for item in value) + "]"
    return str(value)


def learning_overrides(config: AgentConfig) -> list[str]:
    """The whole learning tree as dotted overrides, so every node gets the same values."""
    from fl_swarm_agent.config import flat_items

    items = flat_items(config)
    return [
        f"{key}={json.dumps(list(v) if isinstance(v, tuple) else v)}" for key, v in items.items()
    ]


def graph_specs(
    run: RunConfig,
    *,
    resume: bool,
    step_timeout_s: float,
    federated_params: Mapping[str, Any],
    agent_params: Mapping[str, Any] | None = None,
) -> list[ProcessSpec]:
    """The swarm's processes (sim node, aggregator, one agent per robot) as ``ros2 run`` would
    start them; aggregator and agents carry the command that resumes them after a crash."""
    from fl_swarm_msgs_py.topics import robot_namespace

    learning, logs = run.learning, run.run_dir / "logs"
    overrides = learning_overrides(learning)
    threads = {"OMP_NUM_THREADS": "1", "PYTHONUNBUFFERED": "1"}
    sim_params = {**dataclasses.asdict(run.sim), "step_timeout_s": step_timeout_s}
    specs = [
        ProcessSpec(
            "sim_node",
            node_argv("fl_swarm_sim", "sim_node", None, sim_params),
            logs / "sim_node.log",
            threads,
        )
    ]
    nodes: list[tuple[str, str, str | None, dict[str, Any]]] = [
        (
            "aggregator_node",
            "fl_swarm_aggregator",
            None,
            {"overrides": overrides, "run_dir": str(run.run_dir / "aggregator")},
        )
    ]
    for robot in range(learning.training.num_robots):
        params = {
            "robot_id": robot,
            "overrides": overrides,
            "run_dir": str(run.run_dir),
            "use_sim_time": True,
            **(agent_params or {}),
        }
        nodes.append((f"agent_node_{robot}", "fl_swarm_agent", robot_namespace(robot), params))
    for name, package, namespace, params in nodes:
        executable = name if namespace is None else "agent_node"
        full = {**params, **federated_params}
        specs.append(
            ProcessSpec(
                name,
                node_argv(package, executable, namespace, {**full, "resume": resume}),
                logs / f"{name}.log",
                threads,
                restart_argv=node_argv(package, executable, namespace, {**full, "resume": True}),
            )
        )
    return specs


def train_graph(
    run: RunConfig,
    *,
    resume: bool,
    step_timeout_s: float = 10.0,
    domain_id: int | None = None,
    swarm_key_file: str = "",
    transport: str = DDS,
    transfer_deadline_s: float | None = None,
    restarts: int = 0,
    checkpoint_every: int | None = None,
    place: Callable[[ProcessSpec], ProcessSpec] | None = None,
) -> dict[str, Any]:
    """Start the swarm as separate processes, follow it until every robot is done.

    The children run on a freshly claimed ROS domain, or on ``domain_id`` when one is given
    (to watch the run from another terminal); discovery stays on localhost either way.
    ``swarm_key_file`` and ``transport`` go to the aggregator and every agent (their
    parameters of the same names). An aggregator or agent that dies is started again with
    ``resume:=true``, up to ``restarts`` times in all (0: a death stops the run); the sim node
    is never restarted (its episodes cannot resume). ``place`` may rewrite each child's spec
    (``argv`` and ``restart_argv``) before it starts, e.g. to run it in another network
    namespace (``tests/netns.py``). ``checkpoint_every`` is the agents' parameter (episodes
    between checkpoints; None: the node's default): a restarted agent resumes from its last.
    """
    if checkpoint_every is not None and checkpoint_every < 0:
        raise LaunchError(f"--checkpoint-every must be >= 0, got {checkpoint_every}")
    if transport not in TRANSPORTS:
        raise LaunchError(f"--transport must be one of {TRANSPORTS}, got {transport!r}")
    federated_params: dict[str, Any] = {"transport": transport}
    if transfer_deadline_s is not None:
        problem = transport_parameter_problem(transport, transfer_deadline_s)
        if problem is not None:
            raise LaunchError(f"--transfer-deadline: {problem}")
        federated_params["transfer_deadline_s"] = transfer_deadline_s
    # An empty string cannot be written as "-p name:=" on a command line: pass it only if set.
    if swarm_key_file:
        _swarm_key(swarm_key_file)  # refuse a bad key here, not in N child processes
        federated_params["swarm_key_file"] = str(Path(swarm_key_file).resolve())
    from fl_swarm_msgs_py.isolation import DomainClaim, localhost_ros_environment

    claim: DomainClaim | None = None
    if domain_id is None:
        claim = isolate_ros_environment()
        domain_id = claim.domain_id
    else:
        os.environ.update(localhost_ros_environment(domain_id))
    learning = run.learning
    logs = run.run_dir / "logs"
    total = learning.training.episodes * learning.training.num_robots
    print(
        f"fl-swarm: graph run on ROS_DOMAIN_ID={domain_id} (localhost only), logs in {logs}",
        file=sys.stderr,
    )
    progress = Progress(total)
    started = time.monotonic()
    agent_params = {} if checkpoint_every is None else {"checkpoint_every": checkpoint_every}
    specs = graph_specs(
        run,
        resume=resume,
        step_timeout_s=step_timeout_s,
        federated_params=federated_params,
        agent_params=agent_params,
    )
    try:
        restarted: list[tuple[str, int]] = []
        with Supervisor(max_restarts=restarts) as supervisor:
            for spec in specs:
                supervisor.start(place(spec) if place is not None else spec)
            while True:
                supervisor.check()
                for name, code in supervisor.restarts[len(restarted) :]:
                    progress.note(f"{name} exited with code {code}: restarted with resume:=true")
                restarted = list(supervisor.restarts)
                counts = episodes_done(run.run_dir)
                done = sum(min(c, learning.training.episodes) for c in counts.values())
                progress.update(done, *_live_from_disk(run))
                if len(counts) == learning.training.num_robots and all(
                    c >= learning.training.episodes for c in counts.values()
                ):
                    # The agents write their final checkpoint right after the last episode.
                    _wait_for_final_checkpoints(run, deadline_s=60.0)
                    break
                time.sleep(0.5)
    except ChildFailedError as failure:
        progress.close()
        tail = _tail(failure.log_path)
        raise LaunchError(
            f"{failure}\n--- last lines of {failure.log_path} ---\n{tail}"
        ) from failure
    except KeyboardInterrupt:
        progress.close()
        raise
    finally:
        if claim is not None:
            claim.release()
    progress.update(total, *_live_from_disk(run), force=True)
    progress.close()
    # A resumed graph run's wall time is this launch's only: the nodes' clocks restart with it.
    return finish_run(
        run,
        time.monotonic() - started,
        "graph",
        transport=transport,
        restarts=restarted,
        resumed=resume,
    )


def _live_from_disk(run: RunConfig) -> tuple[float, float, float]:
    """Average reward, success share and megabytes so far, from the robots' episode logs."""
    from fl_swarm_sim.reports import load_episodes

    live = LiveMetrics()
    for record in sorted(load_episodes(run.run_dir), key=lambda r: r.wall_time_s):
        live.add(record)
    return live.average_reward, live.success, live.megabytes


def _wait_for_final_checkpoints(run: RunConfig, deadline_s: float) -> None:
    from fl_swarm_agent.robot import CONTROLLER_STATE_FILE
    from fl_swarm_agent.run_artifacts import robot_dir

    deadline = time.monotonic() + deadline_s
    episodes = run.learning.training.episodes
    while time.monotonic() < deadline:
        ready = 0
        for robot in range(run.learning.training.num_robots):
            pointer = robot_dir(run.run_dir, robot) / "checkpoints" / "latest"
            if pointer.is_file():
                name = pointer.read_text().strip()
                state = pointer.parent / name / CONTROLLER_STATE_FILE
                if state.is_file() and json.loads(state.read_text())["episodes_done"] >= episodes:
                    ready += 1
        if ready == run.learning.training.num_robots:
            return
        time.sleep(0.2)
    raise LaunchError(f"the final checkpoints did not appear within {deadline_s:.0f} s")


def _tail(path: Path, lines: int = 15) -> str:
    try:
        return "\n".join(path.read_text(errors="replace").splitlines()[-lines:])
    except OSError:
        return "(no log)"


def finish_run(run: RunConfig, wall_time_s: float, how: str, **extra: Any) -> dict[str, Any]:
    summary = write_report(
        run.run_dir,
        extra={
            "strategy": run.learning.federated.strategy,
            "seed": run.learning.seed,
            "how": how,
            "wall_time_s": wall_time_s,
            **extra,
        },
        budget_bytes=run.learning.federated.budget_bytes,
    )
    return summary


# ------------------------------------------------------------------------------ evaluate
def evaluate_run(
    run_dir: Path,
    *,
    episodes: int = 20,
    layouts: Sequence[str] | None = None,
    animate: bool = False,
    max_steps: int | None = None,
) -> dict[str, Any]:
    """Evaluation episodes of every robot's final policy; success rate and completion time.
    Written to ``evaluation.json``, or ``evaluation-steps<N>.json`` with another time limit."""
    from fl_swarm_sim.evaluation import evaluate_policies, evaluation_json
    from fl_swarm_sim.layouts import UNSEEN_LAYOUT

    if max_steps is not None and max_steps < 1:
        raise LaunchError(f"--steps must be >= 1, got {max_steps}")
    learning, sim_values = load_run_config(run_dir / CONFIG_YAML)
    train_layout = sim_values.get("layout", SimNodeConfig().layout)
    layouts = list(layouts or [train_layout, UNSEEN_LAYOUT])
    results = evaluate_policies(
        run_dir,
        learning,
        sim_values,
        layouts=layouts,
        episodes=episodes,
        animate=animate,
        max_steps=max_steps,
    )
    name = evaluation_json(learning, max_steps)
    results["file"] = name
    (run_dir / name).write_text(json.dumps(results, indent=2))
    return results


# ------------------------------------------------------------------------------ compare
def compare_runs(run_dirs: Sequence[Path], out: Path) -> Path:
    from fl_swarm_sim.compare import write_comparison

    return write_comparison(run_dirs, out)


# ------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fl-swarm", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)

    train = commands.add_parser("train", help="train a simulated swarm")
    train.add_argument("--config", type=Path, help="YAML: learning tree + optional 'sim:' section")
    train.add_argument("--in-process", action="store_true", help="one process, no ROS")
    train.add_argument("--strategy", choices=["iddpg", "snddpg", "seddpg", "flddpg"])
    train.add_argument("--robots", type=int, help="N (paper: 4)")
    train.add_argument("--episodes", type=int, help="M per robot (paper: 120)")
    train.add_argument("--steps", type=int, help="T, steps per episode (paper: 1024)")
    train.add_argument("--seed", type=int)
    train.add_argument("--tau", type=float, help="soft weight update τ (0 = hard FedAvg)")
    train.add_argument("--sync-period", type=int, help="T_wa in episodes (0 = from the budget)")
    train.add_argument("--budget-mb", type=float, help="communication budget [MB] (0 = none)")
    train.add_argument("--encoding", choices=["float32", "float16", "int8"])
    train.add_argument("--layout", help="training layout name or YAML file")
    train.add_argument("--set", action="append", metavar="KEY=VALUE", help="any config key")
    train.add_argument("--name", help="run directory name (default: time-strategy-seed)")
    train.add_argument("--runs-dir", default=str(DEFAULT_RUNS_DIR))
    train.add_argument(
        "--resume",
        action="store_true",
        help="continue the run --name with its saved config.yaml: a graph run from its nodes' "
        "checkpoints, an in-process run from its latest snapshot",
    )
    train.add_argument(
        "--snapshot-every",
        type=float,
        default=DEFAULT_SNAPSHOT_EVERY_S,
        metavar="S",
        help="with --in-process: snapshot the whole swarm every S seconds, for --resume "
        f"(default {DEFAULT_SNAPSHOT_EVERY_S:g}; 0: none)",
    )
    train.add_argument(
        "--domain-id", type=int, help="ROS domain for the graph (default: a free one)"
    )
    train.add_argument(
        "--swarm-key",
        metavar="FILE",
        default="",
        help="HMAC-SHA256 key file for every federated message (default: no authentication)",
    )
    train.add_argument(
        "--transport",
        choices=TRANSPORTS,
        default=DDS,
        help="how the graph's nodes carry federated payloads: dds (default) or chunked "
        "(acknowledged chunks, for slow or lossy radio links)",
    )
    train.add_argument(
        "--transfer-deadline",
        type=float,
        default=None,
        metavar="S",
        help="with --transport chunked: seconds an upload or download may take before its "
        "sender reports it failed (default: the nodes' transfer_deadline_s, 60)",
    )
    train.add_argument(
        "--restarts",
        type=int,
        default=0,
        metavar="N",
        help="restart a crashed aggregator or agent with resume:=true, up to N times in all "
        "(default 0: a crash stops the run)",
    )
    train.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        metavar="EPISODES",
        help="agents checkpoint every this many episodes (default 10; 0: only at the end); a "
        "restarted agent resumes from its last checkpoint",
    )
    train.add_argument(
        "--evaluate",
        type=int,
        default=0,
        metavar="EPISODES",
        help="then evaluate with this many episodes per robot",
    )

    evaluate = commands.add_parser("evaluate", help="evaluate a trained run")
    evaluate.add_argument("run", type=Path)
    evaluate.add_argument("--episodes", type=int, default=20, help="per robot and layout")
    evaluate.add_argument("--layouts", nargs="+", help="default: training layout + eval_real_4x3")
    evaluate.add_argument(
        "--steps",
        type=int,
        help="time limit in control steps (default: the training episodes'); "
        "results go to evaluation-steps<N>.json",
    )
    evaluate.add_argument(
        "--animate", action="store_true", help="also a GIF of one episode per layout (eval_*.gif)"
    )

    compare = commands.add_parser("compare", help="put runs side by side")
    compare.add_argument("runs", type=Path, nargs="+")
    compare.add_argument("--out", type=Path, default=Path("runs/comparison"))

    experiment = commands.add_parser(
        "experiment", help="the paper's experiment: every strategy × seeds, then a report"
    )
    experiment.add_argument("experiment", choices=["paper"])
    experiment.add_argument("--out", type=Path, help="results folder (runs/experiment-paper)")
    experiment.add_argument("--jobs", type=int, default=2, help="runs at a time (default 2)")
    experiment.add_argument("--graph", action="store_true", help="train through the ROS graph")
    experiment.add_argument(
        "--snapshot-every",
        type=float,
        default=None,
        metavar="S",
        help="in-process runs snapshot themselves every S seconds, so a rerun resumes them "
        f"(default {DEFAULT_SNAPSHOT_EVERY_S:g})",
    )
    experiment.add_argument("--scale", default="paper", help="paper (default), make_run, smoke")
    experiment.add_argument("--episodes", type=int, help="override the scale's episodes")
    experiment.add_argument("--steps", type=int, help="override the scale's steps per episode")
    experiment.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 (paper: 3)")
    experiment.add_argument("--only", nargs="+", metavar="CONFIG", help="e.g. iddpg flddpg_hard")
    experiment.add_argument(
        "--recipe",
        default="paper",
        help="paper (default: the paper's method), improved or improved_v_floor",
    )
    experiment.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="any config key, for every run"
    )
    experiment.add_argument(
        "--fit-exploration",
        action="store_true",
        help="decay the random-action probability over the runs' length to the paper's end "
        "value (2 %%), not over the paper's 120 × 1024 steps",
    )
    experiment.add_argument(
        "--report-only", action="store_true", help="rebuild the report from the finished runs"
    )
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "train":
            if args.snapshot_every < 0:
                raise LaunchError(f"--snapshot-every must be >= 0 s, got {args.snapshot_every:g}")
            if args.restarts < 0:
                raise LaunchError(f"--restarts must be >= 0, got {args.restarts}")
            if args.in_process and args.restarts:
                raise LaunchError(
                    "--restarts restarts crashed node processes; an in-process run has none"
                )
            if args.in_process and args.transport != DDS:
                raise LaunchError(
                    f"--transport {args.transport} chooses how the graph's nodes carry federated "
                    "payloads; an in-process run hands them over in memory and has no transport "
                    "(drop --in-process or --transport)"
                )
            run = resolve_resumed_config(args) if args.resume else resolve_config(args)
            claim = _claim(run.run_dir)
            prepare_run_dir(run, resume=args.resume)
            how = "in-process" if args.in_process else "ROS graph"
            print(
                f"fl-swarm: training {run.learning.federated.strategy} with "
                f"{run.learning.training.num_robots} robots × {run.learning.training.episodes} "
                f"episodes ≤ {run.learning.training.steps_per_episode} steps ({how}) "
                f"→ {run.run_dir}",
                file=sys.stderr,
            )
            summary = (
                train_in_process(
                    run,
                    swarm_key_file=args.swarm_key,
                    resume=args.resume,
                    snapshot_every_s=args.snapshot_every,
                )
                if args.in_process
                else train_graph(
                    run,
                    resume=args.resume,
                    domain_id=args.domain_id,
                    swarm_key_file=args.swarm_key,
                    transport=args.transport,
                    transfer_deadline_s=args.transfer_deadline,
                    restarts=args.restarts,
                    checkpoint_every=args.checkpoint_every,
                )
            )
            _print_summary(run.run_dir, summary)
            if args.evaluate:
                _print_evaluation(run.run_dir, evaluate_run(run.run_dir, episodes=args.evaluate))
            claim.release()
        elif args.command == "evaluate":
            if not (args.run / CONFIG_YAML).is_file():
                raise LaunchError(f"{args.run} is not a run: it has no {CONFIG_YAML}")
            claim = _claim(args.run)
            _print_evaluation(
                args.run,
                evaluate_run(
                    args.run,
                    episodes=args.episodes,
                    layouts=args.layouts,
                    animate=args.animate,
                    max_steps=args.steps,
                ),
            )
            claim.release()
        elif args.command == "experiment":
            from fl_swarm_sim.experiment import ExperimentError, experiment_main

            try:
                return experiment_main(args, sys.argv if argv is None else ["fl-swarm", *argv])
            except ExperimentError as error:
                raise LaunchError(str(error)) from error
        elif args.command == "compare":
            out = compare_runs(args.runs, args.out)
            print(f"fl-swarm: comparison in {out}", file=sys.stderr)
    except LaunchError as error:
        print(f"fl-swarm: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("fl-swarm: interrupted; every process was stopped", file=sys.stderr)
        return 130
    return 0


def _claim(run_dir: Path) -> RunClaim:
    """Hold ``run_dir`` for this command (released when the process ends, however)."""
    try:
        return claim_run(run_dir)
    except RunBusyError as error:
        raise LaunchError(str(error)) from error


def _print_summary(run_dir: Path, summary: dict[str, Any]) -> None:
    print(
        f"fl-swarm: done in {summary.get('wall_time_s', 0):.0f} s — final average reward "
        f"{summary.get('final_average_reward', math.nan):.1f}, N_ci "
        f"{summary.get('catastrophic_interference')}, failed agents "
        f"{summary.get('failed_agents')}, {summary.get('bytes_total', 0) / 1e6:.2f} MB sent",
        file=sys.stderr,
    )
    print(f"fl-swarm: summary {run_dir / 'summary.json'}", file=sys.stderr)
    print(f"fl-swarm: plots   {run_dir / 'reward_curve.png'} (and bytes.png, ...)", file=sys.stderr)


def _print_evaluation(run_dir: Path, results: dict[str, Any]) -> None:
    for layout, result in results["layouts"].items():
        print(
            f"fl-swarm: evaluation in {layout}: success {100 * result['success_rate']:.0f}% "
            f"over {result['episodes']} episodes, completion time "
            f"{result['completion_time_s']:.1f} s, trajectories {result.get('picture', '-')}",
            file=sys.stderr,
        )
    name = results.get("file", EVALUATION_JSON)
    print(f"fl-swarm: evaluation {run_dir / name}", file=sys.stderr)


if __name__ == "__main__":
    raise SystemExit(main())
