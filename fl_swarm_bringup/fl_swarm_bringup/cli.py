"""``fl-swarm``: train, evaluate and compare simulated swarms.

``fl-swarm train`` starts the sim node, N agent nodes and the aggregator as separate OS
processes — the executables ``ros2 run`` would start, found through the ament index — on a ROS
domain no other run uses, with discovery limited to this machine. ``--in-process`` runs the same
components in one process without ROS (:mod:`fl_swarm_bringup.in_process`), for fast experiments.

Every run writes a run directory::

    runs/<name>/config.yaml          the resolved configuration (learning + sim)
    runs/<name>/robot_<i>/           per robot: episodes.csv, communication.csv, checkpoints/,
                                     tensorboard/ (and the node's log in logs/)
    runs/<name>/aggregator/          the aggregator's ledger and checkpoints (graph runs)
    runs/<name>/episodes.csv         all robots' episodes, merged
    runs/<name>/communication.csv    every federated transfer with its exact size
    runs/<name>/summary.json         the paper's metrics, bytes, wall time
    runs/<name>/*.png                reward curve, per-robot rewards, bytes, outcomes

``fl-swarm evaluate RUN`` runs held-out evaluation episodes (default 50 per robot of the ``test``
set) of the trained policies in the training layout and in the unseen evaluation layout, there
one robot at a time (``solo``) and all at once (``swarm``); ``--set validation`` is for choosing
(:mod:`fl_swarm_bringup.evaluation`). ``fl-swarm compare RUN...`` puts runs side by side.
``fl-swarm export RUN`` makes one robot's actor a policy package with a model card, and
``fl-swarm demo`` runs the shipped one in the unseen arena (:mod:`fl_swarm_bringup.policy`).
"""

from __future__ import annotations

import argparse
import math
import shlex
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fl_swarm_agent.policy_package import is_policy_package
from fl_swarm_bringup.compare import write_comparison
from fl_swarm_bringup.evaluation import (
    DEFAULT_EPISODE_SET,
    DEFAULT_EPISODES,
    UNSEEN_MODES,
    evaluate_run,
)
from fl_swarm_bringup.experiment.plan import RECIPES, SCALES
from fl_swarm_bringup.policy import (
    DEMO_EPISODES,
    export_policy,
    model_card,
    print_demo,
    run_demo,
    shipped_policy_dir,
)
from fl_swarm_bringup.reports import EVALUATION_JSON
from fl_swarm_bringup.run_config import (
    CONFIG_YAML,
    DEFAULT_RUNS_DIR,
    LaunchError,
    prepare_run_dir,
    resolve_config,
    resolve_resumed_config,
)
from fl_swarm_bringup.run_lock import RunBusyError, RunClaim, claim_run
from fl_swarm_bringup.training import DEFAULT_SNAPSHOT_EVERY_S, train_graph, train_in_process
from fl_swarm_msgs_py.transport import DDS, TRANSPORTS
from fl_swarm_sim.episode_sets import HELD_OUT_SETS


# ------------------------------------------------------------------------------ CLI
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="fl-swarm", description=__doc__.split("\n\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)

    train = commands.add_parser("train", help="train a simulated swarm")
    train.add_argument("--config", type=Path, help="YAML: learning tree + optional 'sim:' section")
    train.add_argument("--in-process", action="store_true", help="one process, no ROS")
    train.add_argument("--strategy", choices=["iddpg", "snddpg", "seddpg", "flddpg"])
    train.add_argument("--robots", type=int, help="N (paper: 4)")
    train.add_argument("--episodes", type=int, help="M per robot (paper: 120)")
    train.add_argument("--steps", type=int, help="T, steps per episode (paper: 1024)")
    train.add_argument("--seed", type=int)
    train.add_argument("--tau", type=float, help="soft weight update τ (0 = hard FedAvg)")
    train.add_argument("--sync-period", type=int, help="T_wa in episodes (0 = from the budget)")
    train.add_argument("--budget-mb", type=float, help="communication budget [MB] (0 = none)")
    train.add_argument("--encoding", choices=["float32", "float16", "int8"])
    train.add_argument("--layout", help="training layout name or YAML file")
    train.add_argument("--set", action="append", metavar="KEY=VALUE", help="any config key")
    train.add_argument("--name", help="run directory name (default: time-strategy-seed)")
    train.add_argument("--runs-dir", default=str(DEFAULT_RUNS_DIR))
    train.add_argument(
        "--resume",
        action="store_true",
        help="continue the run --name with its saved config.yaml: a graph run from its nodes' "
        "checkpoints, an in-process run from its latest snapshot",
    )
    train.add_argument(
        "--snapshot-every",
        type=float,
        default=DEFAULT_SNAPSHOT_EVERY_S,
        metavar="S",
        help="with --in-process: snapshot the whole swarm every S seconds, for --resume "
        f"(default {DEFAULT_SNAPSHOT_EVERY_S:g}; 0: none)",
    )
    train.add_argument(
        "--domain-id", type=int, help="ROS domain for the graph (default: a free one)"
    )
    train.add_argument(
        "--swarm-key",
        metavar="FILE",
        default="",
        help="HMAC-SHA256 key file for every federated message (default: no authentication)",
    )
    train.add_argument(
        "--transport",
        choices=TRANSPORTS,
        default=DDS,
        help="how the graph's nodes carry federated payloads: dds (default) or chunked "
        "(acknowledged chunks, for slow or lossy radio links)",
    )
    train.add_argument(
        "--transfer-deadline",
        type=float,
        default=None,
        metavar="S",
        help="with --transport chunked: seconds an upload or download may take before its "
        "sender reports it failed (default: the nodes' transfer_deadline_s, 60)",
    )
    train.add_argument(
        "--restarts",
        type=int,
        default=0,
        metavar="N",
        help="restart a crashed aggregator or agent with resume:=true, up to N times in all "
        "(default 0: a crash stops the run)",
    )
    train.add_argument(
        "--checkpoint-every",
        type=int,
        default=None,
        metavar="EPISODES",
        help="agents checkpoint every this many episodes (default 10; 0: only at the end); a "
        "restarted agent resumes from its last checkpoint",
    )
    train.add_argument(
        "--record",
        action="store_true",
        help="graph runs: record the run's ROS traffic (every robot's scan, pose, goal and "
        "commands, the round status) into <run>/recording.mcap, from a recorder node",
    )
    train.add_argument(
        "--record-max-mb",
        type=float,
        default=DEFAULT_RECORD_MAX_MB,
        metavar="MB",
        help=f"with --record: stop recording past this many MB (default {DEFAULT_RECORD_MAX_MB:g})",
    )
    train.add_argument(
        "--evaluate",
        type=int,
        default=0,
        metavar="EPISODES",
        help="then evaluate with this many test episodes per robot (as fl-swarm evaluate)",
    )

    evaluate = commands.add_parser("evaluate", help="evaluate a trained run")
    evaluate.add_argument("run", type=Path)
    evaluate.add_argument(
        "--episodes",
        type=int,
        default=DEFAULT_EPISODES,
        help=f"per robot and evaluation (default {DEFAULT_EPISODES})",
    )
    evaluate.add_argument("--layouts", nargs="+", help="default: training layout + eval_real_4x3")
    evaluate.add_argument(
        "--set",
        dest="episode_set",
        choices=HELD_OUT_SETS,
        default=DEFAULT_EPISODE_SET,
        help="held-out episodes: test (default; report these) or validation (choose on these; "
        "files get -validation)",
    )
    evaluate.add_argument(
        "--modes",
        nargs="+",
        choices=UNSEEN_MODES,
        default=list(UNSEEN_MODES),
        help="how a layout the robots share is run: solo (one robot at a time), swarm (all at "
        "once); default both",
    )
    evaluate.add_argument(
        "--steps",
        type=int,
        help="time limit in control steps (default: the training episodes'); "
        "results go to evaluation-steps<N>.json",
    )
    evaluate.add_argument(
        "--animate", action="store_true", help="also a GIF of one episode per layout (eval_*.gif)"
    )
    evaluate.add_argument(
        "--record",
        action="store_true",
        help="also an MCAP recording per layout (eval_*.mcap: scans, poses, commands, goals, the "
        "arena as markers, on simulated time) for Foxglove or ros2 bag play",
    )
    evaluate.add_argument(
        "--record-episodes",
        type=int,
        metavar="N",
        help="with --record: only each robot's first N episodes (default: all)",
    )

    export = commands.add_parser(
        "export", help="one robot's actor as a policy package, evaluated, with a model card"
    )
    export.add_argument("run", type=Path)
    export.add_argument(
        "--robot",
        default="best",
        help="robot id, or best (default): the best on the run's validation evaluation",
    )
    export.add_argument("--out", type=Path, required=True, help="the package directory")
    export.add_argument(
        "--episodes",
        type=int,
        default=DEFAULT_EPISODES,
        help=f"test episodes per robot and evaluation for the card (default {DEFAULT_EPISODES})",
    )
    export.add_argument(
        "--steps", type=int, help="time limit in control steps (default: the run's)"
    )
    export.add_argument(
        "--training-command",
        help="the command that trained the run, for the card (default: the experiment's, or "
        "one that trains it again from the run's own config.yaml)",
    )

    demo = commands.add_parser(
        "demo", help="the shipped policy in the unseen arena, every robot at once: GIF + picture"
    )
    demo.add_argument("--policy", type=Path, help="a policy package (default: the shipped one)")
    demo.add_argument(
        "--episodes", type=int, default=DEMO_EPISODES, help=f"per robot (default {DEMO_EPISODES})"
    )
    demo.add_argument("--robots", type=int, help="default: as many as the policy trained with")
    demo.add_argument("--out", type=Path, default=Path("runs/demo"))
    demo.add_argument(
        "--record",
        action="store_true",
        help="also an MCAP recording (scans, poses, commands, goals, the arena) of the demo",
    )

    compare = commands.add_parser("compare", help="put runs side by side")
    compare.add_argument("runs", type=Path, nargs="+")
    compare.add_argument("--out", type=Path, default=Path("runs/comparison"))

    experiment = commands.add_parser(
        "experiment", help="the paper's experiment: every strategy × seeds, then a report"
    )
    experiment.add_argument("experiment", choices=["paper"])
    experiment.add_argument("--out", type=Path, help="results folder (runs/experiment-paper)")
    experiment.add_argument(
        "--jobs", type=int, default=2, help="runs at a time on this machine (default 2)"
    )
    experiment.add_argument(
        "--backend",
        choices=["local", "ray"],
        default="local",
        help="local: a pool of --jobs processes here (default); ray: one Ray task per run, on "
        "the cluster at --address or a local instance (docs/cluster.md)",
    )
    experiment.add_argument(
        "--address",
        help="with --backend ray: the cluster, as ray.init takes it (auto, ray://host:10001); "
        "default: start a local Ray instance on loopback",
    )
    experiment.add_argument("--graph", action="store_true", help="train through the ROS graph")
    experiment.add_argument(
        "--snapshot-every",
        type=float,
        default=None,
        metavar="S",
        help="in-process runs snapshot themselves every S seconds, so a rerun resumes them "
        f"(default {DEFAULT_SNAPSHOT_EVERY_S:g})",
    )
    experiment.add_argument(
        "--scale",
        default="paper",
        choices=sorted(SCALES),
        help="how long each run is: "
        + "; ".join(f"{name}: {scale.description}" for name, scale in SCALES.items()),
    )
    experiment.add_argument("--episodes", type=int, help="override the scale's episodes")
    experiment.add_argument("--steps", type=int, help="override the scale's steps per episode")
    experiment.add_argument("--seeds", type=int, default=3, help="seeds 0..N-1 (paper: 3)")
    experiment.add_argument("--only", nargs="+", metavar="CONFIG", help="e.g. iddpg flddpg_hard")
    experiment.add_argument(
        "--recipe",
        default="paper",
        choices=sorted(RECIPES),
        help="learning recipe (experiment/recipes.yaml): "
        + "; ".join(f"{name}: {recipe.description}" for name, recipe in RECIPES.items()),
    )
    experiment.add_argument(
        "--set", action="append", metavar="KEY=VALUE", help="any config key, for every run"
    )
    experiment.add_argument(
        "--fit-exploration",
        action="store_true",
        help="decay the random-action probability over the runs' length to the paper's end "
        "value (2 %%), not over the paper's 120 × 1024 steps",
    )
    experiment.add_argument(
        "--report-only", action="store_true", help="rebuild the report from the finished runs"
    )
    return parser


DEFAULT_RECORD_MAX_MB = 2000.0
"""``--record-max-mb``, counted before compression (a 360-beam scan alone is 1.44 kB of float32
per robot and step)."""


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        if args.command == "train":
            if args.snapshot_every < 0:
                raise LaunchError(f"--snapshot-every must be >= 0 s, got {args.snapshot_every:g}")
            if args.restarts < 0:
                raise LaunchError(f"--restarts must be >= 0, got {args.restarts}")
            if args.in_process and args.restarts:
                raise LaunchError(
                    "--restarts restarts crashed node processes; an in-process run has none"
                )
            if args.in_process and args.record:
                raise LaunchError(
                    "--record records a graph run's ROS traffic; an in-process run has none "
                    "(drop --in-process, or record its evaluation: fl-swarm evaluate RUN --record)"
                )
            if args.in_process and args.transport != DDS:
                raise LaunchError(
                    f"--transport {args.transport} chooses how the graph's nodes carry federated "
                    "payloads; an in-process run hands them over in memory and has no transport "
                    "(drop --in-process or --transport)"
                )
            run = resolve_resumed_config(args) if args.resume else resolve_config(args)
            if not args.in_process and run.learning.training.curriculum:
                raise LaunchError(
                    "training.curriculum trains in process only: the graph's reset_episode "
                    "service cannot carry a goal reach to the sim (add --in-process)"
                )
            claim = _claim(run.run_dir)
            prepare_run_dir(run, resume=args.resume)
            how = "in-process" if args.in_process else "ROS graph"
            print(
                f"fl-swarm: training {run.learning.federated.strategy} with "
                f"{run.learning.training.num_robots} robots × {run.learning.training.episodes} "
                f"episodes ≤ {run.learning.training.steps_per_episode} steps ({how}) "
                f"→ {run.run_dir}",
                file=sys.stderr,
            )
            summary = (
                train_in_process(
                    run,
                    swarm_key_file=args.swarm_key,
                    resume=args.resume,
                    snapshot_every_s=args.snapshot_every,
                )
                if args.in_process
                else train_graph(
                    run,
                    resume=args.resume,
                    domain_id=args.domain_id,
                    swarm_key_file=args.swarm_key,
                    transport=args.transport,
                    transfer_deadline_s=args.transfer_deadline,
                    restarts=args.restarts,
                    checkpoint_every=args.checkpoint_every,
                    record_max_mb=args.record_max_mb if args.record else None,
                )
            )
            _print_summary(run.run_dir, summary)
            if args.evaluate:
                _print_evaluation(run.run_dir, evaluate_run(run.run_dir, episodes=args.evaluate))
            claim.release()
        elif args.command == "evaluate":
            if not (args.run / CONFIG_YAML).is_file():
                raise LaunchError(f"{args.run} is not a run: it has no {CONFIG_YAML}")
            claim = _claim(args.run)
            _print_evaluation(
                args.run,
                evaluate_run(
                    args.run,
                    episodes=args.episodes,
                    layouts=args.layouts,
                    episode_set=args.episode_set,
                    modes=args.modes,
                    animate=args.animate,
                    max_steps=args.steps,
                    record=args.record,
                    record_episodes=args.record_episodes,
                ),
            )
            claim.release()
        elif args.command == "experiment":
            from fl_swarm_bringup.experiment import ExperimentError, experiment_main

            try:
                return experiment_main(args, sys.argv if argv is None else ["fl-swarm", *argv])
            except ExperimentError as error:
                raise LaunchError(str(error)) from error
        elif args.command == "export":
            if not (args.run / CONFIG_YAML).is_file():
                raise LaunchError(f"{args.run} is not a run: it has no {CONFIG_YAML}")
            if args.robot != "best" and not args.robot.isdigit():
                raise LaunchError(f"--robot takes a robot id or best, got {args.robot!r}")
            card = export_policy(
                args.run,
                None if args.robot == "best" else int(args.robot),
                args.out,
                episodes=args.episodes,
                max_steps=args.steps,
                command="fl-swarm " + shlex.join(sys.argv[1:] if argv is None else argv),
                training_command=args.training_command,
            )
            print(model_card(card), file=sys.stderr)
            print(f"fl-swarm: policy package {args.out}", file=sys.stderr)
        elif args.command == "demo":
            policy = args.policy or shipped_policy_dir()
            if not is_policy_package(policy):
                raise LaunchError(f"{policy} is not a policy package (fl-swarm export makes one)")
            if args.episodes < 1:
                raise LaunchError(f"--episodes must be >= 1, got {args.episodes}")
            print(f"fl-swarm: demo of {policy} → {args.out}", file=sys.stderr)
            results = run_demo(
                policy, args.out, episodes=args.episodes, robots=args.robots, record=args.record
            )
            print_demo(results, args.out)
        elif args.command == "compare":
            out = write_comparison(args.runs, args.out)
            print(f"fl-swarm: comparison in {out}", file=sys.stderr)
    except LaunchError as error:
        print(f"fl-swarm: error: {error}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("fl-swarm: interrupted; every process was stopped", file=sys.stderr)
        return 130
    return 0


def _claim(run_dir: Path) -> RunClaim:
    """Hold ``run_dir`` for this command (released when the process ends, however)."""
    try:
        return claim_run(run_dir)
    except RunBusyError as error:
        raise LaunchError(str(error)) from error


def _print_summary(run_dir: Path, summary: dict[str, Any]) -> None:
    print(
        f"fl-swarm: done in {summary.get('wall_time_s', 0):.0f} s — final average reward "
        f"{summary.get('final_average_reward', math.nan):.1f}, N_ci "
        f"{summary.get('catastrophic_interference')}, failed agents "
        f"{summary.get('failed_agents')}, {summary.get('bytes_total', 0) / 1e6:.2f} MB sent",
        file=sys.stderr,
    )
    print(f"fl-swarm: summary {run_dir / 'summary.json'}", file=sys.stderr)
    print(f"fl-swarm: plots   {run_dir / 'reward_curve.png'} (and bytes.png, ...)", file=sys.stderr)


def _print_evaluation(run_dir: Path, results: dict[str, Any]) -> None:
    episode_set = results.get("episode_set", "test")
    if results.get("chooses"):
        print(
            f"fl-swarm: {episode_set} episodes: for choosing; report test episodes instead",
            file=sys.stderr,
        )
    for key, result in results["layouts"].items():
        low, high = result.get("success_interval_95", (math.nan, math.nan))
        completion = result["completion_time_s"]
        print(
            f"fl-swarm: evaluation in {key} ({episode_set}): success "
            f"{100 * result['success_rate']:.0f}% (95% {100 * low:.0f}-{100 * high:.0f}%) "
            f"over {result['episodes']} episodes, completion time "
            f"{math.nan if completion is None else completion:.1f} s, "
            f"trajectories {result.get('picture', '-')}",
            file=sys.stderr,
        )
    name = results.get("file", EVALUATION_JSON)
    print(f"fl-swarm: evaluation {run_dir / name}", file=sys.stderr)


if __name__ == "__main__":
    raise SystemExit(main())
