"""What bfloat16 buys on this CPU: its vector flags, and float32 against bfloat16 side by side.

Issue 19 plans a bfloat16 update on the CPU's own AVX512_BF16 units. Before any learner code
changes, this measures, interleaved in one run on one thread:

- the CPU's flags (``/proc/cpuinfo``) and the kernels torch picked
  (``torch.backends.cpu.get_cpu_capability()``);
- a 512×512 matmul in float32 and in bfloat16 (GFLOP/s, 2 FLOPs per multiply-add);
- one DDPG update at the paper's sizes (``DDPGAgent.train_on_batch``, batch 512) as it is, and
  with its forward and backward passes under ``torch.autocast("cpu", dtype=torch.bfloat16)``.

Writes benchmarks/results/precision.json.

    python benchmarks/bench_precision.py [--seconds 3] [--repeats 3]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from bench_learning import filled_agents  # beside this script

from fl_swarm_agent.config import AgentConfig, apply_overrides

RESULTS = Path(__file__).resolve().parent / "results"
FLAGS = ("avx2", "avx512f", "avx512bw", "avx512_bf16", "amx_bf16", "amx_tile")
SIZE = 512


def cpu_flags() -> dict[str, Any]:
    text = Path("/proc/cpuinfo").read_text() if Path("/proc/cpuinfo").exists() else ""
    flags: set[str] = set()
    model = ""
    for line in text.splitlines():
        if line.startswith("flags") and not flags:
            flags = set(line.split(":", 1)[1].split())
        if line.startswith("model name") and not model:
            model = line.split(":", 1)[1].strip()
    return {"model": model, **{flag: flag in flags for flag in FLAGS}}


def rate(call: Callable[[], None], seconds: float) -> float:
    """Calls per second over ``seconds`` (after 3 warm-up calls)."""
    for _ in range(3):
        call()
    started, n = time.perf_counter(), 0
    while time.perf_counter() - started < seconds:
        call()
        n += 1
    return n / (time.perf_counter() - started)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=3.0, help="per measurement")
    parser.add_argument("--repeats", type=int, default=3, help="interleaved rounds")
    args = parser.parse_args()
    torch.set_num_threads(1)
    load_before = os.getloadavg()
    a32, b32 = torch.randn(SIZE, SIZE), torch.randn(SIZE, SIZE)
    a16, b16 = a32.bfloat16(), b32.bfloat16()
    agent = filled_agents(apply_overrides(AgentConfig(), ["ddpg.batch_size=512"]), 1)[0]
    batch = agent.replay.sample(512, agent.rng)

    def update(bf16: bool) -> Callable[[], None]:
        def call() -> None:
            context = (
                torch.autocast("cpu", dtype=torch.bfloat16) if bf16 else contextlib.nullcontext()
            )
            with context:
                agent.train_on_batch(batch)

        return call

    measured: dict[str, list[float]] = {
        "matmul_float32_per_s": [],
        "matmul_bfloat16_per_s": [],
        "update_float32_per_s": [],
        "update_bfloat16_autocast_per_s": [],
    }
    for _ in range(args.repeats):
        measured["matmul_float32_per_s"].append(rate(lambda: a32 @ b32, args.seconds))
        measured["matmul_bfloat16_per_s"].append(rate(lambda: a16 @ b16, args.seconds))
        measured["update_float32_per_s"].append(rate(update(False), args.seconds))
        measured["update_bfloat16_autocast_per_s"].append(rate(update(True), args.seconds))
    flop = 2 * SIZE**3
    median = {key: float(np.median(values)) for key, values in measured.items()}
    results = {
        "command": "python benchmarks/bench_precision.py "
        f"--seconds {args.seconds:g} --repeats {args.repeats}",
        "machine": {"platform": platform.platform(), "cpus": os.cpu_count(), **cpu_flags()},
        "torch": torch.__version__,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "threads": 1,
        "load_average_before_after": [list(load_before), list(os.getloadavg())],
        "measured": measured,
        "median": median,
        "matmul_gflops": {
            "float32": median["matmul_float32_per_s"] * flop / 1e9,
            "bfloat16": median["matmul_bfloat16_per_s"] * flop / 1e9,
        },
        "bfloat16_over_float32": {
            "matmul": median["matmul_bfloat16_per_s"] / median["matmul_float32_per_s"],
            "update": median["update_bfloat16_autocast_per_s"] / median["update_float32_per_s"],
        },
    }
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "precision.json").write_text(json.dumps(results, indent=2) + "\n")
    print(json.dumps({k: results[k] for k in ("machine", "torch_cpu_capability")}, indent=2))
    print(json.dumps(results["matmul_gflops"]), json.dumps(results["bfloat16_over_float32"]))
    print(f"wrote {RESULTS / 'precision.json'}")


if __name__ == "__main__":
    main()
