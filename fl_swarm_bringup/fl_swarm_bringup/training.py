"""Training a swarm: in one process without ROS, or as the ROS graph of separate node processes.

``train_graph`` starts the sim node, N agent nodes and the aggregator as separate OS processes
(the executables ``ros2 run`` would start, found through the ament index) on a ROS domain no
other run uses, with discovery limited to this machine; ``train_in_process`` runs the same
components in one process (:mod:`fl_swarm_bringup.in_process`), for fast experiments.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import sys
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from fl_swarm_agent.run_log import EpisodeRecord
from fl_swarm_bringup.node_set import (
    DEFAULT_STEP_TIMEOUT_S,
    NODE_ENVIRONMENT,
    RECORDER_NODE,
    SIM_NODE,
    NodeSpec,
    RecordingRequest,
    graph_nodes,
    node_argv,
)
from fl_swarm_bringup.progress import LiveMetrics, Progress, clock
from fl_swarm_bringup.reports import SUMMARY_JSON, episodes_done, write_report
from fl_swarm_bringup.run_config import LaunchError, RunConfig
from fl_swarm_bringup.supervisor import ChildFailedError, ProcessSpec, Supervisor
from fl_swarm_msgs_py.isolation import isolate_ros_environment
from fl_swarm_msgs_py.transport import DDS, TRANSPORTS, transport_parameter_problem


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
    snapshots); ``resume``: go on from its latest snapshot (:mod:`fl_swarm_bringup.snapshot`)."""
    import torch

    from fl_swarm_agent.run_artifacts import RobotRunFiles
    from fl_swarm_bringup.in_process import InProcessSwarm
    from fl_swarm_bringup.snapshot import (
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
            f"{len(live.rewards)} of {total} episodes done, {clock(resumed.elapsed_s)} trained"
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


RECORDING_MCAP = "recording.mcap"
"""A graph run's recording of its ROS traffic (``fl-swarm train --record``)."""


def graph_specs(
    run: RunConfig,
    *,
    resume: bool,
    step_timeout_s: float,
    federated_params: Mapping[str, Any],
    agent_params: Mapping[str, Any] | None = None,
    recording: RecordingRequest | None = None,
) -> list[ProcessSpec]:
    """The swarm's processes (:func:`~fl_swarm_bringup.node_set.graph_nodes`) as ``ros2 run``
    would start them; aggregator and agents carry the command that resumes them after a crash."""
    logs = run.run_dir / "logs"
    specs = []
    for node in graph_nodes(
        run,
        step_timeout_s=step_timeout_s,
        federated_params=federated_params,
        agent_params=agent_params,
        recording=recording,
    ):

        def argv(resumed: bool, node: NodeSpec = node) -> list[str]:
            params = node.start_parameters(resume=resumed)
            return node_argv(node.package, node.executable, node.namespace, params)

        specs.append(
            ProcessSpec(
                node.name,
                argv(resume),
                logs / f"{node.name}.log",
                NODE_ENVIRONMENT,
                restart_argv=argv(True) if node.restartable else None,
            )
        )
    return specs


def train_graph(
    run: RunConfig,
    *,
    resume: bool,
    step_timeout_s: float = DEFAULT_STEP_TIMEOUT_S,
    domain_id: int | None = None,
    swarm_key_file: str = "",
    transport: str = DDS,
    transfer_deadline_s: float | None = None,
    restarts: int = 0,
    checkpoint_every: int | None = None,
    place: Callable[[ProcessSpec], ProcessSpec] | None = None,
    record_max_mb: float | None = None,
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
    ``record_max_mb``: also record the run's ROS traffic into ``<run>/recording.mcap`` (a
    recorder node, capped at that many MB); the sim starts once the recorder hears every
    agent's command writer, so the recording misses nothing from step 1 on.
    """
    if record_max_mb is not None and record_max_mb <= 0:
        raise LaunchError(f"--record-max-mb must be > 0, got {record_max_mb:g}")
    if record_max_mb is not None and resume:
        raise LaunchError(
            "--record with --resume: a resumed run would overwrite the first part's recording; "
            "record a fresh run"
        )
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
    recording = None
    recording_incomplete: str | None = None
    if record_max_mb is not None:
        recording = RecordingRequest(
            run.run_dir / RECORDING_MCAP,
            record_max_mb,
            logs / "recorder.ready",
            logs / "recorder.progress.json",
        )
        recording.ready_file.unlink(missing_ok=True)
        recording.progress_file.unlink(missing_ok=True)
    specs = graph_specs(
        run,
        resume=resume,
        step_timeout_s=step_timeout_s,
        federated_params=federated_params,
        agent_params=agent_params,
        recording=recording,
    )
    try:
        restarted: list[tuple[str, int]] = []
        with Supervisor(max_restarts=restarts) as supervisor:
            # With a recorder, the sim (without which nothing moves) starts once it is ready.
            held = [s for s in specs if recording is not None and s.name == SIM_NODE]
            for spec in specs:
                if spec not in held:
                    supervisor.start(place(spec) if place is not None else spec)
            if recording is not None:
                _wait_for_recorder(supervisor, recording, timeout_s=RECORDER_READY_TIMEOUT_S)
                for spec in held:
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
                    if recording is not None:
                        recording_incomplete = _finish_recording(
                            supervisor, recording, learning.training.num_robots
                        )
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
    extra: dict[str, Any] = {}
    if recording is not None:
        extra = recording_summary(recording.path)
        if recording_incomplete is not None:
            extra["recording_note"] += f"; {recording_incomplete}"
        print(f"fl-swarm: recording {recording.path} ({extra['recording_note']})", file=sys.stderr)
    # A resumed graph run's wall time is this launch's only: the nodes' clocks restart with it.
    return finish_run(
        run,
        time.monotonic() - started,
        "graph",
        transport=transport,
        restarts=restarted,
        resumed=resume,
        **extra,
    )


RECORDER_READY_TIMEOUT_S = 120.0
"""How long the sim is held back for the recorder to hear every command writer (DDS discovery
takes seconds; the agents' start-up, torch included, more on a loaded machine)."""


def _wait_for_recorder(
    supervisor: Supervisor, recording: RecordingRequest, *, timeout_s: float
) -> None:
    deadline = time.monotonic() + timeout_s
    while not recording.ready_file.is_file():
        supervisor.check()
        if time.monotonic() > deadline:
            raise LaunchError(
                f"the recorder did not hear every agent's command writer within {timeout_s:g} s "
                f"(see {recording.ready_file.parent / (RECORDER_NODE + '.log')})"
            )
        time.sleep(0.1)


RECORDER_DRAIN_TIMEOUT_S = 30.0
"""How long the recorder may take to record the sim's last step once the sim has stopped."""


def _finish_recording(
    supervisor: Supervisor, recording: RecordingRequest, num_robots: int
) -> str | None:
    """Stop the sim, then wait for the recorder to hold its last step whole (every robot's scan
    and pose at one stamp): stopped together, the recorder can lose messages still on their way
    (a CI run's recording ended on a scan without its pose). None, or what is missing."""
    from fl_swarm_bringup.recording import complete_step_ns

    supervisor.stop(SIM_NODE)  # it stops between callbacks: its last step is published whole
    deadline = time.monotonic() + RECORDER_DRAIN_TIMEOUT_S
    progress: dict[str, Any] = {}
    while time.monotonic() < deadline:
        supervisor.check(allowed_to_exit=(SIM_NODE,))
        with contextlib.suppress(FileNotFoundError, ValueError):
            progress = json.loads(recording.progress_file.read_text())
        latest = progress.get("latest_ns", {})
        if progress.get("capped") or complete_step_ns(latest, num_robots) is not None:
            return None
        time.sleep(0.1)
    latest = {topic: ns / 1e9 for topic, ns in progress.get("latest_ns", {}).items()}
    return (
        f"the recorder did not record the sim's last step whole within "
        f"{RECORDER_DRAIN_TIMEOUT_S:g} s (latest seconds per topic: {latest})"
    )


def recording_summary(path: Path) -> dict[str, Any]:
    """What ``summary.json`` says of a graph run's recording, read back from the file, and its
    first frame drawn from it beside it (``recording_mcap.png``)."""
    from fl_swarm_bringup.recording import RecordingError, first_frame, read_recording

    picture = path.with_name(path.stem + "_mcap.png")
    try:
        recording = read_recording(path)
        first_frame(path).save_png(picture)
    except RecordingError as error:
        return {"recording": path.name, "recording_error": str(error), "recording_note": str(error)}
    messages = sum(recording.counts.values())
    capped = "capped_at_ns" in recording.metadata
    note = f"{messages} messages, {path.stat().st_size / 1e6:.1f} MB" + (
        f", cut at the {float(recording.metadata['max_bytes']) / 1e6:g} MB cap" if capped else ""
    )
    return {
        "recording": path.name,
        "recording_bytes": path.stat().st_size,
        "recording_messages": messages,
        "recording_capped": capped,
        "recording_picture": picture.name,
        "recording_note": note,
    }


def _live_from_disk(run: RunConfig) -> tuple[float, float, float]:
    """Average reward, success share and megabytes so far, from the robots' episode logs."""
    from fl_swarm_bringup.reports import load_episodes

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
