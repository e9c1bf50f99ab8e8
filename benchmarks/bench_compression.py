"""Compression under a budget: FLDDPG with float32, float16 and int8 models, same byte budget.

Each encoding trains the same swarm (``make run``'s profile, ``make_run.yaml`` of fl_swarm_bringup:
4 robots × 50 episodes ≤ 250 steps, paper networks, batch 256) in process, with the same seeds
and the same per-robot budget, and with ``federated.sync_period: 0`` so the period comes from the
budget and the encoding (``fl_swarm_agent.budget.plan``: the smallest p with
⌊M / p⌋ · cycle(p) ≤ budget). Then each trained swarm is evaluated, 20 episodes per robot, in
the training arenas and in the unseen 4 × 3 m arena, as ``make run`` does.

The budget. The paper's 132 MB per robot over 120 episodes, scaled to 50 episodes, is 55 MB. At
55 MB the periods are 4 / 3 / 2 (float32 / float16 / int8), but int8 misses syncing every
episode by 1.5 % (50 × 1.116 MB = 55.8 MB; the same 1.4 % miss as at paper scale, 133.9 MB
against 132) and float16 misses p = 2 by 1 %, so both spend only half to two thirds of the
budget. The benchmark uses the smallest whole-MB budget under which int8 syncs every episode,
⌈M × int8 cycle⌉ = 56 MB: then float32 syncs every 4 episodes (12 rounds, 53.4 MB), float16
every 2 (25 rounds, 55.6 MB), int8 every episode (50 rounds, 55.8 MB). Each encoding spends
≥ 95 % of the same budget, so what differs is how often and how precisely the swarm syncs, not
how much of the budget the period rule leaves unused.

Also measured: what each encoding does to a trained actor (robot 0 of the first float32 run)
through the real codec — max/mean absolute weight error and the largest change of the actor's
commands (v [m/s], ω [rad/s]) over every observation in that robot's replay memory.

One run takes ~5.5 min of a quiet core (training 305 s, evaluation ~20 s; an int8 swarm that
times out in evaluation takes 2 min more): 3 encodings × 2 seeds took 38.5 min while other tests
loaded the machine (load average 3-5 on 2 cores). In-process rounds still close on a wall-clock
timeout (``federated.round_timeout_s``, 30 s), which a very loaded machine could hit; here every
robot merged every planned round, and float32 seed 0 repeated an earlier run exactly. Writes
``benchmarks/results/compression.json`` and ``compression.png`` (``--replot`` redraws the
figure from the JSON).

    python benchmarks/bench_compression.py                  # 3 encodings × seeds 0 1 (~35-40 min)
    python benchmarks/bench_compression.py --control-only   # + float32 every episode, no budget
    python benchmarks/bench_compression.py --quick          # smoke test, tiny, into a temp dir

The control (``--control-only``, ~15 min, added to the JSON and the figure) separates the two
things int8 changes at once here: precision, and syncing every episode instead of every fourth.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from fl_swarm_agent.budget import cycle_bytes, effective_sync_period, plan
from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.ddpg import DDPGAgent
from fl_swarm_agent.robot import CONTROLLER_STATE_FILE
from fl_swarm_bringup import cli, training
from fl_swarm_bringup.evaluation import evaluate_run, evaluation_entry, final_policies
from fl_swarm_bringup.plots import average_over_agents, rewards_by_robot, rolling_mean
from fl_swarm_bringup.reports import load_episodes, load_transfers
from fl_swarm_bringup.run_config import prepare_run_dir, resolve_config
from fl_swarm_msgs_py.wire import Encoding, ModelUpload, decode, encode

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
MAKE_RUN = HERE.parent / "fl_swarm_bringup" / "config" / "make_run.yaml"
ENCODINGS = ("float32", "float16", "int8")
CONTROL_LABEL = "f32 every ep."
"""The control: float32 synced every episode with no budget (what int8 buys, without int8)."""
COLOURS = {"float32": "tab:blue", "float16": "tab:orange", "int8": "tab:green"}
EVAL_LAYOUT = "eval_real_4x3"
QUICK = [
    "--episodes", "4",
    "--steps", "40",
    "--set", "ddpg.batch_size=64",
    "--set", "ddpg.learning_starts=64",
]  # fmt: skip


def train_args(
    encoding: str, seed: int, budget_mb: int, runs_dir: Path, quick: bool, sync_period: int = 0
) -> list[str]:
    """The ``fl-swarm train`` command line of one run (``--in-process``)."""
    name = f"{encoding}-s{seed}" if sync_period == 0 else f"{encoding}-p{sync_period}-s{seed}"
    return [
        "train",
        "--in-process",
        "--config", str(MAKE_RUN),
        "--strategy", "flddpg",
        "--sync-period", str(sync_period),
        "--encoding", encoding,
        "--budget-mb", str(budget_mb),
        "--seed", str(seed),
        "--runs-dir", str(runs_dir),
        "--name", name,
        *(QUICK if quick else []),
    ]  # fmt: skip


def budget_megabytes(config: AgentConfig) -> int:
    """The smallest whole-MB budget under which int8 syncs every episode (see the docstring)."""
    int8_cycle = cycle_bytes("flddpg", 1, config, Encoding.INT8).total
    return math.ceil(config.training.episodes * int8_cycle / 1e6)


def _finite(value: float) -> float | None:
    """JSON has no NaN: a completion time without any success is null."""
    return value if math.isfinite(value) else None


def final_controller_states(run_dir: Path, robots: int) -> list[dict[str, Any]]:
    """Each robot's saved strategy state (budget exhausted, rounds) from its last checkpoint."""
    states = []
    for policy in final_policies(run_dir, robots):
        states.append(json.loads((policy / CONTROLLER_STATE_FILE).read_text()))
    return states


def run_one(
    encoding: str,
    seed: int,
    budget_mb: int,
    runs_dir: Path,
    *,
    quick: bool,
    eval_episodes: int,
    sync_period: int = 0,
) -> dict[str, Any]:
    """Train one swarm, evaluate it and collect what the comparison needs (``sync_period`` 0:
    derived from the budget)."""
    args = cli.build_parser().parse_args(
        train_args(encoding, seed, budget_mb, runs_dir, quick, sync_period)
    )
    run = resolve_config(args)
    prepare_run_dir(run, resume=False)
    config = run.learning
    planned = plan("flddpg", config, Encoding(encoding))
    print(
        f"--- {encoding} seed {seed}: budget {budget_mb} MB/robot, sync every "
        f"{effective_sync_period(config)} episodes ({planned.syncs} rounds planned)",
        flush=True,
    )
    started = time.monotonic()
    summary = training.train_in_process(run)
    train_s = time.monotonic() - started
    started = time.monotonic()
    evaluation = evaluate_run(run.run_dir, episodes=eval_episodes)
    eval_s = time.monotonic() - started

    robots = config.training.num_robots
    transfers = load_transfers(run.run_dir)
    sent: dict[int, int] = defaultdict(int)
    received: dict[int, int] = defaultdict(int)
    downloads: dict[int, int] = defaultdict(int)
    uploads: dict[int, int] = defaultdict(int)
    for transfer in transfers:
        if transfer.direction == "up":
            sent[transfer.robot_id] += transfer.bytes
            uploads[transfer.robot_id] += 1
        else:
            received[transfer.robot_id] += transfer.bytes
            downloads[transfer.robot_id] += 1
    states = final_controller_states(run.run_dir, robots)
    curve = average_over_agents(rewards_by_robot(load_episodes(run.run_dir)))
    rooms, solo = (evaluation_entry(evaluation, mode) for mode in ("rooms", "solo"))
    assert rooms is not None and solo is not None, "evaluate_run evaluates rooms and solo"
    layouts = {rooms[0]: rooms[1], EVAL_LAYOUT: solo[1]}  # the unseen arena one robot at a time
    train_layout = rooms[0]
    measured_cycle = (
        max((sent[r] + received[r]) / downloads[r] for r in range(robots) if downloads[r])
        if any(downloads.values())
        else 0.0
    )
    return {
        "encoding": encoding,
        "seed": seed,
        "budget_bytes": config.federated.budget_bytes,
        "sync_period": effective_sync_period(config),
        "rounds_planned": planned.syncs,
        "planned_bytes_per_robot": planned.total_bytes,
        "planned_cycle_bytes": planned.cycle.total,
        "measured_cycle_bytes_max_robot": round(measured_cycle, 1),
        "uploads_per_robot": [uploads[r] for r in range(robots)],
        "rounds_merged_per_robot": [downloads[r] for r in range(robots)],
        "bytes_sent_per_robot": [sent[r] for r in range(robots)],
        "bytes_received_per_robot": [received[r] for r in range(robots)],
        "bytes_per_robot_max": max(sent[r] + received[r] for r in range(robots)),
        "budget_exhausted_per_robot": [s["strategy"]["budget_exhausted"] for s in states],
        "sync_timeouts_per_robot": [s["sync_timeouts"] for s in states],
        "final_average_reward": summary.get("final_average_reward"),
        "best_average_reward": summary.get("best_average_reward"),
        "training_success_rate_last": summary.get("training_success_rate_last"),
        "success_rate_train_arenas": layouts[train_layout]["success_rate"],
        "success_rate_unseen_arena": layouts[EVAL_LAYOUT]["success_rate"],
        "completion_time_train_arenas_s": _finite(layouts[train_layout]["completion_time_s"]),
        "completion_time_unseen_arena_s": _finite(layouts[EVAL_LAYOUT]["completion_time_s"]),
        "eval_episodes_per_robot": eval_episodes,
        "train_wall_time_s": round(train_s, 1),
        "eval_wall_time_s": round(eval_s, 1),
        "world_steps": summary.get("steps"),
        "learning_curve": [round(float(v), 2) for v in curve],
        "run_dir_name": run.run_dir.name,
        "_run_dir": str(run.run_dir),
    }


def codec_error(run_dir: Path, config: AgentConfig) -> dict[str, Any]:
    """What each encoding does to robot 0's trained actor, through the real codec.

    Weight error over all actor tensors (the action-bound buffers included); output error of the
    actor on every observation in the robot's replay memory, per action dimension.
    """
    checkpoint = final_policies(run_dir, config.training.num_robots)[0]
    agent = DDPGAgent(config, robot_id=0)
    agent.load(str(checkpoint), restore_global_rng=False)
    weights = agent.get_weights()
    observations = torch.as_tensor(agent.replay.state_arrays()["obs"])
    with torch.no_grad():
        reference = agent.actor(observations).numpy()
    copy = DDPGAgent(config, robot_id=0)
    # Learnt actor tensors only (the action bounds are settings, not in the weights).
    parameters = [f"actor.{name}" for name, _ in agent.actor.named_parameters()]
    out: dict[str, Any] = {
        "checkpoint": f"{run_dir.name}/{checkpoint.parent.parent.name}/{checkpoint.name}",
        "observations": int(observations.shape[0]),
        "actor_parameters": int(sum(weights[k].size for k in parameters)),
        "max_abs_actor_weight": float(max(np.abs(weights[k]).max() for k in parameters)),
        "encodings": {},
    }
    for name in ENCODINGS:
        message = ModelUpload(
            robot_id=0, round=1, strategy="flddpg", tensors=weights, num_samples=0, metrics={}
        )
        payload = encode(message, Encoding(name))
        decoded = decode(payload).tensors
        errors = {k: np.abs(decoded[k].astype(np.float64) - v) for k, v in weights.items()}
        actor_errors = np.concatenate([errors[k].ravel() for k in parameters])
        critic_errors = np.concatenate(
            [e.ravel() for k, e in errors.items() if k.startswith("critic.")]
        )
        copy.set_weights(decoded)
        bounds = {
            key: [float(v) for v in decoded[f"actor.{key}"]]
            for key in ("action_low", "action_high")
        }
        with torch.no_grad():
            outputs = copy.actor(observations).numpy()
        difference = np.abs(outputs.astype(np.float64) - reference)
        # The same with the exact bounds: what quantising the learnt weights alone costs.
        copy.set_weights(
            {
                **decoded,
                **{
                    k: v
                    for k, v in weights.items()
                    if k.startswith("actor.") and k not in parameters
                },
            }
        )
        with torch.no_grad():
            weights_only = np.abs(copy.actor(observations).numpy().astype(np.float64) - reference)
        out["encodings"][name] = {
            "model_upload_bytes": len(payload),
            "actor_weight_error_max": float(actor_errors.max()),
            "actor_weight_error_mean": float(actor_errors.mean()),
            "critic_weight_error_max": float(critic_errors.max()),
            "critic_weight_error_mean": float(critic_errors.mean()),
            "actor_output_error_max": [float(v) for v in difference.max(axis=0)],
            "actor_output_error_mean": [float(v) for v in difference.mean(axis=0)],
            "actor_output_error_max_exact_bounds": [float(v) for v in weights_only.max(axis=0)],
            "actor_output_units": ["v m/s", "omega rad/s"],
            "action_bounds_after_decode": bounds,
        }
    return out


def per_encoding(runs: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Means over seeds, with each seed's value beside them."""
    keys = (
        "final_average_reward",
        "success_rate_train_arenas",
        "success_rate_unseen_arena",
        "bytes_per_robot_max",
        "train_wall_time_s",
    )
    table: dict[str, dict[str, Any]] = {}
    for encoding in ENCODINGS:
        mine = [r for r in runs if r["encoding"] == encoding]
        if not mine:
            continue
        row: dict[str, Any] = {
            "seeds": [r["seed"] for r in mine],
            "sync_period": mine[0]["sync_period"],
            "rounds_merged_min": min(min(r["rounds_merged_per_robot"]) for r in mine),
        }
        for key in keys:
            values = [float(r[key]) for r in mine]
            row[key] = {"mean": float(np.mean(values)), "per_seed": values}
        table[encoding] = row
    return table


def plot(
    runs: list[dict[str, Any]],
    path: Path,
    budget_mb: int,
    control: list[dict[str, Any]] | None = None,
) -> Path:
    """Learning curves per encoding (mean over seeds) and evaluation success per encoding, and
    the control runs (float32 every episode, no budget) dashed and grey when there are any."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    figure, (curves, bars) = plt.subplots(
        1, 2, figsize=(12, 4.5), gridspec_kw={"width_ratios": [2, 1]}
    )
    groups = [(encoding, [r for r in runs if r["encoding"] == encoding]) for encoding in ENCODINGS]
    if control:
        groups.append((CONTROL_LABEL, control))
    for index, (name, mine) in enumerate(groups):
        if not mine:
            continue
        length = min(len(r["learning_curve"]) for r in mine)
        mean = np.mean([r["learning_curve"][:length] for r in mine], axis=0)
        megabytes = np.mean([r["bytes_per_robot_max"] for r in mine]) / 1e6
        budget = "no budget" if mine[0]["budget_bytes"] == 0 else f"{megabytes:.1f} MB/robot"
        label = (
            f"{mine[0]['encoding']}: sync every {mine[0]['sync_period']}, {budget} "
            f"({len(mine)} seed{'s' if len(mine) > 1 else ''})"
        )
        colour = COLOURS.get(name, "tab:grey")
        style = "--" if name == CONTROL_LABEL else "-"
        curves.plot(mean, color=colour, alpha=0.3, linewidth=0.8, linestyle=style)
        window = max(3, length // 10)
        smooth = rolling_mean(mean, window)
        curves.plot(smooth, color=colour, linewidth=2.2, linestyle=style, label=label)
        for offset, key in (
            (-0.2, "success_rate_train_arenas"),
            (0.2, "success_rate_unseen_arena"),
        ):
            values = [100 * r[key] for r in mine]
            x = index + offset
            bars.bar(x, np.mean(values), width=0.38, color=colour, alpha=0.9 if offset < 0 else 0.5)
            bars.scatter([x] * len(values), values, color="black", s=12, zorder=3)
    curves.set(
        xlabel="episode",
        ylabel="average reward over agents",
        title=f"FLDDPG under {budget_mb} MB per robot (faint: per episode; bold: rolling mean)",
    )
    curves.grid(alpha=0.3)
    curves.legend(loc="upper left", fontsize="small")
    bars.set_xticks(range(len(groups)), [name for name, _ in groups])
    bars.set(ylabel="evaluation success [%]", title="train arenas (dark) | unseen 4×3 m (light)")
    bars.set_ylim(0, 100)
    bars.grid(alpha=0.3, axis="y")
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path, dpi=120)
    plt.close(figure)
    return path


def add_control(
    out: Path, seeds: list[int], eval_episodes: int, keep_runs: Path | None, *, quick: bool
) -> int:
    """Float32 synced every episode without a budget, seeds as the main runs: does syncing as
    often as int8 does help or hurt by itself? Added to ``compression.json`` as
    ``control_runs``; the figure is redrawn with them."""
    path = out / "compression.json"
    saved = json.loads(path.read_text()) if path.is_file() else {}
    started = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        runs_dir = keep_runs or Path(tmp)
        control = [
            run_one(
                "float32",
                seed,
                0,
                runs_dir,
                quick=quick,
                eval_episodes=eval_episodes,
                sync_period=1,
            )
            for seed in seeds
        ]
    for run in control:
        run.pop("_run_dir")
    saved["control_runs"] = control
    saved["control_wall_time_s"] = round(time.monotonic() - started, 1)
    out.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(saved, indent=1), encoding="utf-8")
    if "runs" in saved:
        plot(saved["runs"], out / "compression.png", saved["budget_mb_per_robot"], control)
    print_runs(control)
    print(f"control added to {path}")
    return 0


def print_runs(runs: list[dict[str, Any]]) -> None:
    print(
        f"{'encoding':<9}{'seed':>5}{'p':>3}{'rounds':>7}{'MB/robot':>10}{'final r':>9}"
        f"{'succ train':>11}{'succ unseen':>12}{'train s':>9}"
    )
    for run in runs:
        print(
            f"{run['encoding']:<9}{run['seed']:>5}{run['sync_period']:>3}"
            f"{min(run['rounds_merged_per_robot']):>7}{run['bytes_per_robot_max'] / 1e6:>10.2f}"
            f"{run['final_average_reward']:>9.1f}{100 * run['success_rate_train_arenas']:>10.0f}%"
            f"{100 * run['success_rate_unseen_arena']:>11.0f}%{run['train_wall_time_s']:>9.0f}"
        )


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="tiny smoke run into a temp dir")
    parser.add_argument("--seeds", type=int, nargs="+", help="default: 0 1 (quick: 0)")
    parser.add_argument("--eval-episodes", type=int, help="per robot and layout (default 20)")
    parser.add_argument("--out", type=Path, help="results folder (default benchmarks/results)")
    parser.add_argument("--keep-runs", type=Path, help="keep the run directories here")
    parser.add_argument("--replot", action="store_true", help="redraw the figure from the JSON")
    parser.add_argument(
        "--control-only",
        action="store_true",
        help="only the control runs (float32 every episode, no budget), added to the JSON",
    )
    args = parser.parse_args(argv)
    out = args.out or (
        Path(tempfile.mkdtemp(prefix="bench_compression_")) if args.quick else RESULTS
    )
    if args.replot:
        saved = json.loads((out / "compression.json").read_text())
        print(
            plot(
                saved["runs"],
                out / "compression.png",
                saved["budget_mb_per_robot"],
                saved.get("control_runs"),
            )
        )
        return 0
    torch.set_num_threads(1)
    seeds = args.seeds or ([0] if args.quick else [0, 1])
    eval_episodes = args.eval_episodes or (2 if args.quick else 20)
    if args.control_only:
        return add_control(out, seeds, eval_episodes, args.keep_runs, quick=args.quick)
    started = time.monotonic()
    with tempfile.TemporaryDirectory() as tmp:
        runs_dir = args.keep_runs or Path(tmp)
        probe = resolve_config(
            cli.build_parser().parse_args(train_args("int8", 0, 0, runs_dir, args.quick))
        )
        budget_mb = budget_megabytes(probe.learning)
        runs = [
            run_one(enc, seed, budget_mb, runs_dir, quick=args.quick, eval_episodes=eval_episodes)
            for seed in seeds  # all encodings of a seed first: a cut-short run stays comparable
            for enc in ENCODINGS
        ]
        reference = next(r for r in runs if r["encoding"] == "float32")
        error = codec_error(Path(reference["_run_dir"]), probe.learning)
    for run in runs:
        run.pop("_run_dir")
    total_s = time.monotonic() - started
    result = {
        "note": (
            "FLDDPG in process, make_run.yaml profile, one torch thread on a shared 2-core "
            "machine; sync period derived from the budget (federated.sync_period 0)"
        ),
        "quick": args.quick,
        "budget_mb_per_robot": budget_mb,
        "episodes": probe.learning.training.episodes,
        "steps_per_episode": probe.learning.training.steps_per_episode,
        "robots": probe.learning.training.num_robots,
        "seeds": seeds,
        "total_wall_time_s": round(total_s, 1),
        "per_encoding": per_encoding(runs),
        "codec_error": error,
        "runs": runs,
    }
    out.mkdir(parents=True, exist_ok=True)
    (out / "compression.json").write_text(json.dumps(result, indent=1), encoding="utf-8")
    plot(runs, out / "compression.png", budget_mb)
    print_runs(runs)
    for name, row in error["encodings"].items():
        print(
            f"{name}: {row['model_upload_bytes']} B, actor weight error max "
            f"{row['actor_weight_error_max']:.2e} mean {row['actor_weight_error_mean']:.2e}, "
            f"output error max v {row['actor_output_error_max'][0]:.2e} m/s, "
            f"ω {row['actor_output_error_max'][1]:.2e} rad/s"
        )
    print(f"total {total_s / 60:.1f} min; written {out / 'compression.json'}, compression.png")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
