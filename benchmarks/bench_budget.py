"""The 132 MB rule at the paper's scale: each strategy's sync period per encoding.

``fl_swarm_agent.budget.plan`` with the default configuration (the paper's: 4 robots, 120
episodes, actor and critic 512-512, 132 MB per robot) for FLDDPG, SNDDPG and SEDDPG under each
encoding, and what syncing every episode would cost. It computes sizes, it does not train, so
it takes a second. docs/experiments.md tabulates it (``benchmarks/tables.py``).

    python benchmarks/bench_budget.py

Writes benchmarks/results/budget.json.
"""

from __future__ import annotations

import json
from pathlib import Path

from fl_swarm_agent.budget import cycle_bytes, plan
from fl_swarm_agent.config import AgentConfig
from fl_swarm_msgs_py.wire import Encoding

RESULTS = Path(__file__).resolve().parent / "results" / "budget.json"
STRATEGIES = ("flddpg", "snddpg", "seddpg")


def main() -> None:
    config = AgentConfig()
    episodes = config.training.episodes
    plans = {}
    for encoding in Encoding:
        plans[encoding.value] = {}
        for strategy in STRATEGIES:
            sync = plan(strategy, config, encoding)
            every_episode = cycle_bytes(strategy, 1, config, encoding).total
            plans[encoding.value][strategy] = {
                "sync_period": sync.period,
                "syncs": sync.syncs,
                "cycle_bytes": sync.cycle.total,
                "total_bytes": sync.total_bytes,
                "every_episode_total_bytes": episodes * every_episode,
            }
            print(f"{encoding.value:8} {strategy}: every {sync.period} ({sync.total_bytes:,} B)")
    result = {
        "command": "python benchmarks/bench_budget.py",
        "what": "fl_swarm_agent.budget.plan with the default configuration",
        "budget_bytes_per_robot": config.federated.budget_bytes,
        "episodes": episodes,
        "robots": config.training.num_robots,
        "plans": plans,
    }
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {RESULTS}")


if __name__ == "__main__":
    main()
