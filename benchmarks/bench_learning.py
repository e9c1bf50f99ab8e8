"""DDPG updates per second at the paper's sizes: each piece of the update path, side by side.

One robot's update (critic step + actor step, ``DDPGAgent.train_on_batch`` on a batch the replay
memory just sampled) at the paper's 512-512 networks, batch 512 (the paper recipe) and 64 (the
best recipe), in these variants, timed in alternating ~0.5 s chunks in one process so that load
from elsewhere hits them alike:

- ``stock_adam``: float32 with torch's default Adam step, the update as it was before issue 19;
- ``float32``: float32 with the fused Adam step (the learner's default where ``auto`` resolves
  to float32);
- ``bfloat16``: ``ddpg.precision=bfloat16`` (autocast forward and backward passes);
- ``compiled``: ``float32`` with the four networks under ``torch.compile`` (its warm-up timed).

Beside them, the physical limit: a 512×512×512 matmul on one thread in float32 and under the
bfloat16 autocast (the roofline), and each variant's achieved GFLOP/s as a fraction of it.
FLOPs per update are counted by ``torch.utils.flop_counter.FlopCounterMode`` (matmuls forward
and backward, 2 per multiply-add; elementwise work is not counted).

Threads: one process at 1 and 2 torch threads (interleaved), and two processes sharing the two
cores, each at 1 and then at 2 threads (their summed rate).

Writes benchmarks/results/learning.json.

    python benchmarks/bench_learning.py [--seconds 6] [--batches 512 64] [--no-compile]
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch.utils.flop_counter import FlopCounterMode

from fl_swarm_agent.config import AgentConfig, apply_overrides
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.networks import parameter_count
from fl_swarm_agent.precision import (
    CPU_FLAGS_REPORTED,
    compute_context,
    cpu_flags,
    resolve_precision,
)

RESULTS = Path(__file__).resolve().parent / "results"
MATMUL_SIZE = 512
CHUNK_S = 0.5


def filled_agents(config: AgentConfig, robots: int) -> list[DDPGAgent]:
    """``robots`` agents whose replay memories hold 4096 random transitions each."""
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


def _agent(batch: int, precision: str) -> DDPGAgent:
    config = apply_overrides(AgentConfig(), {"ddpg.batch_size": batch, "ddpg.precision": precision})
    return filled_agents(config, 1)[0]


def _update(agent: DDPGAgent) -> Callable[[], None]:
    batch = agent.config.ddpg.batch_size

    def call() -> None:
        agent.train_on_batch(agent.replay.sample(batch, agent.rng))

    return call


def variants(batch: int, compile_too: bool) -> tuple[dict[str, Callable[[], None]], float | None]:
    """The update variants of one batch size, and the compiled one's warm-up [s]."""
    stock = _agent(batch, "float32")
    ddpg = stock.config.ddpg
    stock.actor_optimizer = torch.optim.Adam(stock.actor.parameters(), lr=ddpg.actor_lr)
    stock.critic_optimizer = torch.optim.Adam(stock.critic.parameters(), lr=ddpg.critic_lr)
    calls = {
        "stock_adam": _update(stock),
        "float32": _update(_agent(batch, "float32")),
        "bfloat16": _update(_agent(batch, "bfloat16")),
    }
    warmup = None
    if compile_too:
        compiled = _agent(batch, "float32")
        for name in ("actor", "critic", "target_actor", "target_critic"):
            getattr(compiled, name).compile()
        started = time.perf_counter()
        for _ in range(3):  # the first calls compile forward and backward graphs
            _update(compiled)()
        warmup = time.perf_counter() - started
        calls["compiled"] = _update(compiled)
    return calls, warmup


def interleaved(
    calls: dict[str, Callable[[], None]],
    seconds: float,
    before_chunk: dict[str, Callable[[], None]] | None = None,
) -> dict[str, list[float]]:
    """Calls per second of each entry, one rate per ~0.5 s chunk, entries taking turns."""
    for call in calls.values():
        call()
    rates: dict[str, list[float]] = {name: [] for name in calls}
    deadline = time.perf_counter() + seconds * len(calls)
    while time.perf_counter() < deadline:
        for name, call in calls.items():
            if before_chunk is not None:
                before_chunk[name]()
            start = time.perf_counter()
            n = 0
            while True:
                call()
                n += 1
                if time.perf_counter() - start >= CHUNK_S:
                    break
            rates[name].append(n / (time.perf_counter() - start))
    return rates


def matmul_calls() -> dict[str, Callable[[], None]]:
    """A 512×512 by 512×512 product as the networks' layers run it: ``linear`` in float32, and
    under the same bfloat16 autocast the learner uses."""
    a, b = torch.randn(MATMUL_SIZE, MATMUL_SIZE), torch.randn(MATMUL_SIZE, MATMUL_SIZE)

    def bfloat16() -> None:
        with compute_context("bfloat16"):
            torch.nn.functional.linear(a, b)

    return {"float32": lambda: torch.nn.functional.linear(a, b), "bfloat16": bfloat16}


def flops_per_update(batch: int) -> float:
    agent = _agent(batch, "float32")
    call = _update(agent)
    call()
    counter = FlopCounterMode(display=False)
    with counter:
        call()
    return float(counter.get_total_flops())


def _process_rate(args: tuple[int, int, float]) -> float:
    """Updates/s of one process at ``threads`` torch threads (run in a pool worker)."""
    batch, threads, seconds = args
    torch.set_num_threads(threads)
    call = _update(_agent(batch, "float32"))
    for _ in range(3):
        call()
    start, n = time.perf_counter(), 0
    while time.perf_counter() - start < seconds:
        call()
        n += 1
    return n / (time.perf_counter() - start)


def two_processes(batch: int, seconds: float, rounds: int) -> dict[str, list[float]]:
    """Summed updates/s of two processes running side by side, each at 1 and at 2 threads."""
    rates: dict[str, list[float]] = {"1": [], "2": []}
    context = multiprocessing.get_context("spawn")
    with context.Pool(2) as pool:
        for _ in range(rounds):
            for threads in (1, 2):
                jobs = [(batch, threads, seconds)] * 2
                rates[str(threads)].append(sum(pool.map(_process_rate, jobs)))
    return rates


def median(values: list[float]) -> float:
    return float(statistics.median(values))


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=6.0, help="per variant and batch")
    parser.add_argument("--batches", type=int, nargs="+", default=[512, 64])
    parser.add_argument("--no-compile", action="store_true", help="skip the torch.compile row")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    load_before = os.getloadavg()
    flags = cpu_flags()
    print(
        f"CPU {platform.processor() or platform.machine()}: torch kernels "
        f"{torch.backends.cpu.get_cpu_capability()}, auto precision → "
        f"{resolve_precision('auto')}"
    )

    roofline_rates = interleaved(matmul_calls(), args.seconds / 2)
    flop_mm = 2 * MATMUL_SIZE**3
    roofline = {k: median(v) * flop_mm / 1e9 for k, v in roofline_rates.items()}
    print(
        f"matmul {MATMUL_SIZE}³ one thread: "
        + ", ".join(f"{k} {v:.1f} GFLOP/s" for k, v in roofline.items())
    )

    rows = []
    for batch in args.batches:
        flops = flops_per_update(batch)
        calls, warmup = variants(batch, not args.no_compile)
        rates = interleaved(calls, args.seconds)
        row: dict[str, Any] = {
            "batch_size": batch,
            "gflop_per_update": flops / 1e9,
            "compile_warmup_s": warmup,
            "variants": {},
        }
        for name, values in rates.items():
            rate = median(values)
            kind = "bfloat16" if name == "bfloat16" else "float32"
            row["variants"][name] = {
                "updates_per_s": rate,
                "chunks": len(values),
                "gflop_per_s": rate * flops / 1e9,
                "roofline_fraction": rate * flops / 1e9 / roofline[kind],
                "roofline": kind,
            }
            print(
                f"batch {batch:4d} {name:10s} {rate:7.1f} updates/s "
                f"{rate * flops / 1e9:6.1f} GFLOP/s ({rate * flops / 1e9 / roofline[kind]:.0%} "
                f"of the {kind} matmul)"
            )
        rows.append(row)

    threads: dict[str, Any] = {"one_process": {}, "two_processes": {}}
    for batch in args.batches:
        call = _update(_agent(batch, "float32"))
        set_threads = {"1": lambda: torch.set_num_threads(1), "2": lambda: torch.set_num_threads(2)}
        one = interleaved({"1": call, "2": call}, args.seconds, before_chunk=set_threads)
        torch.set_num_threads(1)
        two = two_processes(batch, args.seconds, rounds=2)
        threads["one_process"][str(batch)] = {k: median(v) for k, v in one.items()}
        threads["two_processes"][str(batch)] = {k: median(v) for k, v in two.items()}
        print(
            f"batch {batch:4d} one process: 1 thread {median(one['1']):.1f}, 2 threads "
            f"{median(one['2']):.1f} updates/s; two processes (sum): 1 thread each "
            f"{median(two['1']):.1f}, 2 threads each {median(two['2']):.1f}"
        )

    agent = _agent(512, "float32")
    result: dict[str, Any] = {
        "command": " ".join(
            ["python benchmarks/bench_learning.py", *(sys.argv[1:] if argv is None else argv)]
        ),
        "machine": {
            "platform": platform.platform(),
            "cpus": os.cpu_count(),
            "flags": {flag: flag in flags for flag in CPU_FLAGS_REPORTED},
            "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
            "auto_precision": resolve_precision("auto"),
        },
        "torch": torch.__version__,
        "load_average_before_after": [list(load_before), list(os.getloadavg())],
        "actor_parameters": parameter_count(agent.actor),
        "critic_parameters": parameter_count(agent.critic),
        "roofline_gflop_per_s_one_thread": roofline,
        "updates": rows,
        "threads_updates_per_s": threads,
        "note": "one robot's update at 512-512; variants interleaved in ~0.5 s chunks, medians; "
        "FLOPs by FlopCounterMode (matmuls, 2 per multiply-add)",
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "learning.json").write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {RESULTS / 'learning.json'}")
    return result


if __name__ == "__main__":
    main()
