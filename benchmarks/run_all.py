"""Run every benchmark script in this folder, one after another, on an isolated ROS domain.

Each ``bench_*.py`` prints its own table and writes ``benchmarks/results/<name>.json``; this
runner adds the wall time of each and a one-line verdict. Usage: ``make bench`` or
``python benchmarks/run_all.py [name ...]`` (names without ``bench_`` and ``.py``).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

from fl_swarm_msgs_py.isolation import isolate_ros_environment

HERE = Path(__file__).resolve().parent


def main(argv: list[str]) -> int:
    claim = isolate_ros_environment()
    wanted = set(argv)
    scripts = sorted(
        path
        for path in HERE.glob("bench_*.py")
        if not wanted or path.stem.removeprefix("bench_") in wanted
    )
    if not scripts:
        print(f"no benchmark matches {sorted(wanted)}", file=sys.stderr)
        return 2
    env = dict(os.environ, OMP_NUM_THREADS="1")
    failures = []
    for index, script in enumerate(scripts, start=1):
        print(f"\n=== [{index}/{len(scripts)}] {script.name} ===", flush=True)
        started = time.monotonic()
        result = subprocess.run([sys.executable, str(script)], env=env, cwd=HERE.parent)
        elapsed = time.monotonic() - started
        verdict = "ok" if result.returncode == 0 else f"FAILED (exit {result.returncode})"
        print(f"=== {script.name}: {verdict} in {elapsed:.1f} s ===", flush=True)
        if result.returncode != 0:
            failures.append(script.name)
    claim.release()
    print(f"\nresults in {HERE / 'results'}; failed: {failures or 'none'}")
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
