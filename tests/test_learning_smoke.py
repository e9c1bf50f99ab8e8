"""CI knows whether learning works: the robots' DDPG learner, unchanged, solves Pendulum-v1.

The same ``DDPGAgent``, networks and replay buffer the robots train with learn gymnasium's
Pendulum-v1 from scratch (``benchmarks/bench_pendulum.py``'s configuration and loop). A change
that breaks learning (the TD target, the actor step, target updates, the replay) leaves the
pendulum hanging at a return of about -1,200 to -1,600 per 200-step episode; a learner that
works swings it up and holds it above -200 (published DDPG: -200..-150).

8,000 steps with seed 0 took 87 s on one thread of the shared 2-core machine under load and
evaluated at a mean return of -115 (seed 1: -143) over 10 greedy episodes, against this test's
bound of -400 (the issue's "solved"); 6,000 steps with 64x64 networks did not learn (-1,557),
and neither did the same 8,000 steps with a frozen actor (ddpg.actor_lr=0: -1,322, seed 1 -1,415).
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))

import bench_pendulum

pytestmark = pytest.mark.slow
HANG_TIMEOUT_S = 1200
"""The session's 300 s per test (pyproject.toml) is a hang guard; this test is CPU-bound and
takes its 87 s times the number of processes sharing a core: it passed in 148 s in a loaded CI
run and was cut off at 300 s while a loaded-machine check (two hogs and its tests) and a CI run
shared the two cores."""

STEPS = 8_000
SEED = 0
SOLVED_RETURN = -400.0
"""Mean greedy return over 10 evaluation episodes that counts as solved."""


@pytest.mark.timeout(HANG_TIMEOUT_S)
def test_the_ddpg_learner_solves_pendulum():
    # Prepare
    torch.set_num_threads(1)
    torch.manual_seed(SEED)
    config = bench_pendulum.pendulum_config([f"seed={SEED}"])

    # Execute
    agent, returns = bench_pendulum.train_pendulum(config, STEPS, SEED)
    evaluation = bench_pendulum.evaluate(agent, episodes=10, seed=10_000 + SEED)

    # Assert: it learned, judged on episodes it did not train on.
    assert np.mean(returns[:5]) < SOLVED_RETURN, "the untrained pendulum should hang"
    assert np.mean(evaluation) >= SOLVED_RETURN, (
        f"greedy return {np.mean(evaluation):.0f} over 10 episodes (training's last 10: "
        f"{np.mean(returns[-10:]):.0f}); the learner no longer learns"
    )
