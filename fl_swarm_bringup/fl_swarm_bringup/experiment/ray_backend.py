"""Runs a plan on a Ray cluster (``fl-swarm experiment ... --backend ray``): each run is one Ray
task running the very ``fl-swarm train ... --evaluate N`` the local pool runs.

- **Files travel with the task**, so workers need no shared filesystem: a task gets the head's
  copy of its run directory (empty, or what a resume needs), trains in a directory of its own,
  and streams back progress, every new snapshot (the whole run directory, packed, as soon as the
  snapshot is committed) and at the end the finished run directory and its log. The head
  unpacks each into ``<out>/runs/<name>`` in place of its previous copy.
- **A worker that dies** (its process killed, its machine lost) fails the task with a Ray system
  error; the head then decides again from its copy what the run needs, exactly as a rerun of the
  local pool does (resume from the latest snapshot it holds, or start over), and submits it
  again, up to ``retries`` times. A run that fails by itself (a non-zero exit) is not retried.
- **Resources**: a task reserves :func:`cpus_per_run` CPUs, what the run keeps busy.
- ``address`` is what ``ray.init`` takes (``auto``, ``ray://host:port``); without it a local
  Ray instance is started on loopback, with no dashboard and no usage reporting, its workers
  not niced (as the local pool's runs), and stopped at the end.
- Ctrl-C cancels every task (its ``fl-swarm`` gets SIGINT, as in a terminal).
"""

from __future__ import annotations

import io
import json
import os
import queue
import shutil
import signal
import subprocess
import sys
import tarfile
import tempfile
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from fl_swarm_agent.durable import LATEST_FILE
from fl_swarm_bringup.experiment.data import ExperimentError
from fl_swarm_bringup.experiment.plan import (
    DONE,
    ExperimentPlan,
    PlannedRun,
    check_plan,
    run_state,
    runs_dir,
)
from fl_swarm_bringup.experiment.runner import (
    RUN_ENVIRONMENT,
    episodes_so_far,
    fl_swarm_executable,
    run_command,
    write_run_timing,
)
from fl_swarm_bringup.progress import ExperimentProgress, RunStatus
from fl_swarm_bringup.run_lock import LOCK_FILE
from fl_swarm_bringup.snapshot import SNAPSHOT_DIR, SWARM_FILE

WORKER_RUNS = Path("/fl-swarm-worker-runs")
"""Stands for the worker's own runs folder in a task's command (replaced on the worker)."""
POLL_S = 1.0
"""How often a task looks at its run's progress and snapshots."""
DEFAULT_RETRIES = 3
LOOPBACK = "127.0.0.1"
GRAPH_RUN_CPUS = 2
"""A graph run's processes (sim, aggregator, one agent per robot) take turns in lockstep: they
keep about two CPUs busy, the in-process run one (one torch thread)."""


def cpus_per_run(graph: bool) -> int:
    return GRAPH_RUN_CPUS if graph else 1


# -- packing a run directory -------------------------------------------------------------------


def pack_run(run_dir: Path) -> bytes:
    """``run_dir`` as a gzipped tar (without its lock file), read while the run may still
    write: a file that vanishes mid-read (an old snapshot pruned) or a snapshot caught half
    written (the archive's ``latest.json`` naming a snapshot whose ``swarm.json`` it lacks:
    the walk listed the snapshot before it was complete and read ``latest.json`` after its
    commit) makes it try again."""
    for attempt in range(PACK_ATTEMPTS):
        buffer = io.BytesIO()
        try:
            with tarfile.open(fileobj=buffer, mode="w:gz") as tar:
                for path in sorted(run_dir.rglob("*")):
                    if path.name == LOCK_FILE or not (path.is_file() or path.is_dir()):
                        continue
                    tar.add(path, arcname=str(path.relative_to(run_dir)), recursive=False)
            archive = buffer.getvalue()
            if _committed_snapshot_is_whole(archive):
                return archive
        except (FileNotFoundError, tarfile.TarError, OSError):
            if attempt == PACK_ATTEMPTS - 1:
                raise
        time.sleep(0.2)
    raise ExperimentError(
        f"{run_dir}: could not pack a consistent copy in {PACK_ATTEMPTS} attempts (its "
        "latest snapshot stayed incomplete)"
    )


PACK_ATTEMPTS = 5


def _committed_snapshot_is_whole(archive: bytes) -> bool:
    """The snapshot ``snapshot/latest.json`` names, if any, is in ``archive`` with its
    ``swarm.json`` (written last, before the commit)."""
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        names = set(tar.getnames())
        latest = f"{SNAPSHOT_DIR}/{LATEST_FILE}"
        if latest not in names:
            return True
        member = tar.extractfile(latest)
        if member is None:
            return False
        try:
            name = json.loads(member.read())["snapshot"]
        except (ValueError, KeyError, TypeError):
            return False
    return f"{SNAPSHOT_DIR}/{name}/{SWARM_FILE}" in names


def unpack_run(archive: bytes, run_dir: Path) -> None:
    """Replace ``run_dir`` by the packed copy: unpacked beside it, then swapped in, so a crash
    leaves either the old copy or the new one."""
    run_dir.parent.mkdir(parents=True, exist_ok=True)
    fresh = Path(tempfile.mkdtemp(prefix=f".{run_dir.name}-", dir=run_dir.parent))
    with tarfile.open(fileobj=io.BytesIO(archive), mode="r:gz") as tar:
        tar.extractall(fresh, filter="data")
    old = run_dir.with_name(f".{run_dir.name}-old")
    shutil.rmtree(old, ignore_errors=True)
    if run_dir.exists():
        run_dir.rename(old)
    fresh.rename(run_dir)
    shutil.rmtree(old, ignore_errors=True)


# -- the task ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Progress:
    episodes: int


@dataclass(frozen=True)
class Snapshot:
    archive: bytes


@dataclass(frozen=True)
class Finished:
    returncode: int
    archive: bytes
    log: str
    elapsed_s: float


def run_task(
    name: str, argv: list[str], archive: bytes | None, episodes: int
) -> Iterator[Progress | Snapshot | Finished]:
    """On a worker: ``fl-swarm <argv>`` on a private copy of run ``name`` (``archive``, or
    nothing), yielding its progress, each committed snapshot, and its end."""
    from fl_swarm_bringup.supervisor import _die_with_parent

    work = Path(tempfile.mkdtemp(prefix="fl-swarm-ray-"))
    runs = work / "runs"
    run_dir = runs / name
    runs.mkdir()
    if archive is not None:
        unpack_run(archive, run_dir)
    argv = [arg.replace(str(WORKER_RUNS), str(runs)) for arg in argv]
    log_path = work / "run.log"
    started = time.monotonic()
    pointer = run_dir / SNAPSHOT_DIR / "latest.json"
    try:
        with log_path.open("w") as log:
            process = subprocess.Popen(
                [str(fl_swarm_executable()), *argv],
                stdout=log,
                stderr=subprocess.STDOUT,
                env={**os.environ, **RUN_ENVIRONMENT},
                preexec_fn=_die_with_parent,  # the worker dies: so does its run
            )
            try:
                seen_episodes, seen_snapshot = -1, pointer.read_text() if pointer.is_file() else ""
                while process.poll() is None:
                    time.sleep(POLL_S)
                    done = episodes_so_far(run_dir, episodes)
                    if done != seen_episodes:
                        seen_episodes = done
                        yield Progress(done)
                    current = pointer.read_text() if pointer.is_file() else ""
                    if current and current != seen_snapshot:
                        seen_snapshot = current
                        yield Snapshot(pack_run(run_dir))
            except BaseException:  # cancelled (KeyboardInterrupt) or torn down
                _interrupt(process)
                raise
        yield Finished(
            process.returncode,
            pack_run(run_dir) if run_dir.is_dir() else b"",
            log_path.read_text(errors="replace"),
            time.monotonic() - started,
        )
    finally:
        shutil.rmtree(work, ignore_errors=True)


def _interrupt(process: subprocess.Popen[bytes]) -> None:
    if process.poll() is None:
        process.send_signal(signal.SIGINT)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


# -- the head ----------------------------------------------------------------------------------


def start_ray(address: str | None) -> Any:
    """Connect to ``address``, or start a local instance on loopback (no dashboard, no usage
    reporting); returns the ``ray`` module."""
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    if address is None:
        # Ray nices its workers (15) below the raylet; the local pool's runs are not niced, and
        # a run is the work asked for: beside other load a niced run barely moves.
        os.environ.setdefault("RAY_worker_niceness", "0")
    try:
        import ray
    except ImportError as error:
        raise ExperimentError(
            f"--backend ray needs Ray: pip install ray at the version requirements.txt pins "
            f"({error})"
        ) from error
    if address is None:
        ray.init(
            include_dashboard=False,
            _node_ip_address=LOOPBACK,
            log_to_driver=False,
            configure_logging=False,
        )
    else:
        ray.init(address=address, log_to_driver=False, configure_logging=False)
    return ray


def run_experiment_ray(
    plan: ExperimentPlan,
    out: Path,
    *,
    address: str | None = None,
    graph: bool = False,
    stream: TextIO | None = None,
    snapshot_every_s: float | None = None,
    retries: int = DEFAULT_RETRIES,
    refresh_s: float = 3.0,
    on_event: Any = None,
) -> list[RunStatus]:
    """As :func:`fl_swarm_bringup.experiment.runner.run_experiment`, each run a Ray task.
    ``on_event(name, event)`` (tests) sees every event the head receives, as it arrives."""
    stream = stream or sys.stderr
    check_plan(out, plan)
    total = plan.robots * plan.episodes
    statuses = {r.name: RunStatus(r.name, "pending", 0, total) for r in plan.runs}
    display = ExperimentProgress(stream)
    (out / "logs").mkdir(parents=True, exist_ok=True)
    ray = start_ray(address)
    events: queue.Queue[tuple[str, Any]] = queue.Queue()
    remote = ray.remote(run_task).options(num_cpus=cpus_per_run(graph), max_retries=0)
    tasks: dict[str, Any] = {}
    attempts: dict[str, int] = {}
    argvs: dict[str, list[str]] = {}

    def submit(run: PlannedRun) -> None:
        argv = run_command(plan, run, out, statuses, display, graph, snapshot_every_s, WORKER_RUNS)
        if argv is None:
            return
        run_dir = runs_dir(out) / run.name
        archive = pack_run(run_dir) if run_dir.is_dir() else None
        argvs[run.name] = argv
        attempts[run.name] = attempts.get(run.name, 0) + 1
        generator = remote.remote(run.name, argv, archive, plan.episodes)
        tasks[run.name] = generator
        status = statuses[run.name]
        status.state, status.started, status.note = "running", time.monotonic(), ""
        threading.Thread(
            target=_follow, args=(ray, run.name, generator, events), daemon=True
        ).start()

    by_name = {run.name: run for run in plan.runs}
    started = shown = time.monotonic()
    try:
        for run in plan.runs:
            submit(run)
        while tasks:
            try:
                name, event = events.get(timeout=refresh_s)
            except queue.Empty:
                name, event = "", None
            if event is not None:
                if on_event is not None:
                    on_event(name, event)
                if isinstance(event, BaseException):
                    del tasks[name]
                    # The worker's own output went with it: the log says what became of it.
                    lost = f"[the task ended: {type(event).__name__}: {event}]\n"
                    write_attempt_log(out, name, argvs[name], lost)
                    if _worker_lost(ray, event) and attempts[name] <= retries:
                        display.note(
                            f"{name}: its worker was lost ({type(event).__name__}); "
                            f"retrying it (attempt {attempts[name] + 1})"
                        )
                        submit(by_name[name])
                    else:
                        statuses[name].finished = time.monotonic()
                        statuses[name].state = "failed"
                        statuses[name].note = f"{type(event).__name__}: {event}"
                        display.note(f"{name}: {statuses[name].note}")
                else:
                    _handle(plan, out, statuses[name], event, argvs[name])
                    if isinstance(event, Finished):
                        del tasks[name]
            now = time.monotonic()
            if event is not None or now - shown >= refresh_s:
                display.show(list(statuses.values()), now, started)
                shown = now
    except KeyboardInterrupt:
        for generator in tasks.values():
            ray.cancel(generator)
        raise
    finally:
        display.close()
        ray.shutdown()
    return list(statuses.values())


def _follow(ray: Any, name: str, generator: Any, events: queue.Queue[tuple[str, Any]]) -> None:
    """A thread per task: hand its events to the head's loop; its failure as the last one."""
    try:
        for ref in generator:
            events.put((name, ray.get(ref)))
    except BaseException as error:  # the task failed: the head decides what that means
        events.put((name, error))


def _worker_lost(ray: Any, error: BaseException) -> bool:
    """A Ray system failure (worker or node gone), not the run's own error."""
    exceptions = ray.exceptions
    lost = (
        exceptions.WorkerCrashedError,
        exceptions.NodeDiedError,
        exceptions.ObjectLostError,
        exceptions.OwnerDiedError,
        exceptions.LocalRayletDiedError,
    )
    return isinstance(error, lost)


def write_attempt_log(out: Path, name: str, argv: list[str], text: str) -> Path:
    """One attempt's command and output in ``<out>/logs/<name>.log`` (a resumed attempt's
    after the earlier ones', as the local pool does)."""
    log_path = out / "logs" / f"{name}.log"
    with log_path.open("a" if "--resume" in argv else "w") as log:
        # The command as the worker ran it, with the head's runs folder for its own.
        shown = " ".join(argv).replace(str(WORKER_RUNS), str(runs_dir(out)))
        log.write(f"$ fl-swarm {shown} (on a Ray worker)\n{text}")
    return log_path


def _handle(
    plan: ExperimentPlan, out: Path, status: RunStatus, event: Any, argv: list[str]
) -> None:
    """Apply one event of a task to the head's copy of its run."""
    run_dir = runs_dir(out) / status.name
    if isinstance(event, Progress):
        status.episodes_done = event.episodes
    elif isinstance(event, Snapshot):
        unpack_run(event.archive, run_dir)  # the head now holds what a retry resumes from
    elif isinstance(event, Finished):
        log_path = write_attempt_log(out, status.name, argv, event.log)
        if event.archive:
            unpack_run(event.archive, run_dir)
        status.finished = time.monotonic()
        status.episodes_done = episodes_so_far(run_dir, plan.episodes)
        if event.returncode == 0 and run_state(run_dir) == DONE:
            status.state, status.note = "done", ""
            write_run_timing(run_dir, argv, event.elapsed_s)
        else:
            status.state = "failed"
            status.note = f"exit {event.returncode}, see {log_path}"
