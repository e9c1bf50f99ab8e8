"""The loaded-machine check: the ROS-heavy test files, N runs each, while two CPU hogs keep both
cores busy (issue 18: the load under which they failed before).

Two ``python -c 'while True: pass'`` processes run for the whole check (killed at the end, by
their pids). Each run executes every file once, in order, as CI does: ``source
install/setup.bash`` and ``FL_SWARM_CI=1`` (a missing capability fails, never skips), the
``.ros2-tools`` command line on the path when installed. A file with uncommitted changes (another
engineer may be editing it) is run as its committed version, copied beside it for the run.
Runs stop early when the next would end after ``--max-minutes``. Run from a worktree of a
commit (with its own ``make build``), it checks that commit alone, whatever the shared checkout
holds uncommitted. Results (pass/fail counts per
file and per run, the failures' test ids, durations, load averages) are rewritten after every
run, so an interrupted check leaves what it measured.

    python benchmarks/loaded_tests.py [--runs 10] [--max-minutes 70] [--out PATH]

Writes benchmarks/results/loaded_tests.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import re
import shlex
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "loaded_tests.json"
LOGS = Path("/tmp/fl_swarm_loaded_tests")
FILES = (
    "tests/test_graph.py",
    "tests/test_graph_hostile.py",
    "fl_swarm_sim/test/test_sim_node.py",
    "fl_swarm_agent/test/test_agent_node.py",
    "fl_swarm_agent/test/test_agent_sensor_faults.py",
    "tests/test_radio_swarm.py",
    "tests/test_lossy_link.py",
)
"""Issue 18's ROS-heavy files: graph, hostile graph, sim node, agent node, sensor faults,
radio, lossy link."""
HOG = "while True: pass"
HOGS = 2
_SUMMARY = re.compile(r"(\d+) (passed|failed|skipped|errors?|xfailed|xpassed|deselected)")


def git(*args: str) -> str:
    return subprocess.run(
        ["git", *args], cwd=ROOT, check=True, capture_output=True, text=True
    ).stdout.strip()


def committed_copy(path: str) -> tuple[str, str | None]:
    """The file to run for ``path``: itself, or its committed version copied beside it when
    the working copy differs from HEAD (returned as the second item, to remove after)."""
    dirty = subprocess.run(["git", "diff", "--quiet", "HEAD", "--", path], cwd=ROOT).returncode
    if dirty == 0:
        return path, None
    copy = str(Path(path).with_name(f"_loaded_head_{Path(path).name}"))
    (ROOT / copy).write_text(git("show", f"HEAD:{path}") + "\n", encoding="utf-8")
    return copy, copy


def run_file(path: str, log: Path) -> dict[str, Any]:
    target, temporary = committed_copy(path)
    tools = ROOT / ".ros2-tools"
    setup = "source install/setup.bash"
    if tools.is_dir():
        setup += f' && export PATH="{tools}/bin:$PATH" PYTHONPATH="{tools}:${{PYTHONPATH:-}}"'
    pytest = f"{sys.executable} -m pytest -q -p no:cacheprovider -rfEs {shlex.quote(target)}"
    started = time.monotonic()
    try:
        with open(log, "w") as out:
            code = subprocess.run(
                ["bash", "-c", f"{setup} && exec {pytest}"],
                cwd=ROOT,
                env={**os.environ, "FL_SWARM_CI": "1"},
                stdout=out,
                stderr=subprocess.STDOUT,
            ).returncode
    finally:
        if temporary is not None:
            (ROOT / temporary).unlink(missing_ok=True)
    text = log.read_text(errors="replace")
    lines = text.strip().splitlines()
    counts = {kind.rstrip("s"): int(n) for n, kind in _SUMMARY.findall(lines[-1] if lines else "")}
    failures = [line for line in lines if line.startswith(("FAILED", "ERROR"))]
    return {
        "ok": code == 0,
        "exit_code": code,
        "passed": counts.get("passed", 0),
        "failed": counts.get("failed", 0),
        "errors": counts.get("error", 0),
        "skipped": counts.get("skipped", 0),
        "seconds": round(time.monotonic() - started, 1),
        "ran": "committed copy (working copy differed)" if temporary else "working copy",
        "failures": failures,
        "log": str(log),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=10)
    parser.add_argument("--max-minutes", type=float, default=70.0)
    parser.add_argument("--out", type=Path, default=RESULTS)
    parser.add_argument("files", nargs="*", default=list(FILES))
    args = parser.parse_args()
    # Started in the background (``nohup ... &``), this process inherits SIGINT ignored, and an
    # ignored signal stays ignored across exec: the Ctrl-C test's fl-swarm would then ignore
    # the SIGINT it is sent (a handled signal is reset to the default on exec instead).
    signal.signal(signal.SIGINT, signal.default_int_handler)
    LOGS.mkdir(parents=True, exist_ok=True)
    command = "benchmarks/loaded_tests.py " + " ".join(
        [f"--runs {args.runs}", f"--max-minutes {args.max_minutes:g}"]
        + ([] if args.files == list(FILES) else args.files)
    )
    hogs = [subprocess.Popen([sys.executable, "-c", HOG]) for _ in range(HOGS)]
    started = time.monotonic()
    result: dict[str, Any] = {
        "command": command,
        "load": f"{HOGS} processes running {HOG!r} for the whole check",
        "environment": "source install/setup.bash; FL_SWARM_CI=1",
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "checkout": str(ROOT),
        "commit": git("rev-parse", "HEAD"),
        "started": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "files": list(args.files),
        "runs": [],
    }
    try:
        for number in range(1, args.runs + 1):
            done = result["runs"]
            if done:
                mean = sum(r["seconds"] for r in done) / len(done)
                if time.monotonic() - started + mean > args.max_minutes * 60:
                    result["stopped_early"] = (
                        f"run {number} would end after {args.max_minutes:g} minutes"
                    )
                    break
            run_started = time.monotonic()
            load_start = os.getloadavg()
            files = {}
            for path in args.files:
                log = LOGS / f"run{number:02d}_{Path(path).stem}.log"
                files[path] = run_file(path, log)
                state = "ok" if files[path]["ok"] else "FAILED"
                print(f"run {number}: {path}: {state} ({files[path]['seconds']} s)", flush=True)
            done.append(
                {
                    "run": number,
                    "commit": git("rev-parse", "HEAD"),
                    "seconds": round(time.monotonic() - run_started, 1),
                    "load_average_start": load_start,
                    "load_average_end": os.getloadavg(),
                    "files": files,
                }
            )
            result["per_file"] = {
                path: {
                    "runs_passed": sum(r["files"][path]["ok"] for r in done),
                    "runs": len(done),
                }
                for path in args.files
            }
            result["runs_all_passed"] = sum(all(f["ok"] for f in r["files"].values()) for r in done)
            result["minutes"] = round((time.monotonic() - started) / 60, 1)
            args.out.write_text(json.dumps(result, indent=2) + "\n")
        args.out.write_text(json.dumps(result, indent=2) + "\n")  # with an early stop's reason
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    print(json.dumps(result.get("per_file", {}), indent=2))
    return 0 if result["runs"] and result["runs_all_passed"] == len(result["runs"]) else 1


if __name__ == "__main__":
    raise SystemExit(main())
