"""The yardstick: Stable-Baselines3 TD3 and SAC on ``FlSwarmNav-v0``, evaluated as our runs are.

What a user would try instead of our federated DDPG. Each learner keeps its library defaults;
only the episode limit and the number of steps are set:

- **steps**: as many environment steps as one of our robots gets in the runs compared with (the
  median over that experiment's FLDDPG seeds of its transitions per robot, read from its
  ``results.json``: gradient steps per network × ``ddpg.train_every``);
- **episodes**: the env with ``robot=None`` plays the four robots of the training swarm in turn,
  one episode each, so one agent trains in all the paper's training rooms on the same training
  episodes our robots have under the same seed;
- **evaluation**: :func:`fl_swarm_bringup.evaluation.evaluate_policies` with the trained policy
  (deterministic) as every robot's actor: the protocol in force, on its ``test`` episodes, in the
  training rooms and the unseen arena (``solo`` and ``swarm``), the very code our runs go through.

Scales: ``best`` (120 × 250, against our best recipe, ``issue19-best-recipe-after``), ``paper``
(120 × 1024, against the paper recipe, ``experiment-paper-scale``) and ``robust`` (50 × 250 with
the reward of issue 21's chosen recipe, evaluated under the goal's 102 s, against
``robust/test-make_run.json``). One JSON per run under
``benchmarks/results/sb3/`` (a finished run is not redone unless ``--force``); each run's model,
config and evaluation pictures under ``--runs-dir``. ``--jobs`` runs go side by side, one torch
thread each.

    python benchmarks/bench_sb3.py [--algos td3 sac] [--scales best paper robust] [--seeds 5]
        [--jobs 2]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import multiprocessing
import statistics
import sys
import time
from collections.abc import Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

RESULTS = Path(__file__).resolve().parent / "results"
OUT = RESULTS / "sb3"


@dataclasses.dataclass(frozen=True)
class Scale:
    compared_with: str
    """Our results it is compared with: an experiment folder, or issue 21's test file."""
    episode_limit: int
    """Steps of a training episode."""
    evaluation_limit: int | None = None
    """Steps of an evaluation episode (None: the training episodes')."""


SCALES = {
    "best": Scale("issue19-best-recipe-after", 250),
    "paper": Scale("experiment-paper-scale", 1024),
    # Issue 21's chosen recipe at make_run scale, held at the goal's 102 s; its environment
    # (reward) is the recipe's, so the learners differ and nothing else does.
    "robust": Scale("robust/test-make_run.json", 250, 1024),
}
ALGOS = ("td3", "sac")


def environment_overrides(scale: str) -> list[str]:
    """What our runs' environment had beyond the defaults: the chosen recipe's reward."""
    if scale != "robust":
        return []
    from bench_robust import RECIPE_OF, chosen_variant

    from fl_swarm_bringup.experiment import RECIPES

    recipe = RECIPES[RECIPE_OF[chosen_variant()]]
    return [o for o in recipe.overrides if o.startswith("reward.")]


def steps_per_robot(scale: str) -> int:
    """Median over the compared runs' FLDDPG seeds of one robot's environment steps."""
    from fl_swarm_agent.config import AgentConfig, apply_overrides

    folder = SCALES[scale].compared_with
    if folder.endswith(".json"):  # issue 21's test file: each run's steps are recorded
        from bench_robust import chosen_variant

        recorded = json.loads((RESULTS / folder).read_text())["results"]
        return round(
            statistics.median(
                r["steps_per_robot"] for r in recorded if r["variant"] == chosen_variant()
            )
        )
    results = json.loads((RESULTS / folder / "results.json").read_text())
    ddpg = apply_overrides(AgentConfig(), results["plan"]["overrides"]).ddpg
    runs = results["configurations"]["flddpg"]["runs"]
    per_robot = [
        r["gradient_steps_per_network"] * ddpg.train_every / ddpg.gradient_steps for r in runs
    ]
    return round(statistics.median(per_robot))


class Progress:
    """Prints a line every tenth of the run (two jobs side by side would garble bars)."""

    def __init__(self, name: str, total: int) -> None:
        self.name, self.total, self.next, self.started = name, total, total // 10, time.monotonic()

    def __call__(self, steps: int) -> None:
        if steps >= self.next:
            rate = steps / max(time.monotonic() - self.started, 1e-9)
            print(
                f"  {self.name}: {steps:,}/{self.total:,} steps, {rate:.0f} steps/s, "
                f"~{(self.total - steps) / rate / 60:.1f} min left",
                flush=True,
            )
            self.next += self.total // 10


def train_and_evaluate(
    algo: str, scale: str, seed: int, steps: int, runs_dir: Path, episodes: int
) -> dict[str, Any]:
    """One yardstick run: train, save, evaluate; the results as a JSON-able dict."""
    import stable_baselines3
    import torch
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.callbacks import BaseCallback

    from fl_swarm_agent.config import AgentConfig
    from fl_swarm_bringup.evaluation import evaluate_policies
    from fl_swarm_bringup.gym_env import FlSwarmNavEnv
    from fl_swarm_bringup.run_config import RunConfig, configure
    from fl_swarm_sim.layouts import UNSEEN_LAYOUT

    torch.set_num_threads(1)
    limit = SCALES[scale].episode_limit
    learning, sim = configure(
        AgentConfig(),
        {},
        [f"training.steps_per_episode={limit}", f"seed={seed}", *environment_overrides(scale)],
    )
    name = f"{algo}-{scale}-s{seed}"
    run_dir = runs_dir / name
    run_dir.mkdir(parents=True, exist_ok=True)
    (run_dir / "config.yaml").write_text(RunConfig(learning, sim, run_dir).to_yaml())
    env = FlSwarmNavEnv(learning=learning, sim=sim, robot=None)
    model = {"td3": TD3, "sac": SAC}[algo]("MlpPolicy", env, seed=seed, verbose=0, device="cpu")
    outcomes: list[str] = []
    progress = Progress(name, steps)

    class Watch(BaseCallback):  # type: ignore[misc]
        def _on_step(self) -> bool:
            progress(self.num_timesteps)
            for info in self.locals.get("infos", []):
                if info.get("outcome") is not None:
                    outcomes.append(info["outcome"])
            return True

    started = time.monotonic()
    model.learn(total_timesteps=steps, callback=Watch())
    train_s = time.monotonic() - started
    model.save(run_dir / "model.zip")
    env.close()

    def actor(observation: Any) -> Any:
        return model.predict(observation, deterministic=True)[0]

    started = time.monotonic()
    evaluation = evaluate_policies(
        run_dir,
        learning,
        dataclasses.asdict(sim),
        layouts=[sim.layout, UNSEEN_LAYOUT],
        episodes=episodes,
        actors=[actor] * learning.training.num_robots,
        max_steps=SCALES[scale].evaluation_limit,
    )
    (run_dir / "evaluation.json").write_text(json.dumps(evaluation, indent=2))
    tail = outcomes[-max(1, len(outcomes) // 10) :]
    return {
        "algo": algo,
        "scale": scale,
        "seed": seed,
        "compared_with": SCALES[scale].compared_with,
        "steps": steps,
        "episode_limit": limit,
        "evaluation_limit": SCALES[scale].evaluation_limit or limit,
        "environment_overrides": environment_overrides(scale),
        "stable_baselines3": stable_baselines3.__version__,
        "hyper_parameters": "library defaults",
        "training_episodes": len(outcomes),
        "training_goal_last_tenth": tail.count("goal") / len(tail) if outcomes else None,
        "training_wall_time_s": train_s,
        "evaluation_wall_time_s": time.monotonic() - started,
        "evaluation": evaluation,
        "run_dir": str(run_dir),
    }


def main(argv: Sequence[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--algos", nargs="+", choices=ALGOS, default=list(ALGOS))
    parser.add_argument("--scales", nargs="+", choices=list(SCALES), default=list(SCALES))
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=50, help="evaluation episodes per robot")
    parser.add_argument("--runs-dir", type=Path, default=Path("runs/sb3"))
    parser.add_argument("--force", action="store_true", help="redo runs that have results")
    parser.add_argument("--out", type=Path, default=OUT, help="where the per-run JSONs go")
    parser.add_argument(
        "--steps", type=int, default=None, help="override the step budget (smoke tests only)"
    )
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    with (args.out / "command.txt").open("a") as log:
        log.write("python benchmarks/bench_sb3.py " + " ".join(argv) + "\n")
    plan = []
    for scale in args.scales:
        steps = args.steps or steps_per_robot(scale)
        # Seeds outermost: a run cut short leaves every learner with as many seeds.
        for seed in range(args.seeds):
            for algo in args.algos:
                out = args.out / f"{algo}-{scale}-s{seed}.json"
                if out.exists() and not args.force:
                    print(f"{out.name}: done already (--force redoes it)")
                    continue
                plan.append((algo, scale, seed, steps, out))
    print(f"{len(plan)} runs, {args.jobs} at a time", flush=True)
    failures = 0
    context = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(max_workers=args.jobs, mp_context=context) as pool:
        futures = {
            pool.submit(
                train_and_evaluate, algo, scale, seed, steps, args.runs_dir, args.episodes
            ): out
            for algo, scale, seed, steps, out in plan
        }
        for future in as_completed(futures):
            out = futures[future]
            try:
                result = future.result()
            except Exception as error:  # one failed run must not lose the others
                failures += 1
                print(f"{out.stem}: FAILED: {error!r}", flush=True)
                continue
            out.write_text(json.dumps(result, indent=2) + "\n")
            layouts = result["evaluation"]["layouts"]
            print(
                f"{out.stem}: trained {result['training_wall_time_s'] / 60:.1f} min; success "
                + ", ".join(f"{k} {v['success_rate']:.0%}" for k, v in layouts.items()),
                flush=True,
            )
    return 1 if failures else 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
