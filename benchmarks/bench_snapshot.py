"""Cost of an in-process run's snapshot at the paper's sizes: seconds to save and load, bytes.

The swarm is the paper's (4 robots, actor 26-512-512-2 and critic, Adam, targets) with every
replay memory full (20,000 transitions per robot; SNDDPG/SEDDPG: the server's 80,000 too),
which is the largest a snapshot of a paper-scale run gets. Transitions are random: the cost
depends on their number, not their values. Each strategy is saved ``--repeats`` times (the
snapshot directory replaced each time, as a run does) and loaded once into a fresh swarm.

    python benchmarks/bench_snapshot.py [--repeats 3]

Prints a table and writes benchmarks/results/snapshot.json.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.replay_buffer import ReplayBuffer
from fl_swarm_bringup.in_process import InProcessSwarm
from fl_swarm_bringup.snapshot import latest_snapshot, load_snapshot, save_snapshot
from fl_swarm_sim.arena import ArenaConfig

RESULTS = Path(__file__).resolve().parent / "results" / "snapshot.json"


def fill(replay: ReplayBuffer, rng: np.random.Generator) -> None:
    n, obs_dim, action_dim = replay.capacity, replay.obs.shape[1], replay.action.shape[1]
    replay.add_batch(
        {
            "obs": rng.random((n, obs_dim), dtype=np.float32),
            "action": rng.random((n, action_dim), dtype=np.float32),
            "reward": rng.random(n, dtype=np.float32),
            "next_obs": rng.random((n, obs_dim), dtype=np.float32),
            "done": np.zeros(n, dtype=np.float32),
        }
    )


def swarm_of(strategy: str, run_dir: Path) -> InProcessSwarm:
    config = apply_overrides(AgentConfig(), [f"federated.strategy={strategy}"])
    arena = ArenaConfig(num_robots=config.training.num_robots, seed=config.seed)
    return InProcessSwarm(config, arena, run_dir=run_dir, tensorboard=False)


def directory_bytes(path: Path) -> int:
    return sum(p.stat().st_size for p in path.rglob("*") if p.is_file())


def measure(strategy: str, repeats: int, root: Path) -> dict[str, float]:
    rng = np.random.default_rng(0)
    swarm = swarm_of(strategy, root / strategy)
    for controller in swarm.controllers:
        fill(controller.agent.replay, rng)
    server = swarm.server
    if server is not None and hasattr(server, "shared_memory"):
        fill(server.shared_memory, rng)
    observation = swarm.arena.reset()
    save_s = []
    for step in range(1, repeats + 1):
        started = time.perf_counter()
        save_snapshot(swarm, root / strategy, step=step, observation=observation)
        save_s.append(time.perf_counter() - started)
    snapshot = latest_snapshot(root / strategy)
    assert snapshot is not None
    size = directory_bytes(snapshot)
    swarm.close()
    fresh = swarm_of(strategy, root / strategy)
    started = time.perf_counter()
    load_snapshot(fresh, snapshot)
    load_s = time.perf_counter() - started
    fresh.close()
    return {
        "save_s_median": float(np.median(save_s)),
        "save_s_max": float(max(save_s)),
        "load_s": load_s,
        "megabytes": size / 1e6,
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    load_before = os.getloadavg()[0]
    rows = {}
    root = Path(tempfile.mkdtemp(prefix="bench_snapshot_"))
    try:
        print(f"{'strategy':<8} {'save [s]':>9} {'max [s]':>8} {'load [s]':>9} {'MB':>7}")
        for strategy in ("iddpg", "flddpg", "seddpg", "snddpg"):
            row = rows[strategy] = measure(strategy, args.repeats, root)
            print(
                f"{strategy:<8} {row['save_s_median']:>9.2f} {row['save_s_max']:>8.2f} "
                f"{row['load_s']:>9.2f} {row['megabytes']:>7.1f}",
                flush=True,
            )
    finally:
        shutil.rmtree(root, ignore_errors=True)
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(
        json.dumps(
            {
                "what": "in-process snapshot of the paper's 4-robot swarm, replay memories full",
                "command": "python benchmarks/bench_snapshot.py --repeats " + str(args.repeats),
                "machine": platform.platform(),
                "load_average": [load_before, os.getloadavg()[0]],
                "strategies": rows,
            },
            indent=2,
        )
    )
    print(f"results in {RESULTS}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
