"""Simulator speed: in-process Arena steps and the sim node in lockstep with 4 responder processes.

Definitions: a *world step* is one control step (0.1 s simulated) of all N robots, i.e. one
``Arena.step`` with N commands and N scans; a *robot step* is one robot's share of it
(world steps/s × N). The paper's experiment is 4 robots × 120 episodes × 1024 steps ≈ 0.5 M
robot steps = 123 k world steps.

Targets: in-process ≥ 500 world steps/s (4 robots, 360 beams, one core); sim node in lockstep
with 4 trivial responder processes ≥ 300 world steps/s. The machine is shared by several
engineers: the load average is recorded with every figure, and figures under load are
pessimistic.

The node benchmark also reports each process's CPU per world step (user + system, all threads,
from /proc), which varies less with the load than the rate does: the sim node's CPU minus the
in-process step is what ROS costs it. ``--repeats N`` measures each configuration N times and
records the spread.

Run: ``.venv/bin/python benchmarks/bench_sim.py [--quick] [--repeats N]``; writes
benchmarks/results/sim.json.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
for _pkg in ("fl_swarm_sim", "fl_swarm_msgs_py"):
    if str(REPO / _pkg) not in sys.path:
        sys.path.insert(0, str(REPO / _pkg))

import numpy as np  # noqa: E402

from fl_swarm_msgs_py.isolation import isolate_ros_environment  # noqa: E402
from fl_swarm_sim.arena import Arena, ArenaConfig  # noqa: E402
from fl_swarm_sim.lidar import LidarConfig  # noqa: E402

NUM_ROBOTS = 4
PAPER_ROBOT_STEPS = 4 * 120 * 1024
RESULTS = REPO / "benchmarks" / "results" / "sim.json"
SIM_PARAMS = ["-p", f"num_robots:={NUM_ROBOTS}", "-p", "step_timeout_s:=1.0"]
SIM_PARAMS += ["-p", "start_timeout_s:=60.0"]


def responder_args(robot_id: int) -> list[str]:
    return ["-p", f"robot_id:={robot_id}", "-p", "angular_z:=0.5", "-r", f"__node:=resp_{robot_id}"]


def load() -> float:
    return os.getloadavg()[0]


def cpu_seconds(pid: int) -> float:
    """User + system CPU time [s] of process ``pid``, all its threads."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def bench_in_process(num_beams: int, seconds: float) -> dict[str, Any]:
    """World steps/s of one Arena (train_4x4, 4 robots) with random commands and resets."""
    range_max = 10.0 if num_beams == 720 else 3.5
    range_min = 0.2 if num_beams == 720 else 0.12
    lidar = LidarConfig(num_beams=num_beams, range_min=range_min, range_max=range_max)
    rng = np.random.default_rng(0)
    with Arena(ArenaConfig(num_robots=NUM_ROBOTS, layout="train_4x4", lidar=lidar)) as arena:
        obs = arena.reset()
        commands = np.column_stack(
            [rng.uniform(0.0, 0.22, (4096, NUM_ROBOTS)).ravel(), rng.uniform(-1.5, 1.5, 4096 * 4)]
        ).reshape(4096, NUM_ROBOTS, 2)
        for k in range(50):  # warm-up
            obs = arena.step(commands[k])
        load_before = load()
        steps, resets = 0, 0
        start = time.perf_counter()
        cpu_start = time.process_time()
        while time.perf_counter() - start < seconds:
            obs = arena.step(commands[steps % 4096])
            steps += 1
            if obs.done.any():
                resets += int(obs.done.sum())
                obs = arena.reset_robots(obs.done)
        wall = time.perf_counter() - start
        cpu = time.process_time() - cpu_start
    return {
        "beams": num_beams,
        "world_steps": steps,
        "episode_resets": resets,
        "world_steps_per_s": steps / wall,
        "robot_steps_per_s": steps * NUM_ROBOTS / wall,
        "world_steps_per_cpu_s": steps / cpu,
        "ms_per_world_step": 1e3 * wall / steps,
        "load_avg_1min": round((load_before + load()) / 2, 2),
    }


def _child_env() -> dict[str, str]:
    env = dict(os.environ)  # the claimed domain, and the ros-wheels bootstrap pair
    paths = [str(REPO / "fl_swarm_sim"), str(REPO / "fl_swarm_msgs_py")]
    env["PYTHONPATH"] = os.pathsep.join([*paths, env.get("PYTHONPATH", "")])
    env["PYTHONUNBUFFERED"] = "1"
    return env


def bench_node(seconds: float, log_dir: Path) -> dict[str, Any]:
    """Lockstep sim node + 4 responder processes; the node reports its own step rate."""
    env = _child_env()
    log_dir.mkdir(parents=True, exist_ok=True)
    sim_log = log_dir / "bench_sim_node.log"
    python = sys.executable
    with open(sim_log, "wb") as out:
        sim = subprocess.Popen(
            [python, "-m", "fl_swarm_sim.sim_node", "--ros-args", *SIM_PARAMS],
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
    responders = [
        subprocess.Popen(
            [python, "-m", "fl_swarm_sim.responder_node", "--ros-args", *responder_args(i)],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        for i in range(NUM_ROBOTS)
    ]
    try:
        deadline = time.monotonic() + 90.0
        while "stepping" not in sim_log.read_text(errors="replace"):
            if sim.poll() is not None or time.monotonic() > deadline:
                raise RuntimeError(f"sim node did not start stepping; see {sim_log}")
            time.sleep(0.1)  # polling a log file, not waiting for ROS discovery
        load_before = load()
        cpu_before = [cpu_seconds(p.pid) for p in [sim, *responders]]
        time.sleep(seconds)  # the measurement window itself
        cpu_after = [cpu_seconds(p.pid) for p in [sim, *responders]]
        sim.send_signal(signal.SIGINT)
        sim.wait(timeout=30)
    finally:
        for proc in [sim, *responders]:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        for proc in [sim, *responders]:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
    text = sim_log.read_text(errors="replace")
    match = re.search(r"stopped after step (\d+), ([\d.]+) steps/s", text)
    if not match:
        raise RuntimeError(f"no summary line in {sim_log}")
    missed = sum(int(m) for m in re.findall(r"(\d+) missed", text.split("stopped after")[-1]))
    rate = float(match.group(2))
    steps = rate * seconds  # the node's own rate, over the window
    cpu_ms = [
        1e3 * (after - before) / steps for before, after in zip(cpu_before, cpu_after, strict=True)
    ]
    return {
        "world_steps": int(match.group(1)),
        "world_steps_per_s": rate,
        "robot_steps_per_s": rate * NUM_ROBOTS,
        "missed_answers": missed,
        "sim_node_cpu_ms_per_step": round(cpu_ms[0], 3),
        "responder_cpu_ms_per_step": [round(c, 3) for c in cpu_ms[1:]],
        "load_avg_1min": round((load_before + load()) / 2, 2),
    }


def spread(runs: list[dict[str, Any]], key: str) -> dict[str, float]:
    values = sorted(r[key] for r in runs)
    return {"min": values[0], "median": float(np.median(values)), "max": values[-1]}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="short windows (smoke test)")
    parser.add_argument("--repeats", type=int, default=1, help="measure each configuration N times")
    args = parser.parse_args()
    seconds = 1.5 if args.quick else 5.0
    claim = isolate_ros_environment()
    os.environ.setdefault("OMP_NUM_THREADS", "1")

    log_dir = Path(tempfile.gettempdir()) / "fl_swarm_bench"
    in_process_runs: list[dict[str, Any]] = []
    node_runs: list[dict[str, Any]] = []
    for _ in range(max(1, args.repeats)):  # interleaved, so a load change hits both alike
        in_process_runs += [bench_in_process(b, seconds) for b in (24, 360, 720)]
        node_runs.append(bench_node(4.0 if args.quick else 15.0, log_dir))
    # The median run of each configuration stands for it; all runs are kept.
    in_process = []
    for beams in (24, 360, 720):
        runs = sorted(
            (r for r in in_process_runs if r["beams"] == beams),
            key=lambda r: r["world_steps_per_s"],
        )
        in_process.append({**runs[(len(runs) - 1) // 2], "runs": len(runs)})
        if len(runs) > 1:
            in_process[-1]["spread_world_steps_per_s"] = spread(runs, "world_steps_per_s")
    node_runs.sort(key=lambda r: r["world_steps_per_s"])
    node = {**node_runs[(len(node_runs) - 1) // 2], "runs": len(node_runs)}
    if len(node_runs) > 1:
        node["spread_world_steps_per_s"] = spread(node_runs, "world_steps_per_s")
        node["all_runs"] = node_runs
    ref = next(r for r in in_process if r["beams"] == 360)
    node["ratio_to_in_process_360"] = node["world_steps_per_s"] / ref["world_steps_per_s"]
    paper_world_steps = PAPER_ROBOT_STEPS / NUM_ROBOTS
    result = {
        "definition": "world step = one 0.1 s control step of all 4 robots; robot step = 1/4",
        "machine": {"cpus": os.cpu_count(), "note": "shared by several engineers"},
        "command": "benchmarks/bench_sim.py"
        + (f" --repeats {args.repeats}" if args.repeats > 1 else ""),
        "executor": "sim node and responders: rclpy EventsExecutor (events_executor=True)",
        "in_process": in_process,
        "sim_node_lockstep_4_responders": node,
        "targets": {"in_process_world_steps_per_s": 500, "node_world_steps_per_s": 300},
        "paper_experiment_minutes": {
            "in_process_360": paper_world_steps / ref["world_steps_per_s"] / 60,
            "sim_node": paper_world_steps / node["world_steps_per_s"] / 60,
        },
    }
    claim.release()

    print(f"{'configuration':<44}{'world st/s':>11}{'robot st/s':>11}{'ms/step':>9}{'load':>6}")
    for r in in_process:
        name = f"in-process, 4 robots, {r['beams']} beams"
        print(
            f"{name:<44}{r['world_steps_per_s']:>11.0f}{r['robot_steps_per_s']:>11.0f}"
            f"{r['ms_per_world_step']:>9.2f}{r['load_avg_1min']:>6.1f}"
        )
    print(
        f"{'sim node lockstep + 4 responder processes':<44}{node['world_steps_per_s']:>11.0f}"
        f"{node['robot_steps_per_s']:>11.0f}{1e3 / node['world_steps_per_s']:>9.2f}"
        f"{node['load_avg_1min']:>6.1f}"
    )
    print(
        f"CPU per world step: sim node {node['sim_node_cpu_ms_per_step']:.2f} ms, responders "
        + " ".join(f"{c:.2f}" for c in node["responder_cpu_ms_per_step"])
        + " ms"
    )
    for r in in_process:
        if "spread_world_steps_per_s" in r:
            sp = r["spread_world_steps_per_s"]
            print(f"in-process {r['beams']} beams over {r['runs']} runs: {sp}")
    if "spread_world_steps_per_s" in node:
        print(f"sim node over {node['runs']} runs: {node['spread_world_steps_per_s']}")
    print(
        f"node / in-process (360 beams): {node['ratio_to_in_process_360']:.2f}; "
        f"paper experiment ({PAPER_ROBOT_STEPS} robot steps): "
        f"{result['paper_experiment_minutes']['in_process_360']:.1f} min in-process, "
        f"{result['paper_experiment_minutes']['sim_node']:.1f} min through the node "
        "(simulation only, excluding learning)"
    )
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + "\n")
    print(f"wrote {RESULTS.relative_to(REPO)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
