"""Ablations of the learning recipe: FLDDPG at `make run`'s scale, one change at a time.

Every variant is ``fl-swarm train --in-process`` with ``make_run.yaml`` (4 robots, FLDDPG τ = 0.5,
50 episodes ≤ 250 steps, the sync period from the 132 MB budget) plus the variant's overrides,
then ``fl-swarm evaluate RUN --set validation``: an ablation chooses, so it is measured on the
``validation`` episodes (50 per robot in the training rooms and in the unseen ``eval_real_4x3``,
solo and swarm; ``fl_swarm_bringup.evaluation``), never on the ``test`` episodes results are
reported on. Runs go ``--jobs`` at a time with one torch thread each; a variant whose
``evaluation-validation.json`` exists is not trained again, so the script resumes. Writes
``benchmarks/results/ablation.json`` (per variant: overrides, evaluation success / collision /
timeout rates, the last 10 training episodes' outcomes and mean reward, wall time) and
``ablation.png`` (success bars and training reward curves).

    python benchmarks/bench_ablation.py [--jobs 2] [--seeds 1] [--only NAME ...] [--report-only]
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import shlex
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from fl_swarm_bringup.experiment import RECIPES
from fl_swarm_bringup.reports import time_limit_evaluation_json

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
CONFIG = ROOT / "fl_swarm_bringup" / "config" / "make_run.yaml"
VALIDATION_JSON = "evaluation-validation.json"
"""``fl-swarm evaluate --set validation``'s results (``evaluation.evaluation_json``)."""
UNSEEN_SOLO = "eval_real_4x3-solo"

VARIANTS: dict[str, tuple[str, ...]] = {
    "paper": (),
    "longer_100_episodes": ("training.episodes=100", "exploration.random_action_decay=0.99984"),
    "polyak_targets": ("ddpg.target_update=polyak",),
    "approach_x0.1": ("reward.approach_scale=0.1",),
    "approach_x0": ("reward.approach_scale=0",),
    "progress_x5": ("reward.progress_factor=20",),
    "approach_x0.1_progress_x5": ("reward.approach_scale=0.1", "reward.progress_factor=20"),
    "update_every_step_batch_64": ("ddpg.train_every=1", "ddpg.batch_size=64"),
    # The improved recipes (their overrides live in experiment/recipes.yaml; names are run folders).
    "approach_x0.1_update_every_step_batch_64": RECIPES["improved"].overrides,
    "approach_x0.1_update_every_step_batch_64_100_episodes": (
        *RECIPES["improved"].overrides,
        "training.episodes=100",
        "exploration.random_action_decay=0.99984",
    ),
    "approach_x0.1_update_every_step_batch_64_preactivation_penalty": (
        *RECIPES["improved"].overrides,
        "ddpg.actor_preactivation_penalty=0.01",
    ),
    "approach_x0.1_update_every_step_batch_64_v_floor_0.05": RECIPES["improved_v_floor"].overrides,
    # The v floor's trap (a critic asking for speed through a saturated head) removed.
    "approach_x0.1_update_every_step_batch_64_v_floor_0.05_inverting_gradients": (
        *RECIPES["improved_v_floor"].overrides,
        "ddpg.actor_gradient=inverting",
    ),
    # Sees walls up to the LDS-01's 3.5 m, penalised (r_a) as the paper within 0.8 m only.
    "approach_x0.1_update_every_step_batch_64_v_floor_0.05_see_3.5m": (
        *RECIPES["improved_v_floor"].overrides,
        "observation.clip_range=3.5",
        "reward.approach_range=0.8",
    ),
    "preactivation_penalty": ("ddpg.actor_preactivation_penalty=0.01",),
    "approach_x0.1_preactivation_penalty": (
        "reward.approach_scale=0.1",
        "ddpg.actor_preactivation_penalty=0.01",
    ),
}
"""Variant name → overrides on top of make_run.yaml ("paper" = the paper's method)."""


def run_dir(runs: Path, name: str, seed: int) -> Path:
    return runs / f"{name}-s{seed}"


def train_argv(fl: Path, runs: Path, name: str, seed: int) -> list[str]:
    """Train the variant, then evaluate it on the validation episodes (one shell command)."""
    path = run_dir(runs, name, seed)
    train = [str(fl), "train", "--in-process", "--config", str(CONFIG), "--seed", str(seed)]
    train += ["--runs-dir", str(runs), "--name", path.name]
    for override in VARIANTS[name]:
        train += ["--set", override]
    evaluate = [str(fl), "evaluate", str(path), "--set", "validation"]
    return ["sh", "-c", f"{shlex.join(train)} && {shlex.join(evaluate)}"]


def training_tail(path: Path, last: int = 10) -> dict[str, Any]:
    with open(path / "episodes.csv", newline="") as stream:
        rows = list(csv.DictReader(stream))
    episodes = max(int(r["episode"]) for r in rows) + 1
    tail = [r for r in rows if int(r["episode"]) >= episodes - last]
    curve = [
        float(np.mean([float(r["reward"]) for r in rows if int(r["episode"]) == e]))
        for e in range(episodes)
    ]
    goals = [
        float(np.mean([r["outcome"] == "goal" for r in rows if int(r["episode"]) == e]))
        for e in range(episodes)
    ]
    return {
        "episodes": episodes,
        "last_episodes_outcomes": dict(Counter(r["outcome"] for r in tail)),
        "last_episodes_mean_reward": float(np.mean([float(r["reward"]) for r in tail])),
        "reward_curve": curve,
        "goal_share_curve": goals,
    }


def saturation(path: Path) -> dict[str, float]:
    """Share of the actor's decisions on its own latest 2000 observations where a head is
    saturated (sigmoid v: |pre| > 6, slope < 0.25 %; tanh ω: |pre| > 3, slope < 1 %), where the
    critic asks for more speed (dQ/dv > 0 at the actor's action), and where the v head is stuck
    against its critic (saturated at one bound while dQ/dv points to the other), mean over
    robots; and the mean commanded speed [m/s]."""
    import torch

    from fl_swarm_agent.ddpg import DDPGAgent
    from fl_swarm_bringup.evaluation import final_policies
    from fl_swarm_bringup.run_config import load_run_config

    learning, _ = load_run_config(path / "config.yaml")
    v_sat, w_sat, speed, wants_speed, stuck = [], [], [], [], []
    for checkpoint in final_policies(path, learning.training.num_robots):
        agent = DDPGAgent(learning)
        agent.load(str(checkpoint), restore_global_rng=False)
        obs = torch.from_numpy(agent.replay.latest(2000)["obs"])
        with torch.no_grad():
            pre = agent.actor.pre_activation(obs)
            action = agent.actor.squash(pre)
            speed.append(float(action[:, 0].mean()))
        action.requires_grad_(True)
        (dq_da,) = torch.autograd.grad(agent.critic(obs, action).sum(), action)
        saturated, faster = pre[:, 0].abs() > 6.0, dq_da[:, 0] > 0
        against = torch.where(pre[:, 0] < 0, faster, dq_da[:, 0] < 0)
        v_sat.append(float(saturated.float().mean()))
        w_sat.append(float((pre[:, 1].abs() > 3.0).float().mean()))
        wants_speed.append(float(faster.float().mean()))
        stuck.append(float((saturated & against).float().mean()))
    return {
        "v_saturated": float(np.mean(v_sat)),
        "omega_saturated": float(np.mean(w_sat)),
        "critic_wants_speed": float(np.mean(wants_speed)),
        "v_stuck_against_critic": float(np.mean(stuck)),
        "mean_speed_mps": float(np.mean(speed)),
    }


def result_of(path: Path, name: str, seed: int) -> dict[str, Any]:
    evaluation = json.loads((path / VALIDATION_JSON).read_text())["layouts"]
    summary = json.loads((path / "summary.json").read_text())
    long_path = path / time_limit_evaluation_json(1024)  # bench_time_limit.py (old protocol)
    long = json.loads(long_path.read_text())["layouts"] if long_path.is_file() else {}
    return {
        "variant": name,
        "seed": seed,
        "overrides": list(VARIANTS[name]),
        "evaluation": {
            layout: {k: v[k] for k in ("success_rate", "collision_rate", "timeout_rate")}
            | {"completion_time_s": v["completion_time_s"]}
            for layout, v in evaluation.items()
        },
        "success_paper_time_limit": {layout: v["success_rate"] for layout, v in long.items()},
        "training": training_tail(path),
        "actor_saturation": saturation(path),
        "training_wall_time_s": summary.get("wall_time_s"),
    }


def plot(results: list[dict[str, Any]], out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (bars, curves) = plt.subplots(
        2, 1, figsize=(13, 0.3 * len(results) + 8), height_ratios=(max(len(results), 4) / 4, 2)
    )
    colours = plt.get_cmap("tab20")(np.linspace(0, 1, max(len(results), 2)))
    names = [f"{r['variant']} s{r['seed']}" for r in results]
    y = np.arange(len(results))
    for offset, layout, label in (
        (-0.2, "train_4x4", "training arenas"),
        (0.2, UNSEEN_SOLO, "unseen arena, one robot at a time"),
    ):
        bars.barh(
            y + offset,
            [100 * r["evaluation"][layout]["success_rate"] for r in results],
            height=0.4,
            label=label,
        )
    bars.set_yticks(y, names, fontsize=8)
    bars.invert_yaxis()
    bars.set_xlabel("evaluation success [%] (25 s limit)")
    bars.set_xlim(0, 100)
    bars.axvline(26, color="grey", linestyle=":", label="paper's FLDDPG (26 %)")
    bars.legend(loc="lower right", fontsize=8)
    # Success, not reward: the reward variants put rewards on different scales.
    for r, colour in zip(results, colours, strict=False):
        curve = 100 * np.asarray(r["training"]["goal_share_curve"])
        smooth = np.convolve(curve, np.ones(10) / 10, mode="valid")
        curves.plot(
            np.arange(len(smooth)) + 9, smooth, color=colour, label=f"{r['variant']} s{r['seed']}"
        )
    curves.set_xlabel("training episode")
    curves.set_ylabel("episodes at the goal [%]\n(10-episode mean)")
    curves.legend(fontsize=6, loc="upper left", bbox_to_anchor=(1.01, 1.0))
    fig.suptitle("FLDDPG, 4 robots, make_run scale (50 episodes ≤ 250 steps): one change at a time")
    fig.tight_layout()
    fig.savefig(out, dpi=110, bbox_inches="tight")
    plt.close(fig)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--jobs", type=int, default=2)
    parser.add_argument("--seeds", type=int, default=1)
    parser.add_argument("--only", nargs="+", choices=sorted(VARIANTS))
    parser.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "ablation")
    parser.add_argument(
        "--report-only", action="store_true", help="train nothing; tabulate the finished runs"
    )
    args = parser.parse_args()
    fl = ROOT / "install" / "fl_swarm_bringup" / "lib" / "fl_swarm_bringup" / "fl-swarm"
    names = args.only or list(VARIANTS)
    todo = [  # seed-major, so the first results compare variants on the same seed
        (name, seed)
        for seed in range(args.seeds)
        for name in names
        if not (run_dir(args.runs_dir, name, seed) / VALIDATION_JSON).is_file()
        and not args.report_only
    ]
    args.runs_dir.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ, OMP_NUM_THREADS="1")
    running: dict[tuple[str, int], subprocess.Popen[bytes]] = {}
    started = time.monotonic()
    failed = []
    while todo or running:
        while todo and len(running) < args.jobs:
            name, seed = todo.pop(0)
            path = run_dir(args.runs_dir, name, seed)
            if path.exists():  # an unfinished run: in-process training cannot resume
                subprocess.run(["rm", "-rf", str(path)], check=True)
            log = open(args.runs_dir / f"{path.name}.log", "wb")  # noqa: SIM115
            running[(name, seed)] = subprocess.Popen(
                train_argv(fl, args.runs_dir, name, seed), stdout=log, stderr=log, env=env
            )
            print(f"[{time.monotonic() - started:7.0f} s] started {path.name}", flush=True)
        time.sleep(5)
        for key, process in list(running.items()):
            if process.poll() is not None:
                del running[key]
                verdict = "done" if process.returncode == 0 else f"FAILED ({process.returncode})"
                if process.returncode != 0:
                    failed.append(key)
                print(f"[{time.monotonic() - started:7.0f} s] {verdict} {key[0]}-s{key[1]}")
    results = [
        result_of(run_dir(args.runs_dir, name, seed), name, seed)
        for name in VARIANTS
        for seed in range(args.seeds)
        if (run_dir(args.runs_dir, name, seed) / VALIDATION_JSON).is_file()
    ]
    print(
        f"\n{'variant':<40} {'train':>6} {'unseen':>7} {'coll.':>6} {'timeout':>8} "
        f"{'v sat.':>7} {'ω sat.':>7} {'stuck':>6} {'1024 steps':>11}  last 10"
    )
    for r in results:
        train, unseen = r["evaluation"]["train_4x4"], r["evaluation"][UNSEEN_SOLO]
        sat = r["actor_saturation"]
        long = r["success_paper_time_limit"]
        long_text = (
            f"{100 * long['train_4x4']:.0f}/{100 * long[UNSEEN_SOLO]:.0f} %" if long else "-"
        )
        print(
            f"{r['variant'] + ' s' + str(r['seed']):<40} {100 * train['success_rate']:5.0f}% "
            f"{100 * unseen['success_rate']:6.0f}% {100 * train['collision_rate']:5.0f}% "
            f"{100 * train['timeout_rate']:7.0f}% {100 * sat['v_saturated']:6.0f}% "
            f"{100 * sat['omega_saturated']:6.0f}% {100 * sat['v_stuck_against_critic']:5.0f}% "
            f"{long_text:>11}  "
            f"{r['training']['last_episodes_outcomes']}"
        )
    RESULTS.mkdir(parents=True, exist_ok=True)
    (RESULTS / "ablation.json").write_text(
        json.dumps(
            {
                "command": "python benchmarks/bench_ablation.py " + " ".join(sys.argv[1:]),
                "machine": f"{platform.machine()}, {os.cpu_count()} cores, load {os.getloadavg()}",
                "results": results,
            },
            indent=1,
        )
    )
    plot(results, RESULTS / "ablation.png")
    print(f"results: {RESULTS / 'ablation.json'}, {RESULTS / 'ablation.png'}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
