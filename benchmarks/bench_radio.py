"""A paper-size FLDDPG swarm over 1 Mbit/s radios with 5 % frame loss, one namespace per robot.

``tests/netns.py``'s star (aggregator in a hub namespace, sim node in a world namespace, each
agent in its own with a shaped radio to the hub and an unshaped sensor bus to the world) runs
``fl_swarm_bringup.launcher.train_graph`` with ``transport=chunked``: 4 robots, the paper's
26-512-512-2 networks in float32 (2.2 MB per model each way per round), a round after every
episode. Per round: who made it, how long it was open, when each upload arrived, the time from
one round's close to the next (training + upload + download); per robot: payload bytes (the
server's ledger) against the bytes its radio carried (veth counters: chunks, repairs, acks,
DDS discovery and heartbeats) and the frames the link lost.

    python benchmarks/bench_radio.py [--quick]

Needs root (network namespaces); writes benchmarks/results/radio.json and radio.png.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

import netns  # noqa: E402

from fl_swarm_bringup import cli, training  # noqa: E402
from fl_swarm_bringup.run_config import prepare_run_dir, resolve_config  # noqa: E402

RESULTS = ROOT / "benchmarks" / "results"
ROBOTS = 4
RADIO = {"rate_mbit": 1.0, "loss_percent": 5}
OVERRIDES = [
    "federated.strategy=flddpg",
    "federated.encoding=float32",
    "federated.sync_period=1",
    "federated.round_timeout_s=90.0",
    "ddpg.batch_size=256",
]


def read_csv(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as stream:
        return list(csv.DictReader(stream))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="2 episodes of 20 steps")
    parser.add_argument("--runs-dir", type=Path, default=ROOT / "runs" / "bench_radio")
    args = parser.parse_args()
    reason = netns.unavailable_reason()
    if reason is not None:
        print(f"bench_radio: skipped: {reason}")
        return 0
    episodes, steps = (2, 20) if args.quick else (6, 100)
    argv = ["train", "--robots", str(ROBOTS), "--episodes", str(episodes), "--steps", str(steps)]
    argv += ["--runs-dir", str(args.runs_dir), "--name", time.strftime("%Y%m%d_%H%M%S")]
    argv += [item for override in OVERRIDES for item in ("--set", override)]
    run = resolve_config(cli.build_parser().parse_args(argv))
    prepare_run_dir(run, resume=False)
    load_start = os.getloadavg()
    with netns.swarm_star(ROBOTS) as net:
        for robot in range(ROBOTS):
            net.shape_radio(robot, **RADIO)
        before = [net.radio_bytes(r) for r in range(ROBOTS)]
        started = time.monotonic()
        summary = training.train_graph(
            run, resume=False, transport="chunked", transfer_deadline_s=80.0, place=net.place
        )
        wall = time.monotonic() - started
        after = [net.radio_bytes(r) for r in range(ROBOTS)]
        drops = [net.radio_drops(r) for r in range(ROBOTS)]
    rounds = read_csv(run.run_dir / "aggregator" / "rounds.csv")
    ledger = read_csv(run.run_dir / "aggregator" / "server_ledger.csv")
    robots = []
    for robot in range(ROBOTS):
        payload = {"up": 0, "down": 0}
        for row in ledger:
            if int(row["robot_id"]) == robot:
                payload[row["direction"]] += int(row["bytes"])
        wire = {d: after[robot][d] - before[robot][d] for d in ("up", "down")}
        robots.append(
            {
                "robot": robot,
                "payload_bytes": payload,
                "radio_bytes": wire,
                "radio_over_payload": {
                    d: round(wire[d] / payload[d], 3) if payload[d] else None for d in wire
                },
                "frames_lost": drops[robot]["loss"],
                "frames_dropped_by_full_queue": drops[robot]["queue"],
            }
        )
    closes = [float(r["closed_unix_s"]) for r in rounds]
    table = []
    for i, row in enumerate(rounds):
        arrivals = dict(item.split(":") for item in row["arrivals_s"].split())
        table.append(
            {
                "round": int(row["round"]),
                "reason": row["reason"],
                "contributors": [int(r) for r in row["contributors"].split()],
                "missing": [int(r) for r in row["missing"].split()],
                "open_s": float(row["open_s"]),
                "arrival_s": {int(k): float(v) for k, v in arrivals.items()},
                "since_previous_close_s": round(closes[i] - closes[i - 1], 1) if i else None,
            }
        )
    result = {
        "machine": platform.platform(),
        "cpus": os.cpu_count(),
        "load_average_start": load_start,
        "load_average_end": os.getloadavg(),
        "radio": RADIO,
        "robots": ROBOTS,
        "episodes": episodes,
        "steps_per_episode": steps,
        "overrides": OVERRIDES,
        "wall_time_s": round(wall, 1),
        "run_dir": str(run.run_dir),
        "rounds": table,
        "per_robot": robots,
        "final_average_reward": summary.get("final_average_reward"),
    }
    for row in table:
        print(
            f"round {row['round']}: {row['reason']:7s} with {row['contributors']} missing "
            f"{row['missing']}, open {row['open_s']:.1f} s, arrivals {row['arrival_s']}, "
            f"{row['since_previous_close_s']} s after the previous close"
        )
    for r in robots:
        print(
            f"robot {r['robot']}: payload up {r['payload_bytes']['up'] / 1e6:.2f} MB down "
            f"{r['payload_bytes']['down'] / 1e6:.2f} MB; radio up "
            f"{r['radio_bytes']['up'] / 1e6:.2f} MB down {r['radio_bytes']['down'] / 1e6:.2f} MB "
            f"({r['radio_over_payload']}); frames lost {r['frames_lost']}"
        )
    print(f"wall time {wall:.0f} s")
    if not args.quick:
        (RESULTS / "radio.json").write_text(json.dumps(result, indent=2) + "\n")
        plot(result, RESULTS / "radio.png")
        print(f"wrote {RESULTS / 'radio.json'} and radio.png")
    return 0


def plot(result: dict[str, Any], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rounds = result["rounds"]
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4))
    numbers = [r["round"] for r in rounds]
    cycle = [r["since_previous_close_s"] or 0.0 for r in rounds]
    left.bar(numbers, cycle, color="#9ecae1", label="since the previous round closed")
    left.bar(
        numbers, [r["open_s"] for r in rounds], color="#3182bd", label="open (first to last upload)"
    )
    for r in rounds:
        for at in r["arrival_s"].values():
            left.plot(r["round"], at, "k.", ms=5)
    left.set_xlabel("round")
    left.set_ylabel("seconds")
    left.set_title("Rounds over 1 Mbit/s radios, 5 % loss (dots: uploads)")
    left.legend(fontsize=8)
    per_robot = result["per_robot"]
    x = range(len(per_robot))
    for offset, direction, colour in ((-0.2, "up", "#e6550d"), (0.2, "down", "#31a354")):
        left_bars = [r["payload_bytes"][direction] / 1e6 for r in per_robot]
        wire = [r["radio_bytes"][direction] / 1e6 for r in per_robot]
        right.bar([i + offset for i in x], wire, 0.38, color=colour, alpha=0.35)
        right.bar([i + offset for i in x], left_bars, 0.38, color=colour, label=f"{direction}")
    right.set_xticks(list(x), [f"robot {r['robot']}" for r in per_robot])
    right.set_ylabel("MB")
    right.set_title("Payload (solid) vs bytes on the radio (pale)")
    right.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
