"""``FlSwarmNavParallel``: the whole swarm as a PettingZoo ``ParallelEnv``, one agent per robot.

::

    from fl_swarm_bringup.pettingzoo_env import FlSwarmNavParallel
    env = FlSwarmNavParallel(overrides=["training.num_robots=4"])   # the paper's training rooms
    observations, infos = env.reset(seed=0)
    while env.agents:
        actions = {agent: env.action_space(agent).sample() for agent in env.agents}
        observations, rewards, terminations, truncations, infos = env.step(actions)

Agents ``robot_0`` … ``robot_{N-1}``, each with :mod:`fl_swarm_bringup.gym_env`'s observation,
action, reward, termination and truncation (the same
:class:`~fl_swarm_bringup.gym_env.NavigationWorld` and task step). Configured like a run, as that
env is.

- The training layout gives every robot its own room (the paper's training); a layout with
  fewer arenas than robots (``layout="eval_real_4x3"``, the unseen arena) puts them all in one,
  where a robot that touches another has collided (its lidar sees the other as a solid).
- Termination is per agent: an agent whose episode ended leaves ``agents`` and stands where it
  stopped (an obstacle to the others in a shared arena) until every agent is done; the next
  ``reset()`` gives everyone their next episode. (Our evaluation's ``swarm`` mode instead gives a
  robot its next episode at once; this env keeps PettingZoo's one-episode-per-reset contract.)
- ``reset(seed=s)`` restarts from training seed ``s``; ``options``: ``episode_set`` (``train``,
  ``validation``, ``test``: the evaluation's ``rooms`` / ``swarm`` episodes) and ``layout``, kept
  until switched again.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray
from pettingzoo import ParallelEnv

from fl_swarm_agent.config import AgentConfig
from fl_swarm_bringup.gym_env import (
    RENDER_FPS,
    NavigationWorld,
    action_space,
    check_episode_set,
    observation_space,
    render_frame,
    resolve_env_config,
    step_info,
)
from fl_swarm_bringup.render import EpisodeRecorder
from fl_swarm_sim.arena import ArenaConfig
from fl_swarm_sim.episode_sets import EpisodeSet, held_out_seed
from fl_swarm_sim.layouts import load_layout
from fl_swarm_sim.node_config import SimNodeConfig

AgentId = str


def agent_name(robot: int) -> AgentId:
    return f"robot_{robot}"


class FlSwarmNavParallel(ParallelEnv[AgentId, NDArray[np.float32], NDArray[np.float32]]):  # type: ignore[misc]
    """N robots in the simulator's arena, stepped together; see the module docstring."""

    metadata: dict[str, Any] = {  # noqa: RUF012 - PettingZoo reads it from the class
        "name": "fl_swarm_nav_v0",
        "render_modes": ["rgb_array"],
        "render_fps": RENDER_FPS,
        "is_parallelizable": True,
    }

    def __init__(
        self,
        config: str | Path | None = None,
        *,
        overrides: Sequence[str] = (),
        learning: AgentConfig | None = None,
        sim: SimNodeConfig | None = None,
        episode_set: EpisodeSet = "train",
        layout: str | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.learning, self.sim = resolve_env_config(config, overrides, learning, sim)
        self.render_mode = render_mode
        self.num_robots = self.learning.training.num_robots
        self.possible_agents = [agent_name(i) for i in range(self.num_robots)]
        self._index = {agent: i for i, agent in enumerate(self.possible_agents)}
        self.agents: list[AgentId] = []
        self._observation_space = observation_space(self.learning)
        self._action_space = action_space(self.learning)
        self._run_seed = self.learning.seed
        self._episode_set = check_episode_set(episode_set)
        self._layout = layout or self.sim.layout
        load_layout(self._layout)
        self._worlds: dict[tuple[EpisodeSet, str], NavigationWorld] = {}
        self._world: NavigationWorld | None = None
        self._recorder: EpisodeRecorder | None = None

    @functools.cache  # noqa: B019 - PettingZoo wants the same object per agent
    def observation_space(self, agent: AgentId) -> gym.spaces.Box:
        return self._observation_space

    @functools.cache  # noqa: B019
    def action_space(self, agent: AgentId) -> gym.spaces.Box:
        return self._action_space

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[AgentId, NDArray[np.float32]], dict[AgentId, dict[str, Any]]]:
        if seed is not None:
            self._run_seed = seed
            self._close_worlds()
        options = dict(options or {})
        if "episode_set" in options:
            self._episode_set = check_episode_set(options.pop("episode_set"))
        if "layout" in options:
            self._layout = str(options.pop("layout"))
            load_layout(self._layout)
        if options:  # PettingZoo's API test passes options of its own: say so, do not fail
            gym.logger.warn(f"reset ignores unknown options {sorted(options)}")
        key = (self._episode_set, self._layout)
        world = self._worlds.get(key)
        if world is None:
            world = self._worlds[key] = NavigationWorld(self.learning, self._arena_config(*key))
        latest = world.start()
        self._world = world
        self.agents = list(self.possible_agents)
        if self.render_mode is not None:
            self._recorder = EpisodeRecorder.for_arena(world.arena)
            self._recorder.record(latest)
        observations = {agent_name(i): world.observation(i) for i in range(self.num_robots)}
        infos = {
            agent_name(i): {
                "episode_set": self._episode_set,
                "layout": self._layout,
                "episode": int(latest.episode_ids[i]),
                "start": tuple(float(v) for v in latest.poses[i]),
                "goal": tuple(float(v) for v in latest.goals[i]),
            }
            for i in range(self.num_robots)
        }
        return observations, infos

    def step(
        self, actions: dict[AgentId, NDArray[np.float32]]
    ) -> tuple[
        dict[AgentId, NDArray[np.float32]],
        dict[AgentId, float],
        dict[AgentId, bool],
        dict[AgentId, bool],
        dict[AgentId, dict[str, Any]],
    ]:
        world = self._world
        if world is None or not self.agents:
            raise RuntimeError("every agent's episode is over (or none began): call reset()")
        commands = np.zeros((self.num_robots, 2))
        for agent in self.agents:
            if agent not in actions:
                raise ValueError(f"no action for live agent {agent}")
            command = np.asarray(actions[agent], dtype=np.float64).reshape(-1)
            if command.shape != (2,) or not np.isfinite(command).all():
                raise ValueError(f"{agent}: action must be 2 finite numbers [v, ω]")
            commands[self._index[agent]] = command
        steps = world.step(commands)
        if self._recorder is not None and world.latest is not None:
            self._recorder.record(world.latest)
        observations, rewards, terminations, truncations, infos = {}, {}, {}, {}, {}
        for agent in self.agents:
            step = steps[self._index[agent]]
            assert step is not None
            observations[agent] = world.observation(self._index[agent])
            rewards[agent] = step.reward.total
            terminations[agent] = step.outcome.terminated
            truncations[agent] = step.truncated
            infos[agent] = step_info(step)
        self.agents = [a for a in self.agents if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def render(self) -> NDArray[np.uint8] | None:  # type: ignore[override]
        return render_frame(self.render_mode, self._recorder)

    def close(self) -> None:
        self._close_worlds()

    def _arena_config(self, episode_set: EpisodeSet, layout: str) -> ArenaConfig:
        """The whole swarm's world: the run seed's episodes, or the evaluation's ``rooms`` or
        ``swarm`` episodes of a held-out set (both seeded by the set and the layout alone)."""
        seed = self._run_seed if episode_set == "train" else held_out_seed(episode_set, layout)
        base = dataclasses.replace(self.sim, layout=layout).to_arena_config()
        return dataclasses.replace(base, seed=seed)

    def _close_worlds(self) -> None:
        for world in self._worlds.values():
            world.close()
        self._worlds.clear()
        self._world = None
        self.agents = []
