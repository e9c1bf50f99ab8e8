"""The simulated arena: N Turtlebot3 Burgers in YAML-described rooms, stepped all at once.

Design (fast and physically honest for a 10 Hz navigation policy):

- **Motion** is the Burger's unicycle kinematics (:mod:`fl_swarm_sim.kinematics`): commands are
  clamped to the hardware limits and tracked within acceleration limits, integrated exactly at
  the physics rate (default 50 Hz, 5 sub-steps per 10 Hz control step). There is no wheel
  slip, no mass and no friction: at ≤ 0.22 m/s on a flat floor a Burger's wheels follow their
  commands, and what the policy must learn is where the obstacles are.
- **Contacts** come from pybullet (DIRECT mode, its own ``physicsClientId``): walls and boxes are
  static box shapes, robots are cylinders of the footprint radius moved with
  ``resetBasePositionAndOrientation`` after every physics sub-step; ``performCollisionDetection``
  plus ``getContactPoints`` flag any contact at distance ≤ 0 (robot–obstacle or robot–robot).
  A sub-step that would bring a robot into contact is undone (the robot stops just short of
  the obstacle, < ``v_max / physics_rate`` away, and its velocity drops to 0) and its episode
  ends with ``collided``; it stays there, an obstacle to others, until reset.
- **Lidar** is :mod:`fl_swarm_sim.lidar`: one ``rayTestBatch`` for all robots in a second
  pybullet world that holds only the static solids, plus an exact ray–circle test for robots.
- **Arenas**: each :class:`~fl_swarm_sim.layouts.ArenaSpec` is placed in the world at
  ``x = k * arena_spacing``, far enough apart that no ray or robot crosses from one to another;
  robot ``i`` lives in arena ``i % len(arenas)``. Poses and goals are reported in the robot's
  own arena frame (origin at the inner lower-left corner), exactly what the real arena's
  overhead localiser reports.
- **Episodes** end per robot: ``collided``, ``reached_goal`` (within ``goal_radius`` of the
  goal) or ``timed_out`` (``max_episode_steps`` control steps). A finished robot ignores its
  commands and stands still until :meth:`Arena.reset_robots` gives it a new start and goal
  (unless ``freeze_done_robots=False``: then it keeps driving and the flags stay latched).

Randomness: each robot has its own generator derived from ``seed`` and its id, so its sequence
of starts and goals does not depend on when the other robots reset; lidar noise has its own.
Resets are applied in robot-id order, so the same seed and the same calls give the same run.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from types import TracebackType
from typing import Any

import numpy as np
import numpy.typing as npt
import pybullet

from fl_swarm_sim.episode_sets import check_run_seed
from fl_swarm_sim.kinematics import (
    BURGER_HEIGHT_M,
    BURGER_RADIUS_M,
    DiffDriveLimits,
    accelerate,
    clamp_commands,
    integrate_unicycle,
    wrap_angle,
)
from fl_swarm_sim.layouts import Layout, load_layout
from fl_swarm_sim.lidar import LDS_01, Lidar, LidarConfig, RayWorld
from fl_swarm_sim.sampling import PlacementError, sample_clear_point

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
IntArray = npt.NDArray[np.int64]

_CONTACT_SLACK_M = 0.01
"""Extra distance [m] below which a robot's contacts are queried (Bullet's distances are exact
to far less; this only has to be safe)."""
START_ATTEMPTS_FOR_A_REACH = 20
"""Starts tried for one episode before a goal reach is declared impossible in a room."""


@dataclass(frozen=True)
class ArenaConfig:
    """Everything that defines a simulated run; validated on construction."""

    num_robots: int = 4
    """Robots in the world; robot ``i`` lives in arena ``(first_robot_id + i) % len(arenas)``."""
    first_robot_id: int = 0
    """The swarm id of this world's robot 0: a world of some robots of a bigger swarm (one
    robot's room, as a gymnasium env runs it) gives robot ``i`` the arena and the episodes that
    swarm robot ``first_robot_id + i`` has in the whole swarm's world (same ``seed``)."""
    layout: str | Layout = "train_4x4"
    """A packaged layout name, a YAML path, or a parsed :class:`Layout`."""
    seed: int | tuple[int, ...] = 0
    """Seeds start/goal sampling and lidar noise: a run's seed (the ``train`` episodes), or a
    held-out set's words (:func:`fl_swarm_sim.episode_sets.held_out_seed`)."""
    control_rate_hz: float = 10.0
    """Rate of :meth:`Arena.step` in simulated time (the LDS-01 spins at 5–10 Hz)."""
    physics_rate_hz: float = 50.0
    """Kinematic integration and contact checks; a whole multiple of ``control_rate_hz``."""
    lidar: LidarConfig = LDS_01
    """Beam count, range limits, noise, mounting."""
    limits: DiffDriveLimits = field(default_factory=DiffDriveLimits)
    """Velocity and acceleration limits of every base."""
    robot_radius: float = BURGER_RADIUS_M
    """Footprint radius [m] used for contacts, clearances and how other robots are seen."""
    goal_radius: float = 0.2
    """A robot whose centre comes within this distance [m] of its goal has reached it."""
    spawn_margin: float = 0.1
    """Starts and goals keep ``robot_radius + spawn_margin`` [m] from every solid."""
    min_start_goal_distance: float = 1.0
    """Smallest straight-line distance [m] between a start and its goal."""
    max_episode_steps: int = 1024
    """Control steps after which an episode ends with ``timed_out``; 0 disables the limit."""
    arena_spacing: float = 50.0
    """Distance [m] between the arenas' origins in the shared world."""
    freeze_done_robots: bool = True
    """A robot whose episode is over ignores commands until reset (the in-process runner's
    contract). False: it keeps driving (contacts still block it) and the flags stay latched
    until reset, which suits a node whose agent decides when to reset."""

    def __post_init__(self) -> None:
        if self.num_robots < 1:
            raise ValueError(f"num_robots must be >= 1, got {self.num_robots}")
        if self.first_robot_id < 0:
            raise ValueError(f"first_robot_id must be >= 0, got {self.first_robot_id}")
        if isinstance(self.seed, int):
            check_run_seed(self.seed)
        for name in ("control_rate_hz", "physics_rate_hz", "robot_radius", "goal_radius"):
            value = getattr(self, name)
            if not (value > 0.0 and math.isfinite(value)):
                raise ValueError(f"{name} must be a finite number > 0, got {value}")
        ratio = self.physics_rate_hz / self.control_rate_hz
        if ratio < 1.0 - 1e-9 or abs(ratio - round(ratio)) > 1e-9:
            raise ValueError(
                f"physics_rate_hz ({self.physics_rate_hz}) must be a whole multiple of "
                f"control_rate_hz ({self.control_rate_hz})"
            )
        if self.spawn_margin < 0.0 or self.min_start_goal_distance < 0.0:
            raise ValueError("spawn_margin and min_start_goal_distance must be >= 0")
        if self.max_episode_steps < 0:
            raise ValueError(f"max_episode_steps must be >= 0, got {self.max_episode_steps}")

    @property
    def substeps(self) -> int:
        """Physics sub-steps per control step."""
        return round(self.physics_rate_hz / self.control_rate_hz)

    @property
    def control_period(self) -> float:
        """Simulated seconds per control step."""
        return 1.0 / self.control_rate_hz


@dataclass(frozen=True)
class Observation:
    """The state of all N robots after a reset or a step. Arrays are copies the caller owns."""

    ranges: npt.NDArray[np.float32]
    """(N, B) float32 lidar ranges [m] from each sensor origin, REP 117 (``±inf``)."""
    poses: FloatArray
    """(N, 3) float64 ``[x m, y m, yaw rad]`` in each robot's arena frame, yaw in [-π, π)."""
    velocities: FloatArray
    """(N, 2) float64 executed ``[v m/s, ω rad/s]`` at the end of the step."""
    goals: FloatArray
    """(N, 2) float64 goal positions [m] in each robot's arena frame."""
    collided: BoolArray
    """(N,) this episode ended in contact with a wall, box or robot."""
    reached_goal: BoolArray
    """(N,) this episode ended within ``goal_radius`` of the goal."""
    timed_out: BoolArray
    """(N,) this episode ran ``max_episode_steps`` steps without either."""
    episode_steps: IntArray
    """(N,) control steps since each robot's episode began."""
    episode_ids: IntArray
    """(N,) how many episodes each robot has started since :meth:`Arena.reset` (0-based)."""
    step_index: int
    """World steps since :meth:`Arena.reset`."""
    time: float
    """Simulated time [s] since :meth:`Arena.reset`."""

    @property
    def done(self) -> BoolArray:
        """(N,) the robot's episode is over (collided, reached its goal or timed out)."""
        return np.asarray(self.collided | self.reached_goal | self.timed_out)


class Arena:
    """N robots in one pybullet contact world and one lidar ray world; see the module docstring.

    Typical runner loop::

        with Arena(ArenaConfig(num_robots=4)) as arena:
            obs = arena.reset()
            for _ in range(steps):
                obs = arena.step(policy(obs))         # (N, 2) [v m/s, ω rad/s]
                if obs.done.any():
                    obs = arena.reset_robots(np.flatnonzero(obs.done))
    """

    def __init__(self, config: ArenaConfig | None = None) -> None:
        self.config = cfg = config or ArenaConfig()
        self.layout = cfg.layout if isinstance(cfg.layout, Layout) else load_layout(cfg.layout)
        n = cfg.num_robots
        self.arena_index = np.array(
            [self.layout.arena_of_robot(cfg.first_robot_id + i) for i in range(n)]
        )
        self._arena_origin = np.array(
            [[k * cfg.arena_spacing, 0.0] for k in range(len(self.layout.arenas))]
        )
        self._robot_origin = self._arena_origin[self.arena_index]
        same_arena = self.arena_index[:, None] == self.arena_index[None, :]
        self._visible = same_arena & ~np.eye(n, dtype=bool)
        self._ray_world = RayWorld(
            [
                (spec.solids, spec.obstacle_height, (float(o[0]), float(o[1])))
                for spec, o in zip(self.layout.arenas, self._arena_origin, strict=True)
            ]
        )
        self.lidar = Lidar(cfg.lidar, self._ray_world)
        self._build_solid_table()
        self._client = pybullet.connect(pybullet.DIRECT)
        self._build_contact_world()
        self._poses = np.full((n, 3), np.nan)  # arena frame; NaN = not placed yet
        self._velocity = np.zeros((n, 2))
        self._goals = np.zeros((n, 2))
        self._collided = np.zeros(n, dtype=bool)
        self._reached = np.zeros(n, dtype=bool)
        self._timed_out = np.zeros(n, dtype=bool)
        self._episode_steps = np.zeros(n, dtype=np.int64)
        self._episode_ids = np.full(n, -1, dtype=np.int64)
        self._step_index = 0
        self._seed_generators(cfg.seed)

    # ---------------------------------------------------------------- construction
    def _build_contact_world(self) -> None:
        cid = self._client
        for spec, origin in zip(self.layout.arenas, self._arena_origin, strict=True):
            height = spec.obstacle_height
            for box in spec.solids:
                shape = pybullet.createCollisionShape(
                    pybullet.GEOM_BOX,
                    halfExtents=[box.size[0] / 2.0, box.size[1] / 2.0, height / 2.0],
                    physicsClientId=cid,
                )
                pybullet.createMultiBody(
                    0.0,
                    shape,
                    -1,
                    [box.center[0] + origin[0], box.center[1] + origin[1], height / 2.0],
                    pybullet.getQuaternionFromEuler([0.0, 0.0, box.yaw]),
                    physicsClientId=cid,
                )
        shape = pybullet.createCollisionShape(
            pybullet.GEOM_CYLINDER,
            radius=self.config.robot_radius,
            height=BURGER_HEIGHT_M,
            physicsClientId=cid,
        )
        # Mass > 0 so Bullet generates robot–static contacts; the world is never stepped.
        self._robot_bodies = [
            pybullet.createMultiBody(
                1.0, shape, -1, [0.0, 0.0, -10.0 - 10.0 * i], physicsClientId=cid
            )
            for i in range(self.config.num_robots)
        ]
        self._robot_body_index = {body: i for i, body in enumerate(self._robot_bodies)}

    def _build_solid_table(self) -> None:
        """Per robot, the solids of its arena as (N, S) arrays for :meth:`_may_touch` (padded
        with boxes far away where an arena has fewer solids than the fullest one)."""
        per_arena = [spec.solids for spec in self.layout.arenas]
        width = max(len(solids) for solids in per_arena)
        n = self.num_robots
        self._solid_center = np.full((n, width, 2), 1e9)
        self._solid_half = np.zeros((n, width, 2))
        self._solid_cos = np.ones((n, width))
        self._solid_sin = np.zeros((n, width))
        for i, k in enumerate(self.arena_index):
            for j, box in enumerate(per_arena[k]):
                self._solid_center[i, j] = box.center
                self._solid_half[i, j] = (box.size[0] / 2.0, box.size[1] / 2.0)
                self._solid_cos[i, j], self._solid_sin[i, j] = math.cos(box.yaw), math.sin(box.yaw)

    def _seed_generators(self, seed: int | tuple[int, ...]) -> None:
        # Swarm robot k draws from child k of the seed's SeedSequence, whichever world holds it.
        first, n = self.config.first_robot_id, self.config.num_robots
        self._robot_rngs = [
            np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(first + i,)))
            for i in range(n)
        ]
        # The noise stream: child n of a whole world (as it always was), else a key no robot has.
        noise_key = (n,) if first == 0 else (first, n)
        self._noise_rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=noise_key))

    # ---------------------------------------------------------------- public API
    @property
    def num_robots(self) -> int:
        return self.config.num_robots

    @property
    def num_beams(self) -> int:
        return self.config.lidar.num_beams

    @property
    def poses(self) -> FloatArray:
        """(N, 3) current ``[x m, y m, yaw rad]`` in each robot's arena frame (a copy)."""
        return self._poses.copy()

    @property
    def goals(self) -> FloatArray:
        """(N, 2) current goals [m] in each robot's arena frame (a copy)."""
        return self._goals.copy()

    def reset(
        self, seed: int | None = None, *, goal_reach: Mapping[int, float] | None = None
    ) -> Observation:
        """Start a new episode for every robot (in id order); reseed first if ``seed`` is given.

        ``goal_reach``: robot id → the farthest its goal may be from its start [m] (a
        curriculum's; robots not in it, and by default all, get goals anywhere in their room)."""
        if seed is not None:
            self._seed_generators(seed)
        self._episode_ids[:] = -1
        self._step_index = 0
        self._poses[:] = np.nan  # nobody placed yet: no robot blocks another's start
        self._place(range(self.num_robots), goal_reach or {})
        return self.observe()

    def reset_robots(
        self,
        robot_ids: Iterable[int] | BoolArray,
        *,
        goal_reach: Mapping[int, float] | None = None,
    ) -> Observation:
        """Start a new episode for the given robots (ids or an (N,) mask), in id order;
        ``goal_reach`` as in :meth:`reset`."""
        ids = np.asarray(list(robot_ids) if not isinstance(robot_ids, np.ndarray) else robot_ids)
        if ids.dtype == np.bool_:
            ids = np.flatnonzero(ids)
        ids = np.unique(ids.astype(np.int64))
        if len(ids) and (ids.min() < 0 or ids.max() >= self.num_robots):
            raise IndexError(f"robot ids must be in [0, {self.num_robots}), got {ids.tolist()}")
        if len(ids):
            self._poses[ids] = np.nan
            self._place((int(i) for i in ids), goal_reach or {})
        return self.observe()

    def set_episode(
        self, robot_id: int, start: tuple[float, float, float], goal: tuple[float, float]
    ) -> None:
        """Start a new episode for one robot from a given ``start`` ``(x m, y m, yaw rad)`` to
        ``goal`` ``(x m, y m)``, both in its arena frame, without sampling or clearance checks
        (fixed evaluation routes, tests). A start touching something is flagged ``collided``.
        Call :meth:`observe` for the resulting scan."""
        if not 0 <= robot_id < self.num_robots:
            raise IndexError(f"robot id must be in [0, {self.num_robots}), got {robot_id}")
        self._poses[robot_id] = (start[0], start[1], float(wrap_angle(np.array(start[2]))))
        self._goals[robot_id] = goal
        self._velocity[robot_id] = 0.0
        self._reached[robot_id] = self._timed_out[robot_id] = False
        self._episode_steps[robot_id] = 0
        self._episode_ids[robot_id] += 1
        placed = ~np.isnan(self._poses[:, 0])
        self._collided[robot_id] = self._contacts(placed)[robot_id]

    def step(self, commands: npt.ArrayLike) -> Observation:
        """Advance one control step with (N, 2) ``[v m/s, ω rad/s]`` commands for all robots.

        Commands of robots whose episode is over are ignored (unless ``freeze_done_robots`` is
        False). Returns the new observation.
        """
        cmd = np.asarray(commands, dtype=np.float64)
        if cmd.shape != (self.num_robots, 2):
            raise ValueError(f"commands must have shape ({self.num_robots}, 2), got {cmd.shape}")
        self._require_placed()
        cfg = self.config
        target = clamp_commands(cmd, cfg.limits)
        dt = 1.0 / cfg.physics_rate_hz
        goal_r2 = cfg.goal_radius**2
        # No robot travels more than `reach` in this step, so one far from every solid, robot
        # and its goal cannot touch anything or arrive: skip its per-sub-step contact queries
        # (most of the physics time) and goal tests. This only saves work; results are the same.
        reach = cfg.limits.max_linear * cfg.control_period
        check = self._may_touch(reach)
        gap = self._poses[:, :2] - self._goals
        may_arrive = bool((gap[:, 0] ** 2 + gap[:, 1] ** 2 <= (cfg.goal_radius + reach) ** 2).any())
        moved = np.zeros(self.num_robots, dtype=bool)
        moving = ~self._frozen()  # changes only when a robot collides or arrives
        for _ in range(cfg.substeps):
            if not moving.any():
                break
            moved |= moving
            checked = moving & check
            previous = self._poses.copy() if checked.any() else self._poses
            if moving.all():
                self._velocity = accelerate(self._velocity, target, cfg.limits, dt)
                self._poses = integrate_unicycle(self._poses, self._velocity, dt)
            else:
                self._velocity[~moving] = 0.0
                self._velocity[moving] = accelerate(
                    self._velocity[moving], target[moving], cfg.limits, dt
                )
                self._poses[moving] = integrate_unicycle(
                    self._poses[moving], self._velocity[moving], dt
                )
            hit = self._contacts(checked) if checked.any() else checked
            if hit.any():
                # Blocked: the robot stays where it was before the sub-step that touched.
                self._poses[hit] = previous[hit]
                self._velocity[hit] = 0.0
                self._sync_bodies(hit)
                self._collided |= hit
                moving = ~self._frozen()
            if may_arrive:
                gap = self._poses[:, :2] - self._goals
                near_goal = (gap[:, 0] ** 2 + gap[:, 1] ** 2) <= goal_r2
                self._reached |= moving & ~hit & near_goal
                moving = ~self._frozen()
        self._sync_bodies(moved & ~check)  # the contact world follows the unchecked robots too
        counting = ~(self._collided | self._reached | self._timed_out)
        if cfg.freeze_done_robots:
            self._velocity[~counting] = 0.0
        else:
            counting[:] = True
        self._episode_steps[counting] += 1
        if cfg.max_episode_steps:
            over = self._episode_steps >= cfg.max_episode_steps
            self._timed_out |= over & ~(self._collided | self._reached)
        self._step_index += 1
        return self.observe()

    def observe(self) -> Observation:
        """The current state with a fresh lidar scan (what :meth:`step` returns)."""
        self._require_placed()
        world = self._world_poses()
        distances = self.lidar.true_distances(world, self.config.robot_radius, self._visible)
        return Observation(
            ranges=self.lidar.to_ranges(distances, self._noise_rng),
            poses=self._poses.copy(),
            velocities=self._velocity.copy(),
            goals=self._goals.copy(),
            collided=self._collided.copy(),
            reached_goal=self._reached.copy(),
            timed_out=self._timed_out.copy(),
            episode_steps=self._episode_steps.copy(),
            episode_ids=self._episode_ids.copy(),
            step_index=self._step_index,
            time=self._step_index * self.config.control_period,
        )

    def state_dict(self) -> dict[str, Any]:
        """Everything that decides what the world does next, as JSON-able values: poses,
        velocities, goals, episode flags and counters, and every random generator's state.

        :meth:`load_state_dict` on an arena built with the same config continues exactly where
        this one is (the next :meth:`step` and reset give the same results)."""
        return {
            "num_robots": self.num_robots,
            "poses": self._poses.tolist(),
            "velocity": self._velocity.tolist(),
            "goals": self._goals.tolist(),
            "collided": self._collided.tolist(),
            "reached": self._reached.tolist(),
            "timed_out": self._timed_out.tolist(),
            "episode_steps": self._episode_steps.tolist(),
            "episode_ids": self._episode_ids.tolist(),
            "step_index": self._step_index,
            "robot_rngs": [rng.bit_generator.state for rng in self._robot_rngs],
            "noise_rng": self._noise_rng.bit_generator.state,
        }

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned (see there)."""
        if state["num_robots"] != self.num_robots:
            raise ValueError(
                f"the state is of {state['num_robots']} robots, this arena has {self.num_robots}"
            )
        self._poses = np.array(state["poses"], dtype=np.float64).reshape(self.num_robots, 3)
        self._velocity = np.array(state["velocity"], dtype=np.float64).reshape(self.num_robots, 2)
        self._goals = np.array(state["goals"], dtype=np.float64).reshape(self.num_robots, 2)
        self._collided = np.array(state["collided"], dtype=bool)
        self._reached = np.array(state["reached"], dtype=bool)
        self._timed_out = np.array(state["timed_out"], dtype=bool)
        self._episode_steps = np.array(state["episode_steps"], dtype=np.int64)
        self._episode_ids = np.array(state["episode_ids"], dtype=np.int64)
        self._step_index = int(state["step_index"])
        for rng, saved in zip(self._robot_rngs, state["robot_rngs"], strict=True):
            rng.bit_generator.state = saved
        self._noise_rng.bit_generator.state = state["noise_rng"]
        self._sync_bodies(~np.isnan(self._poses[:, 0]))

    def close(self) -> None:
        """Disconnect both pybullet worlds (idempotent)."""
        if self._client >= 0 and pybullet.isConnected(physicsClientId=self._client):
            pybullet.disconnect(physicsClientId=self._client)
        self._client = -1
        self._ray_world.close()

    def __enter__(self) -> Arena:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ---------------------------------------------------------------- internals
    def _require_placed(self) -> None:
        if np.isnan(self._poses).any():
            unplaced = np.flatnonzero(np.isnan(self._poses[:, 0])).tolist()
            raise RuntimeError(f"robots {unplaced} have no pose yet: call reset() first")

    def _world_poses(self) -> FloatArray:
        world = self._poses.copy()
        world[:, :2] += self._robot_origin
        return world

    def _frozen(self) -> BoolArray:
        """(N,) robots that ignore commands: finished episodes when ``freeze_done_robots``."""
        if not self.config.freeze_done_robots:
            return np.zeros(self.num_robots, dtype=bool)
        return np.asarray(self._collided | self._reached | self._timed_out)

    def _sync_bodies(self, robots: BoolArray) -> None:
        """Move the contact-world cylinders of ``robots`` to their current poses."""
        cid = self._client
        z = BURGER_HEIGHT_M / 2.0
        for i in np.flatnonzero(robots):
            x = self._poses[i, 0] + self._robot_origin[i, 0]
            y = self._poses[i, 1] + self._robot_origin[i, 1]
            half = 0.5 * self._poses[i, 2]
            pybullet.resetBasePositionAndOrientation(
                self._robot_bodies[i],
                [x, y, z],
                [0.0, 0.0, math.sin(half), math.cos(half)],
                physicsClientId=cid,
            )

    def _may_touch(self, reach: float) -> BoolArray:
        """(N,) robots that could touch a solid or another robot within ``reach`` [m] of
        travel each (exact footprint distances, with :data:`_CONTACT_SLACK_M` to spare)."""
        cfg = self.config
        rel = self._poses[:, None, :2] - self._solid_center  # (N, S, 2) in each solid's arena
        along = np.abs(rel[..., 0] * self._solid_cos + rel[..., 1] * self._solid_sin)
        across = np.abs(rel[..., 1] * self._solid_cos - rel[..., 0] * self._solid_sin)
        outside_x = np.maximum(along - self._solid_half[..., 0], 0.0)
        outside_y = np.maximum(across - self._solid_half[..., 1], 0.0)
        to_solid = np.sqrt((outside_x**2 + outside_y**2).min(axis=1)) - cfg.robot_radius
        near = to_solid <= reach + _CONTACT_SLACK_M
        if self._visible.any():
            d = self._poses[:, None, :2] - self._poses[None, :, :2]
            to_robot = np.sqrt(d[..., 0] ** 2 + d[..., 1] ** 2) - 2.0 * cfg.robot_radius
            near |= ((to_robot <= 2.0 * reach + _CONTACT_SLACK_M) & self._visible).any(axis=1)
        return np.asarray(near)

    def _contacts(self, moved: BoolArray) -> BoolArray:
        """(N,) robots touching anything (distance ≤ 0), after syncing the ``moved`` ones.

        A robot that did not move is flagged only if a moving robot touched it."""
        cid = self._client
        self._sync_bodies(moved)
        pybullet.performCollisionDetection(physicsClientId=cid)
        touching = np.zeros(self.num_robots, dtype=bool)
        for i in np.flatnonzero(moved):
            for contact in pybullet.getContactPoints(
                bodyA=self._robot_bodies[i], physicsClientId=cid
            ):
                if contact[8] <= 0.0:
                    touching[i] = True
                    other = self._robot_body_index.get(contact[2])
                    if other is not None and moved[other]:
                        touching[other] = True
                    break
        return touching

    def _place(self, robot_ids: Iterable[int], goal_reach: Mapping[int, float]) -> None:
        """New start, yaw and goal for each robot in ``robot_ids`` (ascending), then sync bodies."""
        cfg = self.config
        clearance = cfg.robot_radius + cfg.spawn_margin
        for i in robot_ids:
            k = self.arena_index[i]
            spec = self.layout.arenas[k]
            rng = self._robot_rngs[i]
            others = [
                (float(p[0]), float(p[1]))
                for j, p in enumerate(self._poses)
                if j != i and self.arena_index[j] == k and not np.isnan(p[0])
            ]
            reach = goal_reach.get(i, math.inf)
            # A short reach can leave no clear goal around a start in a cramped corner: then
            # draw another start (never needed, so never drawn, without a reach).
            for attempt in range(1 if math.isinf(reach) else START_ATTEMPTS_FOR_A_REACH):
                start = sample_clear_point(
                    spec,
                    rng,
                    clearance,
                    avoid=others,
                    avoid_distance=2 * cfg.robot_radius + cfg.spawn_margin,
                )
                try:
                    goal = sample_clear_point(
                        spec,
                        rng,
                        clearance,
                        far_from=start,
                        min_distance=cfg.min_start_goal_distance,
                        max_distance=reach,
                    )
                    break
                except PlacementError:
                    if attempt == START_ATTEMPTS_FOR_A_REACH - 1 or math.isinf(reach):
                        raise
            yaw = float(wrap_angle(np.array(rng.uniform(-math.pi, math.pi))))
            self._poses[i] = (start[0], start[1], yaw)
            self._goals[i] = goal
            self._velocity[i] = 0.0
            self._collided[i] = self._reached[i] = self._timed_out[i] = False
            self._episode_steps[i] = 0
            self._episode_ids[i] += 1
        placed = ~np.isnan(self._poses[:, 0])
        self._contacts(placed)
