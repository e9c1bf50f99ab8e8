"""``FlSwarmNav-v0``: one robot of the arena as a gymnasium environment.

For trying another algorithm on our arena, or a standard library's agent beside ours::

    import gymnasium as gym
    import fl_swarm_bringup.gym_env  # registers FlSwarmNav-v0
    env = gym.make("FlSwarmNav-v0", overrides=["training.steps_per_episode=250"])
    # or, without the import: gym.make("fl_swarm_bringup.gym_env:FlSwarmNav-v0")

Nothing here re-implements the task: the world is the simulator's :class:`~fl_swarm_sim.arena.Arena`
and every step is :func:`fl_swarm_agent.navigation.navigation_step` on the scan and pose as an
agent receives them (float32 ranges, yaw through the quaternion), the same call our robots make.

- **Observation**: the robot's (obs_dim,) float32 vector (24 inverted laser sectors, goal
  distance [m], goal angle [rad]); **action**: ``[v m/s, ω rad/s]`` within the learning config's
  action bounds (the paper's), clamped by the arena to the Burger's limits as for our robots.
- **Reward**: the paper's r_g + r_p + r_c + r_a (its terms in ``info["reward_terms"]``).
  **terminated**: goal or collision; **truncated**: ``training.steps_per_episode`` steps.
- **Configured like a run**: a run's YAML (``config=``, what ``fl-swarm train --config`` takes),
  ``--set``-style ``overrides`` (``sim.<name>=…`` for the simulator), or the dataclasses
  themselves (``learning=``, ``sim=``).
- **Which robot, which episodes**: ``robot=k`` plays robot ``k`` of the configured swarm, in its
  room of the training layout with its episodes; ``robot=None`` plays every robot in turn, one
  episode each (one learner sees all the paper's training rooms). ``reset(seed=s)`` restarts
  from training seed ``s``. ``reset(options=…)`` switches, until switched again:

  - ``episode_set``: ``train`` (the run seed's episodes), ``validation`` or ``test`` (the held-out
    episodes :mod:`fl_swarm_bringup.evaluation` measures on);
  - ``layout``: a packaged layout or YAML (the unseen ``eval_real_4x3`` arena: the robot alone,
    the evaluation's ``solo`` episodes of that robot);
  - ``robot``: as above;
  - ``episode``: start from that 0-based episode of the set (fixed routes, reproductions).

  Each (set, layout, robot) keeps its own world, so switching back continues where it was.
- ``render_mode="rgb_array"``: the top view of the robot's room and its current episode.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any, SupportsFloat, cast

import gymnasium as gym
import numpy as np
from numpy.typing import NDArray

from fl_swarm_agent.config import AgentConfig
from fl_swarm_agent.navigation import (
    NavigationStep,
    check_policy_size,
    navigation_step,
    observe_task,
)
from fl_swarm_agent.observation import ObservationStack
from fl_swarm_bringup.evaluation import room_per_robot
from fl_swarm_bringup.in_process import transmitted_pose, transmitted_scan_geometry
from fl_swarm_bringup.render import EpisodeRecorder
from fl_swarm_bringup.run_config import configure, load_run_config
from fl_swarm_sim.arena import Arena, ArenaConfig, Observation
from fl_swarm_sim.episode_sets import EPISODE_SETS, EpisodeSet, held_out_seed
from fl_swarm_sim.layouts import load_layout
from fl_swarm_sim.node_config import SimNodeConfig

ENV_ID = "FlSwarmNav-v0"
Space = gym.spaces.Space[NDArray[np.float32]]
RENDER_FPS = 10


def resolve_env_config(
    config: str | Path | None,
    overrides: Sequence[str],
    learning: AgentConfig | None,
    sim: SimNodeConfig | None,
) -> tuple[AgentConfig, SimNodeConfig]:
    """The learning tree and simulator parameters an env runs with, resolved as a run's are."""
    if learning is not None or sim is not None:
        if config is not None:
            raise ValueError("give a config file or the dataclasses, not both")
        base_sim = dataclasses.asdict(sim) if sim is not None else {}
        return configure(learning or AgentConfig(), base_sim, overrides)
    base_learning, sim_values = load_run_config(None if config is None else Path(config))
    return configure(base_learning, sim_values, overrides)


def observation_space(learning: AgentConfig) -> gym.spaces.Box:
    """Laser sectors in [0, 1] (``observation.history`` scans of them), goal distance in
    [0, ∞) m, goal angle in [-π, π] rad, and with ``observation.previous_action`` the last
    command within the action bounds."""
    obs = learning.observation
    laser = obs.history * obs.num_sectors
    low = [0.0] * laser + [0.0, -math.pi]
    high = [1.0] * laser + [np.inf, math.pi]
    if obs.previous_action:
        low += list(learning.network.action_low)
        high += list(learning.network.action_high)
    return gym.spaces.Box(
        np.array(low, dtype=np.float32), np.array(high, dtype=np.float32), dtype=np.float32
    )


def action_space(learning: AgentConfig) -> gym.spaces.Box:
    """``[v, ω]`` within the actor's bounds (the paper's: v ∈ [0, 0.25], ω ∈ [-π/2, π/2])."""
    return gym.spaces.Box(
        np.array(learning.network.action_low, dtype=np.float32),
        np.array(learning.network.action_high, dtype=np.float32),
        dtype=np.float32,
    )


@dataclasses.dataclass
class _RunningEpisode:
    goal_distance: float
    steps: int = 0
    done: bool = False


class NavigationWorld:
    """An arena world and the navigation task of every robot in it, stepped together."""

    def __init__(self, learning: AgentConfig, arena_config: ArenaConfig) -> None:
        check_policy_size(learning)
        self.learning = learning
        self.arena = Arena(arena_config)
        self.geometry = transmitted_scan_geometry(arena_config.lidar)
        self.latest: Observation | None = None
        self._episodes: list[_RunningEpisode] = []
        self._action_bounds = (
            np.asarray(learning.network.action_low),
            np.asarray(learning.network.action_high),
        )
        self._inputs = [
            ObservationStack(learning.observation, learning.network.action_dim)
            for _ in range(self.arena.num_robots)
        ]

    @property
    def started(self) -> bool:
        return self.latest is not None

    def start(self, robots: Sequence[int] | None = None) -> Observation:
        """New episodes for ``robots`` (all, and the very first ones, if None or not started)."""
        if robots is None or self.latest is None:
            self.latest = self.arena.reset()
            robots = range(self.arena.num_robots)
            self._episodes = [_RunningEpisode(math.inf) for _ in robots]
        else:
            self.latest = self.arena.reset_robots(robots)
        for i in robots:
            task = self._task_observation(i)
            self._episodes[i] = _RunningEpisode(float(task[-2]))
            self._inputs[i].start(task)
        return self.latest

    def observation(self, robot: int) -> NDArray[np.float32]:
        """What ``robot``'s policy sees now (its task observation, with the scan history and
        previous command when the observation section asks for them)."""
        return self._inputs[robot].latest

    def _task_observation(self, robot: int) -> NDArray[np.float32]:
        latest = self._latest()
        return observe_task(
            latest.ranges[robot], self.geometry, *self._pose_and_goal(latest, robot), self.learning
        )

    def step(self, commands: NDArray[np.float64]) -> list[NavigationStep | None]:
        """One world step; per robot the task's step, None for a robot whose episode is over
        (it is sent no command: it stands where its episode ended)."""
        self._latest()
        over = [i for i, e in enumerate(self._episodes) if e.done]
        if over:
            commands = np.array(commands, dtype=np.float64)
            commands[over] = 0.0
        self.latest = latest = self.arena.step(commands)
        steps: list[NavigationStep | None] = []
        for i, episode in enumerate(self._episodes):
            if episode.done:
                steps.append(None)
                continue
            episode.steps += 1
            step = navigation_step(
                latest.ranges[i],
                self.geometry,
                *self._pose_and_goal(latest, i),
                previous_goal_distance=episode.goal_distance,
                steps_taken=episode.steps,
                config=self.learning,
            )
            episode.goal_distance = step.goal_distance
            episode.done = step.ending is not None
            # The command as the policy's bounds see it (the observation space's range).
            self._inputs[i].push(step.observation, np.clip(commands[i], *self._action_bounds))
            steps.append(step)
        return steps

    def episode_over(self, robot: int) -> bool:
        return not self._episodes or self._episodes[robot].done

    def close(self) -> None:
        self.arena.close()

    def _latest(self) -> Observation:
        if self.latest is None:
            raise RuntimeError("the world has no episode yet: call reset() first")
        return self.latest

    @staticmethod
    def _pose_and_goal(
        latest: Observation, robot: int
    ) -> tuple[tuple[float, float, float], tuple[float, float]]:
        pose = transmitted_pose(*latest.poses[robot])
        return pose, (float(latest.goals[robot, 0]), float(latest.goals[robot, 1]))


def step_info(step: NavigationStep) -> dict[str, Any]:
    """What a step's ``info`` says beyond the reward: the terms, and how the episode ended."""
    terms = step.reward
    return {
        "reward_terms": {
            "goal": terms.goal,
            "progress": terms.progress,
            "collision": terms.collision,
            "approach": terms.approach,
            "step": terms.step,
        },
        "outcome": None if step.ending is None else step.ending.value,
    }


def render_frame(
    render_mode: str | None, recorder: EpisodeRecorder | None
) -> NDArray[np.uint8] | None:
    """What ``render()`` returns for both envs: the current picture, or None without a mode."""
    if render_mode is None:
        gym.logger.warn("render() without a render_mode: make the env with rgb_array")
        return None
    if recorder is None:
        raise RuntimeError("nothing to render yet: call reset() first")
    return recorder.frame()


def check_episode_set(value: object) -> EpisodeSet:
    if value not in EPISODE_SETS:
        raise ValueError(f"episode_set must be one of {EPISODE_SETS}, got {value!r}")
    return value  # type: ignore[return-value]


class FlSwarmNavEnv(gym.Env[NDArray[np.float32], NDArray[np.float32]]):
    """One robot of the swarm in the simulator's arena; see the module docstring."""

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": RENDER_FPS}  # noqa: RUF012

    def __init__(
        self,
        config: str | Path | None = None,
        *,
        overrides: Sequence[str] = (),
        learning: AgentConfig | None = None,
        sim: SimNodeConfig | None = None,
        robot: int | None = 0,
        episode_set: EpisodeSet = "train",
        layout: str | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}")
        self.learning, self.sim = resolve_env_config(config, overrides, learning, sim)
        self.num_robots = self.learning.training.num_robots
        self.render_mode = render_mode
        self.observation_space = cast(Space, observation_space(self.learning))
        self.action_space = cast(Space, action_space(self.learning))
        self._run_seed = self.learning.seed
        self._robot_choice = self._checked_robot(robot)
        self._episode_set = check_episode_set(episode_set)
        self._layout = layout or self.sim.layout
        load_layout(self._layout)  # a clear error now rather than at the first reset
        self._turn = 0
        self._worlds: dict[tuple[EpisodeSet, str, int], NavigationWorld] = {}
        self._world: NavigationWorld | None = None
        self._robot = 0
        self._recorder: EpisodeRecorder | None = None

    # -- gymnasium API ------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[NDArray[np.float32], dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self._run_seed = seed
            self._close_worlds()
            self._turn = 0
        options = dict(options or {})
        if "episode_set" in options:
            self._episode_set = check_episode_set(options.pop("episode_set"))
        if "layout" in options:
            self._layout = str(options.pop("layout"))
            load_layout(self._layout)
        if "robot" in options:
            self._robot_choice = self._checked_robot(options.pop("robot"))
        episode = options.pop("episode", None)
        if options:  # PettingZoo's API test passes options of its own: say so, do not fail
            gym.logger.warn(f"reset ignores unknown options {sorted(options)}")
        if self._robot_choice is None:
            self._robot, self._turn = self._turn % self.num_robots, self._turn + 1
        else:
            self._robot = self._robot_choice
        key = (self._episode_set, self._layout, self._robot)
        if episode is not None:
            self._drop_world(key)
        world = self._worlds.get(key)
        if world is None:
            world = self._worlds[key] = NavigationWorld(self.learning, self._arena_config(*key))
        if episode is not None:
            if int(episode) < 0:
                raise ValueError(f"episode must be >= 0, got {episode}")
            world.start()
            for _ in range(int(episode)):  # placements only: each draws the next episode
                world.start([0])
        else:
            world.start(None if not world.started else [0])
        self._world = world
        latest = world.latest
        assert latest is not None
        if self.render_mode is not None:
            self._recorder = EpisodeRecorder.for_arena(world.arena)
            self._recorder.record(latest)
        info = {
            "robot": self._robot,
            "episode_set": self._episode_set,
            "layout": self._layout,
            "episode": int(latest.episode_ids[0]),
            "start": tuple(float(v) for v in latest.poses[0]),
            "goal": tuple(float(v) for v in latest.goals[0]),
        }
        return world.observation(0), info

    def step(
        self, action: NDArray[np.float32]
    ) -> tuple[NDArray[np.float32], SupportsFloat, bool, bool, dict[str, Any]]:
        world = self._world
        if world is None or world.episode_over(0):
            raise RuntimeError("the episode is over (or never began): call reset()")
        command = np.asarray(action, dtype=np.float64).reshape(1, -1)
        if command.shape != (1, 2) or not math.isfinite(command[0, 0] + command[0, 1]):
            raise ValueError(f"action must be 2 finite numbers [v, ω], got {action!r}")
        step = world.step(command)[0]
        assert step is not None
        if self._recorder is not None and world.latest is not None:
            self._recorder.record(world.latest)
        return (
            world.observation(0),
            step.reward.total,
            step.outcome.terminated,
            step.truncated,
            {**step_info(step), "robot": self._robot},
        )

    def render(self) -> NDArray[np.uint8] | None:  # type: ignore[override]
        return render_frame(self.render_mode, self._recorder)

    def close(self) -> None:
        self._close_worlds()
        super().close()

    # -- internals ----------------------------------------------------------------------------

    def _checked_robot(self, robot: object) -> int | None:
        if robot is None:
            return None
        if not isinstance(robot, (int, np.integer)) or not 0 <= int(robot) < self.num_robots:
            raise ValueError(f"robot must be None or in [0, {self.num_robots}), got {robot!r}")
        return int(robot)

    def _arena_config(self, episode_set: EpisodeSet, layout: str, robot: int) -> ArenaConfig:
        """One robot's world: robot ``robot`` of the swarm, its room and its episodes as the
        whole swarm's world (training) or the evaluation (held-out sets) gives them."""
        rooms = room_per_robot(load_layout(layout), self.num_robots)
        seed: int | tuple[int, ...]
        if episode_set == "train":
            seed, first = self._run_seed, robot
        elif rooms:  # evaluation mode `rooms`: the swarm's world, this robot's stream
            seed, first = held_out_seed(episode_set, layout), robot
        else:  # evaluation mode `solo`: a world of this robot alone, its own stream
            seed, first = held_out_seed(episode_set, layout, robot), 0
        base = dataclasses.replace(self.sim, layout=layout, num_robots=1).to_arena_config()
        return dataclasses.replace(base, seed=seed, first_robot_id=first)

    def _drop_world(self, key: tuple[EpisodeSet, str, int]) -> None:
        world = self._worlds.pop(key, None)
        if world is not None:
            world.close()

    def _close_worlds(self) -> None:
        for key in list(self._worlds):
            self._drop_world(key)
        self._world = None


gym.register(id=ENV_ID, entry_point=f"{__name__}:FlSwarmNavEnv")
