"""The hardware chain in simulation: camera image → whycode_localiser → pose → agent → Twist.

A policy trained for a few seconds drives through the unseen 4 × 3 m arena twice at once, each
way on a ROS domain of its own: once on the localiser's poses alone (the sim publishes no true
pose) and once on true poses (see :mod:`camera_chain`). With 3 episodes a way, one episode that
ends differently moves the success rate by 33 points, so the test asserts what few episodes can
show: the chain closes with no true pose, both ways drive the same routes, the localised poses
are millimetre-accurate along the trajectory, and the outcomes agree episode by episode but for
at most one. The 5-point success criterion is measured over more episodes by
``benchmarks/bench_camera_chain.py``.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from fl_swarm_bringup import cli, node_set, training
from fl_swarm_bringup.run_config import prepare_run_dir, resolve_config
from fl_swarm_msgs_py.isolation import claim_free_domain_id

sys.path.insert(0, str(Path(__file__).resolve().parent))

import together
from camera_chain import ROBOT, run_chain

pytestmark = [pytest.mark.ros, pytest.mark.slow]

EPISODES = 3
STEPS = 60
"""Per episode (6 s): the quickly trained policy mostly reaches the time limit."""
SEED = 10_007
"""Starts and goals no robot trained on."""


@pytest.fixture(scope="module")
def policy(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    """A 1-robot policy trained in process for a few seconds; its checkpoint and the agent
    overrides that evaluate it."""
    runs = tmp_path_factory.mktemp("policy")
    argv = ["train", "--in-process", "--strategy", "iddpg", "--robots", "1", "--episodes", "6"]
    argv += ["--steps", "60", "--seed", "7", "--runs-dir", str(runs), "--name", "tiny"]
    for item in ("network.hidden_sizes=[32,32]", "ddpg.batch_size=16", "ddpg.learning_starts=16",
                 "federated.budget_bytes=0"):  # fmt: skip
        argv += ["--set", item]
    run = resolve_config(cli.build_parser().parse_args(argv))
    prepare_run_dir(run, resume=False)
    training.train_in_process(run)
    checkpoint = max((run.run_dir / f"robot_{ROBOT}" / "checkpoints").iterdir())
    overrides = [
        *node_set.learning_overrides(run.learning),
        f"training.episodes={EPISODES}",
        f"training.steps_per_episode={STEPS}",
    ]
    return checkpoint, overrides


def test_trained_robot_drives_on_localiser_poses_like_on_true_poses(policy, tmp_path):
    # Prepare
    checkpoint, overrides = policy
    # Execute: the same routes on the localiser's poses only and on true poses, at once, each
    # on a ROS domain of its own (free-running, a run takes its episodes' wall time).
    truth_domain = claim_free_domain_id()
    truth_run = together.InThread(
        run_chain, checkpoint, overrides, tmp_path / "truth", camera_poses=False,
        episodes=EPISODES, seed=SEED, timeout_s=90.0, domain_id=truth_domain.domain_id,
    )  # fmt: skip
    try:
        camera = run_chain(
            checkpoint, overrides, tmp_path / "camera", camera_poses=True, episodes=EPISODES,
            seed=SEED, timeout_s=90.0,
        )  # fmt: skip
    finally:
        truth_run.join(timeout_s=120.0)  # after a failure too: no run left going
        truth_domain.release()
    truth = truth_run.result(timeout_s=120.0)
    # Assert: the camera run finished every episode without a true pose to drive on.
    sim_log = (tmp_path / "camera" / "logs" / "sim_node.log").read_text()
    assert "no ground-truth pose" in sim_log
    assert len(camera.episodes) == len(truth.episodes) == EPISODES
    # The same starts and goals both ways.
    assert camera.goals[:EPISODES] == truth.goals[:EPISODES]
    # Localised poses along the trajectory, millimetre-accurate. Most 2 MB frames are lost in
    # DDS on a loaded machine (benchmark: ~28 % arrive), so only 1 in 10 is required here.
    for run in (camera, truth):
        stats = run.pose_error_stats()
        frames = sum(e.steps for e in run.episodes) / 2  # 5 Hz camera, 10 Hz steps
        assert stats["matched"] >= 0.1 * frames, stats
        assert stats["position_p95_m"] < 0.01, stats
        assert stats["yaw_p95_deg"] < 1.0, stats
    # Outcomes episode by episode: equal but for at most one (free-run timing differs).
    pairs = zip(camera.episodes, truth.episodes, strict=True)
    differ = sum(c.outcome != t.outcome for c, t in pairs)
    assert differ <= 1, ([e.outcome for e in camera.episodes], [e.outcome for e in truth.episodes])
