"""The gymnasium and PettingZoo environments: their API checks, seeding, and that they score a
policy exactly as our own pipeline (RobotController in the in-process runner) does."""

from __future__ import annotations

import csv
import math
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env
from numpy.typing import NDArray
from pettingzoo.test import parallel_api_test

from fl_swarm_agent.config import AgentConfig, ConfigError
from fl_swarm_bringup import gym_env
from fl_swarm_bringup.evaluation import evaluate_policies
from fl_swarm_bringup.gym_env import ENV_ID, FlSwarmNavEnv
from fl_swarm_bringup.pettingzoo_env import FlSwarmNavParallel
from fl_swarm_bringup.run_config import configure

STEPS = 120
SHORT = [f"training.steps_per_episode={STEPS}"]
pytestmark = pytest.mark.filterwarnings("ignore::UserWarning")  # check_env's advice on spaces


def steer(observation: NDArray[np.float32]) -> NDArray[np.float64]:
    """A fixed, deterministic policy that reaches some goals, hits some walls and times out on
    others: turn towards the goal, drive slower the nearer an obstacle ahead."""
    laser, angle = observation[:-2], float(observation[-1])
    ahead = float(laser[10:14].max())  # sectors around 0 rad (sector 12 starts at 0)
    return np.array([0.22 * (1.0 - 0.7 * ahead), float(np.clip(1.5 * angle, -1.5, 1.5))])


def run_episode(env: FlSwarmNavEnv, first: NDArray[np.float32]) -> tuple[str, int, float]:
    observation, total, steps = first, 0.0, 0
    while True:
        # The same float64 actions the evaluation's robots send (a float32 cast would round).
        observation, reward, terminated, truncated, info = env.step(steer(observation))
        total += float(reward)
        steps += 1
        if terminated or truncated:
            return info["outcome"], steps, total


def test_gym_make_builds_the_registered_env_and_it_passes_gymnasiums_checker() -> None:
    env = gym.make(ENV_ID, overrides=SHORT)
    check_env(env.unwrapped, skip_render_check=True)
    by_module = gym.make(f"{gym_env.__name__}:{ENV_ID}", overrides=SHORT)
    observation, _ = by_module.reset(seed=0)
    assert observation.shape == (26,) and observation.dtype == np.float32
    env.close()
    by_module.close()


@pytest.mark.parametrize("layout", ["train_4x4", "eval_real_4x3"])
def test_the_parallel_env_passes_pettingzoos_api_test(layout: str) -> None:
    env = FlSwarmNavParallel(overrides=SHORT, layout=layout)
    parallel_api_test(env, num_cycles=2 * STEPS)
    env.close()


def test_same_seed_same_trajectory_other_seed_other_episodes() -> None:
    # Prepare: two envs, one seeded action sequence (random, so collisions and resets happen).
    actions = np.random.default_rng(7).uniform([0.0, -1.5], [0.25, 1.5], size=(3 * STEPS, 2))

    def trajectory(env: FlSwarmNavEnv, seed: int) -> list[NDArray[np.float32]]:
        observation, _ = env.reset(seed=seed)
        seen = [observation]
        for action in actions.astype(np.float32):
            observation, reward, terminated, truncated, _ = env.step(action)
            seen += [observation, np.float32([reward])]
            if terminated or truncated:
                observation, _ = env.reset()
                seen.append(observation)
        return seen

    first, second = FlSwarmNavEnv(overrides=SHORT), FlSwarmNavEnv(overrides=SHORT)

    # Execute
    a, b = trajectory(first, 3), trajectory(second, 3)
    again = trajectory(first, 3)  # the same env, re-seeded, starts over
    other = trajectory(second, 4)

    # Assert: bit-identical for one seed, a different first episode for another.
    assert len(a) == len(b) == len(again)
    assert all(
        np.array_equal(x, y) and np.array_equal(x, z) for x, y, z in zip(a, b, again, strict=True)
    )
    assert not np.array_equal(a[0], other[0])


def test_the_env_scores_a_policy_as_our_evaluation_does(tmp_path: Path) -> None:
    """Our evaluation (RobotController in the in-process runner, the robots' own code path) and
    the env, driven by the same policy on the same test episodes, log the same episodes: same
    outcome, length and reward, in the training rooms and alone in the unseen arena."""
    # Prepare: two robots, so each has a training room and its own solo episodes.
    two = [*SHORT, "training.num_robots=2"]
    learning, _ = configure(AgentConfig(), {}, two)

    # Execute: the evaluation, with the policy as every robot's actor.
    evaluate_policies(
        tmp_path,
        learning,
        {},
        layouts=["train_4x4", "eval_real_4x3"],
        episodes=3,
        modes=["solo"],
        actors=[steer] * learning.training.num_robots,
    )

    # Assert
    env = FlSwarmNavEnv(overrides=two)
    outcomes = set()
    for layout, key in (("train_4x4", "train_4x4"), ("eval_real_4x3", "eval_real_4x3-solo")):
        with (tmp_path / f"eval_{key}.csv").open() as f:
            logged = list(csv.DictReader(f))
        for robot in range(learning.training.num_robots):
            options = {"episode_set": "test", "layout": layout, "robot": robot, "episode": 0}
            observation, _ = env.reset(options=options)
            for record in [r for r in logged if int(r["robot_id"]) == robot]:
                outcome, steps, reward = run_episode(env, observation)
                assert (outcome, steps) == (record["outcome"], int(record["steps"]))
                assert math.isclose(reward, float(record["reward"]), rel_tol=1e-9, abs_tol=1e-9)
                outcomes.add(outcome)
                observation, _ = env.reset()
    assert outcomes == {"goal", "collision", "timeout"}  # the comparison covered every ending
    env.close()


def test_the_parallel_env_gives_each_robot_its_first_evaluation_episode(tmp_path: Path) -> None:
    # Prepare: the evaluation's rooms episodes, and the parallel env on the same test set.
    learning, _ = configure(AgentConfig(), {}, SHORT)
    evaluate_policies(
        tmp_path,
        learning,
        {},
        layouts=["train_4x4"],
        episodes=1,
        actors=[steer] * learning.training.num_robots,
    )
    with (tmp_path / "eval_train_4x4.csv").open() as f:
        logged = {int(r["robot_id"]): r for r in csv.DictReader(f)}
    env = FlSwarmNavParallel(overrides=SHORT, episode_set="test")

    # Execute
    observations, _ = env.reset()
    totals = dict.fromkeys(env.possible_agents, 0.0)
    steps = dict.fromkeys(env.possible_agents, 0)
    endings: dict[str, str] = {}
    while env.agents:
        actions = {a: steer(observations[a]) for a in env.agents}
        observations, rewards, _, _, infos = env.step(actions)
        for agent, reward in rewards.items():
            totals[agent] += reward
            steps[agent] += 1
            if infos[agent]["outcome"] is not None:
                endings[agent] = infos[agent]["outcome"]

    # Assert
    for robot, record in logged.items():
        agent = f"robot_{robot}"
        assert (endings[agent], steps[agent]) == (record["outcome"], int(record["steps"]))
        assert math.isclose(totals[agent], float(record["reward"]), rel_tol=1e-9, abs_tol=1e-9)
    env.close()


def test_reset_options_choose_robot_episode_and_turns() -> None:
    # Prepare
    cycling = FlSwarmNavEnv(overrides=SHORT, robot=None)
    single = FlSwarmNavEnv(overrides=SHORT)

    # Execute: robot=None plays robot 0, 1, 2, 3, then robot 0's second episode.
    starts = [cycling.reset(seed=2)[1]] + [cycling.reset()[1] for _ in range(4)]
    second = single.reset(seed=2, options={"robot": 0, "episode": 1})[1]
    rooms = {single.reset(options={"robot": k, "episode": 0})[1]["start"] for k in range(4)}

    # Assert
    assert [s["robot"] for s in starts] == [0, 1, 2, 3, 0]
    assert [s["episode"] for s in starts] == [0, 0, 0, 0, 1]
    assert starts[4]["start"] == second["start"] and starts[4]["goal"] == second["goal"]
    assert rooms == {s["start"] for s in starts[:4]}
    with pytest.raises(ValueError, match="robot must be"):
        single.reset(options={"robot": 4})
    with pytest.raises(ValueError, match="episode_set"):
        single.reset(options={"episode_set": "holdout"})
    cycling.close()
    single.close()


def test_rgb_array_render_draws_the_robots_room() -> None:
    env = FlSwarmNavEnv(overrides=SHORT, render_mode="rgb_array")
    observation, _ = env.reset(seed=0)
    before = env.render()
    for _ in range(10):
        observation, *_ = env.step(steer(observation).astype(np.float32))
    after = env.render()
    assert before is not None and after is not None
    assert before.ndim == 3 and before.shape[2] == 3 and before.dtype == np.uint8
    assert before.shape == after.shape and not np.array_equal(before, after)
    env.close()


def test_step_refuses_bad_actions_and_steps_after_the_end() -> None:
    env = FlSwarmNavEnv(overrides=["training.steps_per_episode=1"])
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0], dtype=np.float32))
    *_, truncated, _ = env.step(np.zeros(2, dtype=np.float32))
    assert truncated
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(2, dtype=np.float32))
    env.close()


def test_the_envs_observe_the_scan_history_and_the_previous_command_when_asked() -> None:
    # Prepare: two scans and the previous command, 2 × 24 + 2 + 2 = 52 entries.
    options = [*SHORT, "observation.history=2", "observation.previous_action=true"]
    env = FlSwarmNavEnv(overrides=[*options, "network.obs_dim=52"])
    check_env(env, skip_render_check=True)
    low, high = env.action_space.low, env.action_space.high
    first, _ = env.reset(seed=3)

    # Execute: one command inside the bounds, one beyond them.
    after_one, *_ = env.step(np.array([0.2, 0.5], dtype=np.float32))
    after_two, *_ = env.step(np.array([9.0, -9.0], dtype=np.float32))

    # Assert
    assert env.observation_space.shape == (52,) and env.observation_space.contains(after_two)
    assert first[-2:].tolist() == [0.0, 0.0] and np.array_equal(first[:24], first[24:48])
    assert after_one[-2:].tolist() == pytest.approx([0.2, 0.5])
    assert after_two[-2:].tolist() == pytest.approx([high[0], low[1]])  # as the bounds see it
    assert np.array_equal(after_two[24:48], after_one[:24])
    env.close()
    parallel = FlSwarmNavParallel(overrides=[*options, "network.obs_dim=52"])
    observations, _ = parallel.reset(seed=0)
    assert all(o.shape == (52,) for o in observations.values())
    parallel.close()
    with pytest.raises(ConfigError, match=r"network\.obs_dim=52"):
        FlSwarmNavEnv(overrides=options).reset(seed=0)
