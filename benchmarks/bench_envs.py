"""What the gymnasium and PettingZoo environments cost over the arena they wrap.

For 1 robot (``FlSwarmNav-v0``) and 4 robots (``FlSwarmNavParallel``), seeded random commands
(drawn beforehand) drive the env for a while (``reset`` when its episode, or every robot's,
ended). The env's calls and the arena's own calls inside them (``step``, ``reset``,
``reset_robots``) are timed as they happen, so both figures come from the very same steps and
episodes: the ratio of the env's time to the arena's is the env's overhead (goal: ≤ 1.10×).
The physical limit beside it: the arena's own step, most of it the lidar's rays (rays/s).

    python benchmarks/bench_envs.py [--seconds 20] [--out benchmarks/results/envs.json]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fl_swarm_bringup.gym_env import FlSwarmNavEnv, NavigationWorld
from fl_swarm_bringup.pettingzoo_env import FlSwarmNavParallel

RESULTS = Path(__file__).resolve().parent / "results"
GOAL_OVERHEAD = 1.10
COMMAND_BLOCK = 4096


class ArenaClock:
    """Adds up the time spent in a world's arena calls."""

    def __init__(self) -> None:
        self.seconds = 0.0

    def watch(self, world: NavigationWorld) -> None:
        arena = world.arena
        for name in ("step", "reset", "reset_robots"):
            method = getattr(arena, name)

            def timed(*args: Any, _method: Callable[..., Any] = method) -> Any:
                started = time.perf_counter()
                try:
                    return _method(*args)
                finally:
                    self.seconds += time.perf_counter() - started

            setattr(arena, name, timed)


def measure(robots: int, seconds: float, limit: int) -> dict[str, Any]:
    overrides = [f"training.num_robots={robots}", f"training.steps_per_episode={limit}"]
    # The commands are drawn before timing: the agent's sampling is not the env's cost (one
    # rng.uniform call per step costs about as much as the observation and reward together).
    commands = (
        np.random.default_rng(0)
        .uniform([0.0, -1.5], [0.25, 1.5], size=(COMMAND_BLOCK, robots, 2))
        .astype(np.float32)
    )
    clock = ArenaClock()
    steps = 0
    env_seconds = 0.0
    if robots == 1:
        env = FlSwarmNavEnv(overrides=overrides)
        env.reset(seed=0)
        assert env._world is not None
        clock.watch(env._world)
        beams = env._world.arena.num_beams
        started = time.perf_counter()
        while time.perf_counter() - started < seconds:
            command = commands[steps % COMMAND_BLOCK, 0]
            began = time.perf_counter()
            *_, terminated, truncated, _ = env.step(command)
            if terminated or truncated:
                env.reset()
            env_seconds += time.perf_counter() - began
            steps += 1
    else:
        parallel = FlSwarmNavParallel(overrides=overrides)
        parallel.reset(seed=0)
        assert parallel._world is not None
        clock.watch(parallel._world)
        beams = parallel._world.arena.num_beams
        started = time.perf_counter()
        while time.perf_counter() - started < seconds:
            block = commands[steps % COMMAND_BLOCK]
            actions = {a: block[parallel.possible_agents.index(a)] for a in parallel.agents}
            began = time.perf_counter()
            parallel.step(actions)
            if not parallel.agents:
                parallel.reset()
            env_seconds += time.perf_counter() - began
            steps += 1
    return {
        "robots": robots,
        "beams": beams,
        "steps": steps,
        "arena_steps_per_s": steps / clock.seconds,
        "env_steps_per_s": steps / env_seconds,
        "env_over_arena": env_seconds / clock.seconds,
        "rays_per_s_arena": steps * robots * beams / clock.seconds,
    }


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=20.0, help="per robot count")
    parser.add_argument("--limit", type=int, default=250, help="episode limit [steps]")
    parser.add_argument("--out", type=Path, default=RESULTS / "envs.json")
    args = parser.parse_args(argv)
    rows = []
    for robots in (1, 4):
        row = measure(robots, args.seconds, args.limit)
        rows.append(row)
        verdict = "ok" if row["env_over_arena"] <= GOAL_OVERHEAD else "over the goal"
        print(
            f"{robots} robot(s), {row['beams']} beams: arena {row['arena_steps_per_s']:.0f} "
            f"steps/s, env {row['env_steps_per_s']:.0f} steps/s, env/arena "
            f"{row['env_over_arena']:.3f}x ({verdict}); arena {row['rays_per_s_arena']:.3g} rays/s",
            flush=True,
        )
    result = {
        "command": "python benchmarks/bench_envs.py " + " ".join(argv),
        "goal_env_over_arena": GOAL_OVERHEAD,
        "rows": rows,
    }
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
