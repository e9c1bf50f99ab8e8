"""The hardware chain in simulation, measured: a trained robot on localiser poses vs true poses.

One robot's policy (trained in process at make_run scale unless ``--policy-run`` names a run)
drives ``--episodes`` episodes through the unseen 4 × 3 m arena, free-running, with the overhead
camera on, twice: on the WhyCode localiser's poses only, and on true poses (the localiser still
running, so the load is the same). See ``tests/camera_chain.py``. Writes
``benchmarks/results/camera_chain.json``: success rate, completion time, collisions, pose error
along the trajectories (mean / p95 / max position and yaw), render time per frame, and how much
later than the true pose of the same step the localised pose arrived.

    python benchmarks/bench_camera_chain.py --episodes 20
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from camera_chain import ROBOT, ChainRun, run_chain, sim_render_ms  # noqa: E402

from fl_swarm_agent.metrics import completion_time, success_rate  # noqa: E402
from fl_swarm_bringup import node_set  # noqa: E402
from fl_swarm_bringup.evaluation import PROTOCOL, evaluation_episodes  # noqa: E402
from fl_swarm_bringup.run_config import load_run_config  # noqa: E402
from fl_swarm_msgs_py.executables import find_node_executable  # noqa: E402

EPISODE_SET = "test"
"""The held-out episodes results report on (fl_swarm_sim.episode_sets): none trained on."""


def train_policy(runs: Path) -> Path:
    run_dir = runs / "camera-chain-policy"
    if not (run_dir / "summary.json").is_file():
        fl = find_node_executable("fl_swarm_bringup", "fl-swarm")
        make_run = "fl_swarm_bringup/config/make_run.yaml"
        argv = [str(fl), "train", "--in-process", "--config", make_run]
        argv += ["--strategy", "iddpg", "--robots", "1", "--seed", "0"]
        argv += ["--runs-dir", str(runs), "--name", run_dir.name]
        subprocess.run(argv, check=True, cwd=ROOT)
    return run_dir


def summary(run: ChainRun, out_dir: Path) -> dict[str, Any]:
    evaluation = evaluation_episodes(run.episodes)
    render = sim_render_ms(out_dir)
    latency = np.asarray(run.latency_ms)
    return {
        "episodes": len(evaluation),
        "success_rate": success_rate(evaluation),
        "completion_time_s": completion_time(evaluation),
        "collision_rate": sum(e.collided for e in evaluation) / max(1, len(evaluation)),
        "timeout_rate": sum(e.timed_out for e in evaluation) / max(1, len(evaluation)),
        "outcomes": [e.outcome for e in run.episodes],
        "sim_time_s": [round(e.sim_time_s, 2) for e in run.episodes],
        "pose_error": run.pose_error_stats(),
        "localised_pose_after_true_pose_ms": {
            "p50": float(np.percentile(latency, 50)) if latency.size else None,
            "p95": float(np.percentile(latency, 95)) if latency.size else None,
        },
        "render_ms_p50_p95": render,
        "wall_s": round(run.wall_s, 1),
        "agent_exit_log": _last_line(out_dir / "logs" / "agent_node.log", "sensor faults"),
    }


def _last_line(path: Path, needle: str) -> str | None:
    lines = [ln for ln in path.read_text(errors="replace").splitlines() if needle in ln]
    return lines[-1].split("]: ", 1)[-1] if lines else None


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--episodes", type=int, default=20)
    parser.add_argument("--policy-run", type=Path, default=None)
    parser.add_argument("--work", type=Path, default=ROOT / "runs" / "bench_camera_chain")
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/camera_chain.json")
    args = parser.parse_args()
    policy_run = args.policy_run or train_policy(args.work)
    learning, _ = load_run_config(policy_run / "config.yaml")
    checkpoint = max((policy_run / f"robot_{ROBOT}" / "checkpoints").iterdir())
    overrides = [
        *node_set.learning_overrides(learning),
        "training.num_robots=1",
        f"training.episodes={args.episodes}",
    ]
    stamp = time.strftime("%Y%m%d_%H%M%S")
    results: dict[str, Any] = {
        "policy": str(checkpoint.relative_to(policy_run.parent)),
        "episodes_per_way": args.episodes,
        "steps_per_episode": learning.training.steps_per_episode,
        "episode_set": EPISODE_SET,
        "protocol": PROTOCOL,
        "camera_rate_hz": 5.0,
        "machine": f"{platform.node()}, {os.cpu_count()} cores, load {os.getloadavg()}",
    }
    timeout = args.episodes * learning.training.steps_per_episode * 0.1 * 3 + 120
    for way, camera_poses in (("camera", True), ("truth", False)):
        out_dir = args.work / f"{stamp}_{way}"
        run = run_chain(
            checkpoint, overrides, out_dir, camera_poses=camera_poses, episodes=args.episodes,
            seed=0, episode_set=EPISODE_SET, timeout_s=timeout,
        )  # fmt: skip
        results[way] = summary(run, out_dir)
        results[way]["goals"] = [[round(x, 3), round(y, 3)] for x, y in run.goals[: args.episodes]]
        print(way, json.dumps({k: v for k, v in results[way].items() if k != "goals"}), flush=True)
    cam, tru = results["camera"], results["truth"]
    results["same_routes"] = cam["goals"] == tru["goals"]
    results["success_difference_pp"] = 100.0 * (cam["success_rate"] - tru["success_rate"])
    results["outcomes_differing"] = sum(
        a != b for a, b in zip(cam["outcomes"], tru["outcomes"], strict=True)
    )
    results["load_after"] = os.getloadavg()
    args.out.write_text(json.dumps(results, indent=2))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
