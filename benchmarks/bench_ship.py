"""Which policy ships: the shipped package against candidate runs' actors, on `validation`
episodes only (issue 21: "re-ship only what is shown better on validation").

Every package is one actor driven by every robot, as ``fl-swarm demo`` and the model card run it:
the shipped one, and for each candidate run the actor of its best robot on the run's own
validation evaluation (what ``fl-swarm export --robot best`` would ship). Each is evaluated on
the validation episodes in the training rooms and in the unseen arena (solo and swarm), under
the training episodes' 25 s and under the paper's 102 s. The score is the mean success of the
three evaluations at 102 s (the limit issue 21's goal is stated at); the shipped package keeps
its place unless a candidate scores higher.

The winner is then shipped with ``fl-swarm export RUN --out .../policies/shipped``, whose model
card carries its `test` figures: those are never looked at here.

    python benchmarks/bench_ship.py runs/robust-make_run/fl4sr_code_reward-s1 ... [--jobs 2]

Writes ``benchmarks/results/robust/ship-candidates.json`` and prints the ranking. A package's
evaluations are kept beside it (``runs/ship-candidates/``) and reused while it is unchanged.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "benchmarks" / "results" / "robust" / "ship-candidates.json"
WORK = ROOT / "runs" / "ship-candidates"
PAPER_LIMIT_STEPS = 1024
LIMITS = {"validation": None, "validation_102s": PAPER_LIMIT_STEPS}
"""Result key → the evaluation's time limit in control steps (None: the training episodes')."""
SHIPPED = "shipped"


def package_digest(package: Path) -> str:
    """SHA-256 of the package's weights and configuration: what its evaluations depend on."""
    from fl_swarm_agent.policy_package import CONFIG_FILE, WEIGHTS_FILE

    digest = hashlib.sha256()
    for name in (WEIGHTS_FILE, CONFIG_FILE):
        digest.update((package / name).read_bytes())
    return digest.hexdigest()


def validation_results(package: Path, out: Path, episodes: int) -> dict[str, Any]:
    """Validation success, collisions and timeouts of one package under both limits; kept in
    ``out`` and reused while the package and the episode count are the same."""
    cache = out / "results.json"
    identity = {"digest": package_digest(package), "episodes": episodes}
    if cache.is_file() and (cached := json.loads(cache.read_text())).get("package") == identity:
        return dict(cached["results"])
    import torch

    from fl_swarm_bringup.policy import evaluate_package

    torch.set_num_threads(1)  # two evaluations share the two cores
    results: dict[str, Any] = {}
    for key, steps in LIMITS.items():
        where = out / key
        where.mkdir(parents=True, exist_ok=True)
        evaluation = evaluate_package(
            package, where, episodes=episodes, episode_set="validation", max_steps=steps
        )
        results[key] = {
            name: {k: entry[k] for k in ("success_rate", "collision_rate", "timeout_rate")}
            for name, entry in evaluation["layouts"].items()
        }
    cache.write_text(json.dumps({"package": identity, "results": results}, indent=1))
    return results


def score(results: dict[str, Any]) -> float:
    """Mean success of the three evaluations at 102 s."""
    entries = results["validation_102s"].values()
    return sum(e["success_rate"] for e in entries) / len(entries)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="candidate run folders")
    parser.add_argument("--episodes", type=int, default=50, help="per robot and evaluation")
    parser.add_argument("--jobs", type=int, default=2)
    args = parser.parse_args(argv)

    from fl_swarm_bringup.policy import package_actor, shipped_policy_dir

    packages: dict[str, tuple[Path, dict[str, Any]]] = {
        SHIPPED: (shipped_policy_dir(), {"package": "the shipped policy"})
    }
    runs = [run.resolve() for run in args.runs]
    names = [run.name for run in runs]
    if len(set(names)) < len(names) or SHIPPED in names:
        parser.error(f"candidate runs need distinct folder names other than {SHIPPED!r}: {names}")
    shown = [str(run.relative_to(ROOT)) if run.is_relative_to(ROOT) else str(run) for run in runs]
    for run, name in zip(runs, shown, strict=True):
        out = WORK / run.name / "package"
        robot, size = package_actor(run, None, out)
        packages[run.name] = (out, {"run": name, "robot": robot, "package_bytes": size})
        print(f"bench_ship: {run.name}: robot {robot} (best on its validation)", file=sys.stderr)
    started = time.monotonic()
    with ProcessPoolExecutor(max_workers=args.jobs) as pool:
        futures = {
            name: pool.submit(validation_results, path, WORK / name, args.episodes)
            for name, (path, _) in packages.items()
        }
        for name, future in futures.items():
            packages[name][1].update(future.result())
            print(f"bench_ship: {name} evaluated ({time.monotonic() - started:.0f} s)")
    ranking = sorted(packages, key=lambda n: (-score(packages[n][1]), n != SHIPPED))
    record = {
        "benchmark": "bench_ship",
        "command": shlex.join(
            ["python", "benchmarks/bench_ship.py", *shown, "--episodes", str(args.episodes)]
        ),
        "episode_set": "validation",
        "episodes_per_robot": args.episodes,
        "score": "mean success over rooms, solo and swarm at 102 s",
        "cpu_count": os.cpu_count(),
        "candidates": {
            name: {**packages[name][1], "score": score(packages[name][1])} for name in ranking
        },
        "winner": ranking[0],
    }
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text(json.dumps(record, indent=2) + "\n")
    for name in ranking:
        r = packages[name][1]
        cells = [
            " / ".join(f"{100 * e['success_rate']:.0f}" for e in r[key].values()) for key in LIMITS
        ]
        print(f"{name}: rooms / solo / swarm success {cells[0]} % (25 s), {cells[1]} % (102 s)")
    print(f"bench_ship: ships {ranking[0]} ({OUT.relative_to(ROOT)})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
