"""DDPG updates per second at the paper's sizes on one core: naive per-robot loop vs batched.

Naive: N separate ``DDPGAgent.train_on_batch`` calls (one robot's critic + actor step each).
Batched: one ``SwarmLearner.train_step`` over the N robots' stacked weights (``torch.baddbmm``).
Both count *robot updates* per second (one robot's critic + actor gradient step = one update).

FLOPs per update are measured with ``torch.utils.flop_counter.FlopCounterMode`` on one update
(matmul forward and backward; elementwise work is not counted), so GFLOP/s is achieved matmul
throughput. Note that one multiply-add counts as 2 FLOPs: the paper-size update at batch 256 is
~0.7 G multiply-adds = ~1.4 GFLOP.

A last row repeats the measurement with small hidden layers (64) to show where batching pays:
there per-call overhead, not FLOPs, bounds the update.

Writes benchmarks/results/learning.json. One torch thread; on the shared, loaded 2-core machine
these numbers are pessimistic.

    python benchmarks/bench_learning.py [--robots 4] [--batches 256 512] [--seconds 8]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch
from swarm_learner import SwarmLearner  # beside this script
from torch.utils.flop_counter import FlopCounterMode

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.networks import parameter_count

RESULTS = Path(__file__).resolve().parent / "results"


def filled_agents(config: AgentConfig, robots: int) -> list[DDPGAgent]:
    agents = [DDPGAgent(config, robot_id=i) for i in range(robots)]
    for agent in agents:
        rng = np.random.default_rng(agent.seed)
        n = 4096
        agent.add_experience(
            {
                "obs": rng.uniform(size=(n, 26)).astype(np.float32),
                "action": rng.uniform(size=(n, 2)).astype(np.float32),
                "reward": rng.normal(size=n).astype(np.float32),
                "next_obs": rng.uniform(size=(n, 26)).astype(np.float32),
                "done": (rng.random(n) < 0.05).astype(np.float32),
            }
        )
    return agents


def _interleaved(
    first: Callable[[], None], second: Callable[[], None], per_call: int, seconds: float
) -> tuple[float, float, int, int]:
    """Robot updates per second of ``first`` and ``second``, timed in alternating ~0.5 s chunks
    (after one warm-up call each) so that load from other processes hits both alike."""
    first()
    second()
    elapsed = [0.0, 0.0]
    calls = [0, 0]
    deadline = time.perf_counter() + seconds
    while time.perf_counter() < deadline:
        for index, step in enumerate((first, second)):
            chunk_end = time.perf_counter() + 0.5
            start = time.perf_counter()
            while True:
                step()
                calls[index] += 1
                if time.perf_counter() >= chunk_end:
                    break
            elapsed[index] += time.perf_counter() - start
    return (
        calls[0] * per_call / elapsed[0],
        calls[1] * per_call / elapsed[1],
        calls[0] * per_call,
        calls[1] * per_call,
    )


def _flops(step: Callable[[], None], per_call: int) -> float:
    counter = FlopCounterMode(display=False)
    with counter:
        step()
    return counter.get_total_flops() / per_call


def measure(batch: int, robots: int, seconds: float, hidden: int = 512) -> dict[str, object]:
    config = apply_overrides(
        AgentConfig(), {"ddpg.batch_size": batch, "network.hidden_sizes": [hidden, hidden]}
    )
    naive_agents = filled_agents(config, robots)

    def naive() -> None:
        for agent in naive_agents:
            agent.train_on_batch(agent.replay.sample(batch, agent.rng))

    swarm = SwarmLearner(filled_agents(config, robots))
    everyone = [True] * robots

    def batched() -> None:
        swarm.train_step(everyone)

    flops_naive = _flops(naive, robots)
    flops_batched = _flops(batched, robots)
    naive_rate, batched_rate, naive_n, batched_n = _interleaved(naive, batched, robots, seconds)
    return {
        "hidden": hidden,
        "batch_size": batch,
        "robots": robots,
        "gflop_per_update": round(flops_naive / 1e9, 3),
        "gflop_per_update_batched": round(flops_batched / 1e9, 3),
        "naive_updates_per_s": round(naive_rate, 1),
        "naive_gflop_per_s": round(naive_rate * flops_naive / 1e9, 1),
        "naive_updates_measured": naive_n,
        "batched_updates_per_s": round(batched_rate, 1),
        "batched_gflop_per_s": round(batched_rate * flops_batched / 1e9, 1),
        "batched_updates_measured": batched_n,
        "speedup": round(batched_rate / naive_rate, 2),
    }


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=4)
    parser.add_argument("--batches", type=int, nargs="+", default=[256, 512])
    parser.add_argument("--seconds", type=float, default=20.0)
    parser.add_argument(
        "--small-hidden", type=int, default=64, help="also measure this width (0 = skip)"
    )
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    config = AgentConfig()
    agent = DDPGAgent(config)
    rows = [measure(batch, args.robots, args.seconds) for batch in args.batches]
    if args.small_hidden:
        rows.append(measure(args.batches[0], args.robots, args.seconds, args.small_hidden))
    result: dict[str, object] = {
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "actor_parameters": parameter_count(agent.actor),
        "critic_parameters": parameter_count(agent.critic),
        "results": rows,
        "note": "robot updates per second on one core of a shared, loaded 2-core machine "
        "(pessimistic); FLOPs counted by torch's FlopCounterMode (matmuls, 2 per multiply-add)",
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "learning.json").write_text(json.dumps(result, indent=1), encoding="utf-8")
    print(json.dumps(result, indent=1))
    return result


if __name__ == "__main__":
    main()
