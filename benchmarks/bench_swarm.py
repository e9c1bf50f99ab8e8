"""Speed of the whole swarm: the ROS graph in lockstep vs the in-process runner, same config.

Both run FLDDPG with the paper's networks (512-512, batch 512) and 4 robots for a fixed number
of episodes; "world steps/s" counts lockstep steps of all robots together (robot-steps/s is
four times that). Writes ``benchmarks/results/swarm.json``.

``python benchmarks/bench_swarm.py``            a short comparison (~5 min)
``python benchmarks/bench_swarm.py --paper``    also the paper-scale run (120 × 1024 × 4), in
                                                process and through the graph (hours on 2 cores)
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

from fl_swarm_sim import launcher
from fl_swarm_sim.reports import load_episodes

RESULTS = Path(__file__).resolve().parent / "results" / "swarm.json"


def run(name: str, runs_dir: Path, episodes: int, steps: int, graph: bool) -> dict[str, object]:
    args = launcher.build_parser().parse_args(
        [
            "train",
            "--robots", "4",
            "--episodes", str(episodes),
            "--steps", str(steps),
            "--strategy", "flddpg",
            "--runs-dir", str(runs_dir),
            "--name", name,
        ]
    )  # fmt: skip
    config = launcher.resolve_config(args)
    launcher.prepare_run_dir(config, resume=False)
    started = time.monotonic()
    summary = (
        launcher.train_graph(config, resume=False) if graph else launcher.train_in_process(config)
    )
    wall = time.monotonic() - started
    records = load_episodes(config.run_dir)
    robot_steps = sum(r.steps for r in records)
    return {
        "how": "graph" if graph else "in-process",
        "episodes_per_robot": episodes,
        "steps_per_episode": steps,
        "robot_steps": robot_steps,
        "wall_time_s": round(wall, 1),
        "robot_steps_per_s": round(robot_steps / wall, 1),
        "world_steps_per_s": round(robot_steps / 4 / wall, 1),
        "final_average_reward": summary.get("final_average_reward"),
    }


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--paper", action="store_true", help="also the paper-scale runs")
    parser.add_argument("--episodes", type=int, default=6)
    parser.add_argument("--steps", type=int, default=256)
    args = parser.parse_args(argv)
    results: dict[str, object] = {"note": "2-core machine; wall time includes process start-up"}
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp)
        short = [
            run("inproc", runs, args.episodes, args.steps, graph=False),
            run("graph", runs, args.episodes, args.steps, graph=True),
        ]
        ratio = short[0]["robot_steps_per_s"] / max(short[1]["robot_steps_per_s"], 1e-9)  # type: ignore[operator]
        results["short"] = short
        results["in_process_over_graph"] = round(ratio, 2)
        if args.paper:
            results["paper_scale"] = [
                run("paper-inproc", runs, 120, 1024, graph=False),
                run("paper-graph", runs, 120, 1024, graph=True),
            ]
    print(f"{'how':<12}{'robot-steps':>12}{'wall s':>9}{'robot-steps/s':>15}{'world steps/s':>15}")
    for row in [*results["short"], *results.get("paper_scale", [])]:  # type: ignore[misc]
        print(
            f"{row['how']:<12}{row['robot_steps']:>12}{row['wall_time_s']:>9}"
            f"{row['robot_steps_per_s']:>15}{row['world_steps_per_s']:>15}"
        )
    print(f"in-process / graph speed: {results['in_process_over_graph']}")
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(results, indent=2))
    print(f"written {RESULTS}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
