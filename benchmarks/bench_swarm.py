"""Speed of the whole swarm: the ROS graph in lockstep vs the in-process runner, same config.

Both run FLDDPG with the paper's networks (512-512, batch 512) and 4 robots for a fixed number
of episodes; "world steps/s" is robot steps / 4 per second, the same work both ways (the sim
node counts more steps: a robot that waits for a round or has finished still stands in the
world). Each run records its wall time from launch to the end, its start-up (graph:
launch to the sim node's first lockstep step; in process: building the swarm), the rate without
the start-up, the CPU seconds of all its processes and the 1-minute load average before it.
A robot trains only after its first 512 steps (``ddpg.learning_starts``), so a run of a few
hundred steps per robot measures stepping more than learning. Writes
``benchmarks/results/swarm.json``.

``python benchmarks/bench_swarm.py``              20 episodes ≤ 256 steps each way (~4 min)
``python benchmarks/bench_swarm.py --repeats 3``  in process and graph interleaved 3 times;
                                                  the ratios of each pair and their median
``python benchmarks/bench_swarm.py --paper``      also the paper-scale run (120 × 1024 × 4), in
                                                  process and through the graph (hours on 2 cores)

``--episodes``/``--steps``/``--sync-period`` change the runs' shape (a run of 20 episodes gets a
sync every episode from the budget, the paper's 120 one every 5), ``--out`` the results file.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import resource
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from fl_swarm_agent.budget import effective_sync_period
from fl_swarm_bringup import cli, training
from fl_swarm_bringup.reports import load_episodes
from fl_swarm_bringup.run_config import prepare_run_dir, resolve_config

Row = dict[str, Any]
RESULTS = Path(__file__).resolve().parent / "results" / "swarm.json"
NUM_ROBOTS = 4
# The sim node's log line when it takes its first lockstep step (ROS log stamp: epoch seconds).
_STEPPING = re.compile(r"\[(\d+\.\d+)\] \[sim_node\]: (all agents connected, )?stepping")


def _cpu_s() -> float:
    """CPU seconds of this process and of its children that have ended."""
    own = resource.getrusage(resource.RUSAGE_SELF)
    children = resource.getrusage(resource.RUSAGE_CHILDREN)
    return own.ru_utime + own.ru_stime + children.ru_utime + children.ru_stime


def _first_step_epoch(run_dir: Path) -> float:
    for line in (run_dir / "logs" / "sim_node.log").read_text().splitlines():
        match = _STEPPING.search(line)
        if match:
            return float(match.group(1))
    raise RuntimeError(f"no 'stepping' line in {run_dir / 'logs' / 'sim_node.log'}")


def run(
    name: str, runs_dir: Path, episodes: int, steps: int, graph: bool, sync_period: int = 0
) -> Row:
    args = cli.build_parser().parse_args(
        [
            "train",
            "--robots", str(NUM_ROBOTS),
            "--episodes", str(episodes),
            "--steps", str(steps),
            "--sync-period", str(sync_period),
            "--strategy", "flddpg",
            "--runs-dir", str(runs_dir),
            "--name", name,
        ]
    )  # fmt: skip
    config = resolve_config(args)
    prepare_run_dir(config, resume=False)
    load = os.getloadavg()[0]
    cpu_before = _cpu_s()
    launched = time.time()
    started = time.monotonic()
    summary = (
        training.train_graph(config, resume=False) if graph else training.train_in_process(config)
    )
    wall = time.monotonic() - started
    cpu = _cpu_s() - cpu_before
    # In process, summary["wall_time_s"] is the swarm's run alone (after building it).
    startup = (
        _first_step_epoch(config.run_dir) - launched if graph else wall - summary["wall_time_s"]
    )
    robot_steps = sum(r.steps for r in load_episodes(config.run_dir))
    world_steps = robot_steps / NUM_ROBOTS
    return {
        "how": "graph" if graph else "in-process",
        "episodes_per_robot": episodes,
        "steps_per_episode": steps,
        "sync_period_episodes": effective_sync_period(config.learning),
        "robot_steps": robot_steps,
        "wall_time_s": round(wall, 1),
        "startup_s": round(startup, 1),
        "robot_steps_per_s": round(robot_steps / wall, 1),
        "world_steps_per_s": round(world_steps / wall, 1),
        "world_steps_per_s_after_startup": round(world_steps / (wall - startup), 1),
        "cpu_s": round(cpu, 1),
        "cpu_ms_per_world_step": round(1e3 * cpu / world_steps, 1),
        "load_avg_1min_before": round(load, 2),
        "final_average_reward": summary.get("final_average_reward"),
    }


def _ratios(pairs: list[tuple[Row, Row]], key: str) -> Row:
    """In-process over graph for ``key`` per pair, and their median."""
    each = [i[key] / max(g[key], 1e-9) for i, g in pairs]
    return {"median": round(statistics.median(each), 2), "each": [round(r, 2) for r in each]}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--paper", action="store_true", help="also the paper-scale runs")
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--steps", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=1, help="interleaved pairs of runs")
    parser.add_argument("--out", type=Path, default=RESULTS, help="results file")
    parser.add_argument(
        "--sync-period", type=int, default=0, help="T_wa in episodes (0: from the budget)"
    )
    args = parser.parse_args(argv)
    results: dict[str, Any] = {
        "note": f"{os.cpu_count()}-core machine shared with other engineers' training runs",
        "command": " ".join(["python benchmarks/bench_swarm.py", *argv]),
    }
    pairs: list[tuple[Row, Row]] = []
    with tempfile.TemporaryDirectory() as tmp:
        runs = Path(tmp)
        shape = (args.episodes, args.steps)
        for k in range(args.repeats):
            pairs.append(
                (
                    run(f"inproc-{k}", runs, *shape, graph=False, sync_period=args.sync_period),
                    run(f"graph-{k}", runs, *shape, graph=True, sync_period=args.sync_period),
                )
            )
        results["runs"] = [row for pair in pairs for row in pair]
        results["in_process_over_graph"] = {
            "world_steps_per_s": _ratios(pairs, "world_steps_per_s"),
            "world_steps_per_s_after_startup": _ratios(pairs, "world_steps_per_s_after_startup"),
        }
        if args.paper:
            results["paper_scale"] = [
                run("paper-inproc", runs, 120, 1024, graph=False),
                run("paper-graph", runs, 120, 1024, graph=True),
            ]
    rows: list[Row] = [*results["runs"], *results.get("paper_scale", [])]
    print(
        f"{'how':<12}{'robot-steps':>12}{'wall s':>8}{'start s':>8}{'world st/s':>11}"
        f"{'w/o start':>10}{'CPU ms/st':>10}{'load':>6}"
    )
    for row in rows:
        print(
            f"{row['how']:<12}{row['robot_steps']:>12}{row['wall_time_s']:>8}{row['startup_s']:>8}"
            f"{row['world_steps_per_s']:>11}{row['world_steps_per_s_after_startup']:>10}"
            f"{row['cpu_ms_per_world_step']:>10}{row['load_avg_1min_before']:>6}"
        )
    print(f"in-process / graph: {json.dumps(results['in_process_over_graph'])}")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"written {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
