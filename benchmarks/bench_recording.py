"""An example MCAP recording of a trained swarm, and what recordings cost.

Evaluates a copy of a trained run (its config and checkpoints only, so the run's own evaluation
files stay as they are) with ``--record`` on a few ``test`` episodes per robot, reads every
recording back and writes ``benchmarks/results/recording/``: ``recording.json`` (messages,
bytes, robot-steps and bytes per robot-step of each file, evaluation and recording wall time)
and each evaluation's trajectory picture beside its recording's first instant drawn from the
file.

    python benchmarks/bench_recording.py [--run runs/exp19-after/runs/flddpg-s1] [--episodes 2]
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from fl_swarm_bringup.evaluation import evaluate_run
from fl_swarm_bringup.recording import read_recording
from fl_swarm_msgs_py import topics

RESULTS = Path(__file__).resolve().parent / "results" / "recording"
DEFAULT_RUN = Path("runs/exp19-after/runs/flddpg-s1")  # issue19-best-recipe-after, seed 1
# Without that run (a fresh clone), one like it: the best recipe, seed 1, 120 x 250.
TRAIN_LIKE_IT = [
    "train",
    "--in-process",
    *["--strategy", "flddpg", "--robots", "4", "--episodes", "120", "--steps", "250"],
    *["--seed", "1", "--runs-dir", "runs", "--name", "recording-example"],
    *(
        arg
        for key in (
            "reward.approach_scale=0.1",
            "ddpg.train_every=1",
            "ddpg.batch_size=64",
            "exploration.random_action_decay=0.999877",
        )
        for arg in ("--set", key)
    ),
]


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--run", type=Path, default=DEFAULT_RUN, help="a trained run directory")
    parser.add_argument("--episodes", type=int, default=2, help="test episodes per robot")
    parser.add_argument("--out", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    if args.run == DEFAULT_RUN and not (args.run / "config.yaml").is_file():
        args.run = Path("runs/recording-example")
        if not (args.run / "config.yaml").is_file():
            print(f"{DEFAULT_RUN} is missing: training one like it (about 20 min)", flush=True)
            command = [sys.executable, "-m", "fl_swarm_bringup.cli", *TRAIN_LIKE_IT]
            subprocess.run(command, check=True)
    if not (args.run / "config.yaml").is_file():
        parser.error(f"{args.run} is not a trained run (no config.yaml)")
    args.out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as scratch:
        run = Path(scratch) / args.run.name
        run.mkdir()
        shutil.copy(args.run / "config.yaml", run)
        for robot in sorted(p for p in args.run.glob("robot_*") if (p / "checkpoints").is_dir()):
            shutil.copytree(robot / "checkpoints", run / robot.name / "checkpoints")
        started = time.monotonic()
        results = evaluate_run(run, episodes=args.episodes, modes=("swarm",), record=True)
        seconds = time.monotonic() - started
        files = {}
        for key, entry in results["layouts"].items():
            recording = read_recording(run / entry["recording"])
            scans = sum(n for t, n in recording.counts.items() if t.endswith(f"/{topics.SCAN}"))
            files[entry["recording"]] = {
                "evaluation": key,
                "messages": sum(recording.counts.values()),
                "bytes": entry["recording_bytes"],
                "robot_steps": scans,
                "bytes_per_robot_step": entry["recording_bytes"] / scans,
                "simulated_s": (recording.end_ns - recording.start_ns) / 1e9,
                "counts": recording.counts,
                "success_rate": entry["success_rate"],
            }
            for picture in (entry["picture"], entry["recording_picture"]):
                shutil.copy(run / picture, args.out / picture)
    summary = {
        "command": " ".join(["python benchmarks/bench_recording.py", *argv]),
        "run": str(args.run),
        "episodes_per_robot": args.episodes,
        "mode": "swarm",
        "evaluation_with_recording_wall_s": seconds,
        "files": files,
    }
    (args.out / "recording.json").write_text(json.dumps(summary, indent=2) + "\n")
    for name, figures in files.items():
        print(
            f"{name}: {figures['messages']:,} messages, {figures['bytes'] / 1e6:.2f} MB, "
            f"{figures['bytes_per_robot_step']:.0f} B per robot-step"
        )
    print(f"wrote {args.out / 'recording.json'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
