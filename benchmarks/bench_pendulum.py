"""Proof that the DDPG learner learns: gymnasium Pendulum-v1 with the unchanged learner classes.

Same ``DDPGAgent`` / ``Actor`` / ``Critic`` / ``ReplayBuffer`` as the robots, another
configuration: 3 observations, 1 action in [-2, 2] with a tanh head, Gaussian exploration noise,
Polyak targets (τ = 0.005), batch 256, a training step every environment step. Published DDPG
results on Pendulum-v1 (CleanRL, SB3 zoo) reach a mean episodic return of about -150 to -200
within 20k-50k steps.

Trains seeds 0..N-1 one after another and writes benchmarks/results/pendulum.json (each seed,
and mean ± std, median and the worst seed of the final greedy return) and pendulum.png (every
seed's curve). Runs on one torch thread; on a loaded shared machine wall time is pessimistic.

    python benchmarks/bench_pendulum.py [--steps 20000] [--seeds 5] [--out FILE] [overrides ...]
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from fl_swarm_agent.config import AgentConfig, apply_overrides, from_dict, to_dict
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.replay_buffer import Transition

RESULTS = Path(__file__).resolve().parent / "results"
PUBLISHED_RANGE = (-200.0, -150.0)
"""Mean episodic return DDPG reaches on Pendulum-v1 in the CleanRL / SB3 reports."""

PENDULUM = {
    "network": {
        "obs_dim": 3,
        "action_dim": 1,
        "hidden_sizes": [256, 256],
        "action_low": [-2.0],
        "action_high": [2.0],
        "head": ["tanh"],
    },
    "ddpg": {
        "gamma": 0.99,
        "actor_lr": 3e-4,
        "critic_lr": 3e-4,
        "batch_size": 256,
        "train_every": 1,
        "target_update": "polyak",
        "polyak_tau": 0.005,
        "learning_starts": 1000,
    },
    "replay": {"capacity": 100_000},
    "exploration": {"kind": "gaussian", "sigma": 0.1},
    "training": {"steps_per_episode": 200},
}


def pendulum_config(overrides: list[str]) -> AgentConfig:
    return apply_overrides(from_dict(PENDULUM), overrides)


def evaluate(agent: DDPGAgent, episodes: int, seed: int) -> list[float]:
    env = gym.make("Pendulum-v1")
    returns = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=seed + episode)
        done, total = False, 0.0
        while not done:
            obs, reward, terminated, truncated, _ = env.step(agent.act(obs, explore=False))
            total += float(reward)
            done = terminated or truncated
        returns.append(total)
    env.close()
    return returns


def train_pendulum(config: AgentConfig, steps: int, seed: int) -> tuple[DDPGAgent, list[float]]:
    """Train a fresh learner for ``steps`` environment steps, a gradient step after each;
    return it and the episodic returns of training."""
    agent = DDPGAgent(config)
    env = gym.make("Pendulum-v1")
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    returns: list[float] = []
    episode_return = 0.0
    for _ in range(steps):
        action = agent.act(obs, explore=True)
        next_obs, reward, terminated, truncated, _ = env.step(action.astype(np.float32))
        agent.observe(Transition(obs, action, float(reward), next_obs, terminated, truncated))
        agent.update()
        episode_return += float(reward)
        obs = next_obs
        if terminated or truncated:
            returns.append(episode_return)
            episode_return = 0.0
            obs, _ = env.reset()
    env.close()
    return agent, returns


def run_seed(config: AgentConfig, steps: int, seed: int, eval_episodes: int) -> dict[str, Any]:
    """Train and evaluate one seed; its figures and training curve."""
    start = time.perf_counter()
    agent, returns = train_pendulum(config, steps, seed)
    wall = time.perf_counter() - start
    evaluation = evaluate(agent, eval_episodes, seed=10_000 + seed)
    smooth: list[float] = (
        np.convolve(returns, np.ones(10) / 10, mode="valid").tolist() if len(returns) >= 10 else []
    )
    reached = [i for i, value in enumerate(smooth) if value >= PUBLISHED_RANGE[0]]
    steps_to_published = (reached[0] + 10) * config.training.steps_per_episode if reached else None
    return {
        "seed": seed,
        "episodes": len(returns),
        "updates": agent.updates,
        "wall_time_s": round(wall, 1),
        "steps_per_s": round(steps / wall, 1),
        "final_train_return_last10": round(float(np.mean(returns[-10:])), 1),
        "steps_until_mean10_train_return_ge_-200": steps_to_published,
        "eval_return_mean": round(float(np.mean(evaluation)), 1),
        "eval_return_std": round(float(np.std(evaluation)), 1),
        "eval_returns": [round(r, 1) for r in evaluation],
        "episode_returns": [round(r, 1) for r in returns],
    }


def main(argv: list[str] | None = None) -> dict[str, object]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--seeds", type=int, default=5, help="seeds 0..N-1, one after another")
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--out", type=Path, default=RESULTS / "pendulum.json")
    parser.add_argument("overrides", nargs="*")
    args = parser.parse_args(argv)
    torch.set_num_threads(1)
    runs = []
    for seed in range(args.seeds):
        config = pendulum_config([f"seed={seed}", *args.overrides])
        runs.append(run_seed(config, args.steps, seed, args.eval_episodes))
        r = runs[-1]
        print(
            f"seed {seed}: greedy return {r['eval_return_mean']:.1f} ± {r['eval_return_std']:.1f} "
            f"({args.eval_episodes} episodes) after {args.steps} steps, {r['wall_time_s']:.0f} s",
            flush=True,
        )
    finals = np.array([r["eval_return_mean"] for r in runs], dtype=float)
    result: dict[str, object] = {
        "command": " ".join(
            ["python benchmarks/bench_pendulum.py", *(sys.argv[1:] if argv is None else argv)]
        ),
        "env": "Pendulum-v1",
        "steps": args.steps,
        "eval_episodes": args.eval_episodes,
        "seeds": len(runs),
        "eval_return_across_seeds": {
            "mean": round(float(finals.mean()), 1),
            "std": round(float(finals.std(ddof=1)), 1) if len(finals) > 1 else None,
            "median": round(float(np.median(finals)), 1),
            "worst": round(float(finals.min()), 1),
            "worst_seed": int(runs[int(finals.argmin())]["seed"]),
        },
        "seeds_within_or_better_than_published": int((finals >= PUBLISHED_RANGE[0]).sum()),
        "wall_time_s_median": round(float(np.median([r["wall_time_s"] for r in runs])), 1),
        "published_ddpg_range": PUBLISHED_RANGE,
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "load_average_after": list(os.getloadavg()),
        "runs": runs,
        "config": to_dict(pendulum_config(["seed=0", *args.overrides])),
    }
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=1) + "\n", encoding="utf-8")
    _plot(runs, args.out.with_suffix(".png"))
    print(json.dumps(result["eval_return_across_seeds"]), f"wrote {args.out}")
    return result


def _plot(runs: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for index, run in enumerate(runs):
        returns = run["episode_returns"]
        steps = np.arange(1, len(returns) + 1) * 200
        color = f"C{index}"
        if len(returns) >= 10:
            smooth = np.convolve(returns, np.ones(10) / 10, mode="valid")
            ax.plot(steps[9:], smooth, lw=1.5, color=color, label=f"seed {run['seed']}, mean of 10")
        ax.axhline(run["eval_return_mean"], color=color, ls=":", lw=1)
    ax.axhspan(*PUBLISHED_RANGE, color="green", alpha=0.15, label="published DDPG (-200..-150)")
    ax.set_xlabel("environment steps")
    ax.set_ylabel("return (dotted: final greedy evaluation)")
    ax.set_title(f"fl-swarm DDPG on Pendulum-v1, {len(runs)} seeds")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


if __name__ == "__main__":
    main()
