"""The paper recipe at the paper's scale, seed by seed: FLDDPG, 4 robots, 120 × 1024, in process.

Each seed is one ``fl-swarm train --in-process … --evaluate 50`` (the evaluation protocol in
force, ``test`` episodes, as every run is evaluated), then the files the tables read are copied
from the run directory to ``benchmarks/results/paper-flddpg/s<N>/``: ``config.yaml``,
``summary.json``, ``evaluation.json``, the evaluation and reward pictures and each robot's episode
log (``robot_<K>_episodes.csv``), with the run's output in ``train.log``. A seed with results is
not redone unless ``--force``; a seed whose run directory has a finished training but no
evaluation is only evaluated; a training cut short resumes from its latest snapshot.

Seed 0 is ``paper-flddpg-inproc-issue19`` (issue 19's measurement, alone on the machine with two
torch threads); this script adds seeds beside it. ``--jobs`` seeds run side by side with
``--threads`` torch threads each (default 2 × 1 on this machine's two cores).

    python benchmarks/bench_paper_flddpg.py --seeds 1 2 [--jobs 2] [--threads 1]
"""

from __future__ import annotations

import argparse
import shutil
import subprocess
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor, as_completed
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "results"
OUT = RESULTS / "paper-flddpg"
RECIPE = ["--strategy", "flddpg", "--robots", "4", "--episodes", "120", "--steps", "1024"]
EVALUATION_EPISODES = 50
ROBOTS = 4
COPIED = ("config.yaml", "summary.json", "evaluation.json", "reward_curve.png")


def fl_swarm(*args: str) -> list[str]:
    return [sys.executable, "-m", "fl_swarm_bringup.cli", *args]


def run_seed(seed: int, threads: int, runs_dir: Path, out: Path) -> str:
    """Train (or resume, or only evaluate) seed ``seed``, then copy its files to ``out``."""
    name = f"paper-flddpg-s{seed}"
    run = runs_dir / name
    if (run / "summary.json").exists():
        command = fl_swarm("evaluate", str(run), "--episodes", str(EVALUATION_EPISODES))
    else:
        command = fl_swarm(
            "train",
            "--in-process",
            *RECIPE,
            "--seed",
            str(seed),
            "--set",
            f"training.torch_threads={threads}",
            "--runs-dir",
            str(runs_dir),
            "--name",
            name,
            "--evaluate",
            str(EVALUATION_EPISODES),
            *(["--resume"] if (run / "config.yaml").exists() else []),
        )
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    with (out / "train.log").open("a") as log:
        log.write("$ " + " ".join(command[2:]).replace("fl_swarm_bringup.cli", "fl-swarm") + "\n")
        log.flush()
        done = subprocess.run(command, stdout=log, stderr=subprocess.STDOUT, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{name}: exit {done.returncode}, see {out / 'train.log'}")
    for file in (*COPIED, *(p.name for p in run.glob("eval_*.png"))):
        shutil.copy2(run / file, out / file)
    for robot in range(ROBOTS):
        shutil.copy2(run / f"robot_{robot}" / "episodes.csv", out / f"robot_{robot}_episodes.csv")
    return f"{name}: done in {(time.monotonic() - started) / 60:.1f} min"


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", required=True)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--threads", type=int, default=1, help="torch threads per run")
    parser.add_argument("--runs-dir", type=Path, default=Path("runs"))
    parser.add_argument("--force", action="store_true", help="redo seeds that have results")
    args = parser.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    with (OUT / "command.txt").open("a") as log:
        log.write("python benchmarks/bench_paper_flddpg.py " + " ".join(argv) + "\n")
    todo = []
    for seed in args.seeds:
        if (OUT / f"s{seed}" / "evaluation.json").exists() and not args.force:
            print(f"seed {seed}: done already (--force redoes it)")
        else:
            todo.append(seed)
    print(f"{len(todo)} seeds, {args.jobs} at a time, {args.threads} torch thread(s) each")
    failures = 0
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:  # each seed is its own process
        futures = {
            pool.submit(run_seed, s, args.threads, args.runs_dir, OUT / f"s{s}"): s for s in todo
        }
        for future in as_completed(futures):
            try:
                print(future.result(), flush=True)
            except Exception as error:  # one failed seed must not lose the others
                failures += 1
                print(f"seed {futures[future]}: FAILED: {error}", flush=True)
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
