"""The one typed configuration tree of fl-swarm's learning core, with a docstring per field.

The defaults are the paper's parameter table (M, T, N, γ, τ, R_g, R_c, a, λ) and, where the paper
is silent, the authors' public implementation (Adam 1e-3, batch 512, train and hard target copy
every 5 steps, 0.1 s control step). ``config/default.yaml`` beside this module is generated from
these dataclasses (``python -m fl_swarm_agent.config --write-default``) and a test keeps the two
equal, so every value has one source.

Overrides come from YAML (:func:`load_yaml`, :func:`from_dict`) or from flat dotted keys
(:func:`apply_overrides` with ``["ddpg.batch_size=256"]``), which is how ROS node parameters and
command-line overrides map onto the tree. Unknown keys and wrong types raise :class:`ConfigError`
naming the offending key.
"""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import math
import types
import typing
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, TypeVar

import yaml

DEFAULT_YAML_PATH = Path(__file__).with_name("config") / "default.yaml"

ExplorationKind = Literal["random_action", "gaussian", "ornstein_uhlenbeck", "none"]
TargetUpdateKind = Literal["hard", "polyak"]
HeadKind = Literal["sigmoid", "tanh"]
ActorGradientKind = Literal["chain", "inverting"]
StrategyName = Literal["iddpg", "snddpg", "seddpg", "flddpg"]
TargetMergePolicy = Literal["soft_update", "copy_online", "keep"]
EncodingName = Literal["float32", "float16", "int8"]
BudgetScope = Literal["per_robot", "total"]
PrecisionName = Literal["auto", "float32", "bfloat16"]
AlgorithmName = Literal["ddpg", "td3"]
RewardKind = Literal["paper", "fl4sr_code"]


class ConfigError(ValueError):
    """A configuration value or key is invalid; the message names the dotted key."""


@dataclass
class NetworkConfig:
    """Sizes and action bounds of the actor and critic (defaults: the paper's navigation task)."""

    obs_dim: int = 26
    """Observation size: 24 laser sectors + goal distance + goal angle."""
    action_dim: int = 2
    """Action size: [v, ω] for navigation."""
    hidden_sizes: tuple[int, int] = (512, 512)
    """Widths of the two hidden layers of actor and critic (the paper: 512, 512)."""
    action_low: tuple[float, ...] = (0.0, -math.pi / 2)
    """Lower action bound per dimension: v > 0 m/s, ω > -π/2 rad/s."""
    action_high: tuple[float, ...] = (0.25, math.pi / 2)
    """Upper action bound per dimension: v < 0.25 m/s, ω < π/2 rad/s."""
    head: tuple[HeadKind, ...] = ("sigmoid", "tanh")
    """Squashing per action dimension before scaling to the bounds: sigmoid for v, tanh for ω."""


@dataclass
class DDPGConfig:
    """Learner hyper-parameters; the paper gives γ, the authors' code the rest."""

    algorithm: AlgorithmName = "ddpg"
    """'ddpg' (paper) or 'td3': twin critics, min target, smoothed target action, delayed actor."""
    gamma: float = 0.99
    """Discount factor γ (paper table)."""
    actor_lr: float = 1e-3
    """Adam learning rate of the actor (authors' code)."""
    critic_lr: float = 1e-3
    """Adam learning rate of the critic (authors' code)."""
    batch_size: int = 512
    """Transitions per gradient step, l in the paper's algorithm (authors' code: 512)."""
    train_every: int = 5
    """t_train: one training step every this many environment steps (authors' code: 5)."""
    gradient_steps: int = 1
    """Gradient steps per training step."""
    target_update: TargetUpdateKind = "hard"
    """'hard': copy online to target every t_target steps (paper); 'polyak': soft update."""
    target_update_every: int = 5
    """t_target: target update every this many environment steps (authors' code: 5)."""
    polyak_tau: float = 0.005
    """Weight of the online network in a Polyak target update (only with target_update=polyak)."""
    learning_starts: int = 512
    """No training before the replay buffer holds this many transitions."""
    actor_preactivation_penalty: float = 0.0
    """c in the actor loss -Q + c·mean(pre²) (paper: 0): keeps the sigmoid/tanh heads live."""
    actor_gradient: ActorGradientKind = "chain"
    """'chain': dQ/da through the heads (paper); 'inverting': head slope → room to the bound."""
    target_noise: float = 0.2
    """TD3 target smoothing: std of the noise on π'(s') as a fraction of half the action range."""
    target_noise_clip: float = 0.5
    """TD3: that noise is clipped to ± this fraction of half the action range."""
    policy_delay: int = 2
    """TD3: one actor step (and Polyak target step) every this many critic steps."""
    precision: PrecisionName = "auto"
    """Training matmuls: 'auto' = bfloat16 on CPUs with bf16 units, else float32 (emulated=slow)."""


@dataclass
class ReplayConfig:
    """Local replay memory of one robot."""

    capacity: int = 20_000
    """Transitions kept per robot (authors: 10k-30k): 20k = the last ~20 episodes of T=1024."""


@dataclass
class ExplorationConfig:
    """How actions are perturbed while training."""

    kind: ExplorationKind = "random_action"
    """'random_action' (authors' scheme), 'gaussian', 'ornstein_uhlenbeck' or 'none'."""
    random_action_start: float = 0.9
    """Initial probability of a uniformly random action (authors' scheme)."""
    random_action_decay: float = 0.99997
    """Multiplier of the random-action probability after every explored step."""
    random_action_min: float = 0.0
    """Floor of the random-action probability."""
    sigma: float = 0.1
    """Noise scale as a fraction of half the action range (gaussian and OU)."""
    sigma_decay: float = 1.0
    """Multiplier of sigma after every explored step (1.0 = constant)."""
    sigma_min: float = 0.0
    """Floor of sigma."""
    ou_theta: float = 0.15
    """Mean-reversion rate θ of the Ornstein-Uhlenbeck process."""
    ou_dt: float = 0.01
    """Time step dt of the Ornstein-Uhlenbeck process."""


@dataclass
class ObservationConfig:
    """Laser and goal features (the paper: 24 sectors clipped at 0.8 m, normalised, inverted)."""

    num_sectors: int = 24
    """Laser sectors; each reads the minimum valid range of its beams."""
    clip_range: float = 0.8
    """Ranges are clipped at this distance [m] before normalising (sensor reaches 3.5 m)."""
    sector_angle_min: float = -math.pi
    """Start angle of the first sector [rad] in the scan frame."""
    sector_angle_max: float = math.pi
    """End angle of the last sector [rad] in the scan frame."""
    history: int = 1
    """Sector scans in the observation, newest first (paper: 1; k > 1 stacks the last k)."""
    previous_action: bool = False
    """Append the previous step's command [v, ω] (zeros at an episode's start; paper: no)."""

    def policy_size(self, action_dim: int) -> int:
        """Length of the policy's observation: history × sectors, goal distance and angle, and
        the previous command if it is appended (the paper's: 24 + 2 = 26)."""
        return self.history * self.num_sectors + 2 + (action_dim if self.previous_action else 0)


@dataclass
class RewardConfig:
    """The paper's reward r = r_g + r_p + r_c + r_a with its table values."""

    kind: RewardKind = "paper"
    """'paper': the terms below; 'fl4sr_code': the authors' code's 40·Δd, +100 goal, -10 crash."""
    goal_reward: float = 100.0
    """R_g, given when the goal is reached."""
    collision_penalty: float = -100.0
    """R_c, given on collision."""
    progress_factor: float = 4.0
    """a: r_p = a·d with d the reduction of goal distance over the step [m]."""
    approach_lambda: float = math.log(2.0)
    """λ: r_a = -exp(λ·max(s_laser)) when any inverted laser reading is > 0."""
    approach_scale: float = 1.0
    """Multiplier of r_a (paper: 1; docs/experiments.md, "Beyond the paper": why less helps)."""
    approach_range: float = 0.0
    """r_a's reach [m], at most observation.clip_range (0: clip_range, as in the paper)."""
    step_cost: float = 0.0
    """Subtracted from every step's reward, either kind (paper: 0): time spent is not free."""
    goal_radius: float = 0.2
    """Goal reached when the goal distance is below this [m] (paper silent; ROBOTIS value)."""
    collision_distance: float = 0.15
    """Collision below this nearest range [m]; > 0.137, what a blocked Burger's lidar reads."""


@dataclass
class TrainingConfig:
    """Episode structure of one training instance (paper table)."""

    episodes: int = 120
    """M: episodes per training instance."""
    steps_per_episode: int = 1024
    """T: control steps per episode (time limit; reaching it is truncation, not terminal)."""
    num_robots: int = 4
    """N: robots in the swarm."""
    control_period: float = 0.1
    """Seconds between two control steps (authors' code: 10 Hz)."""
    torch_threads: int = 1
    """torch.set_num_threads for the learner process."""
    curriculum: bool = False
    """Goal-distance curriculum: near goals first, farther as the robot succeeds (paper: no)."""
    curriculum_start_m: float = 1.5
    """Curriculum: the farthest a goal may first be from its start [m] (the room's minimum 1 m)."""
    curriculum_step_m: float = 0.5
    """Curriculum: how much farther goals may be each time the robot is promoted [m]."""
    curriculum_window: int = 10
    """Curriculum: the robot's last this many training episodes decide its promotion."""
    curriculum_success: float = 0.6
    """Curriculum: success rate over the window that promotes (and restarts the window)."""


@dataclass
class FederatedConfig:
    """Which training strategy runs and how robots and server communicate."""

    strategy: StrategyName = "flddpg"
    """'iddpg', 'snddpg', 'seddpg' or 'flddpg'."""
    soft_update_tau: float = 0.5
    """τ of the soft weight update θ_i ← τθ_i + (1-τ)θ_avg (paper: 0.5; 0 = hard FedAvg)."""
    sync_period: int = 0
    """Episodes between syncs (T_wa for FLDDPG); 0 = the smallest period the budget affords."""
    weighted_by_samples: bool = False
    """Weight each robot's model by its local sample count (paper: plain mean)."""
    target_merge: TargetMergePolicy = "soft_update"
    """Targets after a merge: the same soft update, a copy of the merged online net, or keep."""
    min_participants: int = 1
    """Partial participation: after round_timeout_s a round closes once this many uploaded."""
    round_timeout_s: float = 30.0
    """Wall-clock seconds a round waits for every robot after its first upload [s]."""
    resend_period_s: float = 1.0
    """DDS transport: a robot resends an upload unconfirmed this long (redelivery) [s]."""
    budget_bytes: int = 132_000_000
    """Communication budget in bytes (paper: 132 MB, 1 MB = 10^6 B); 0 = unlimited."""
    budget_scope: BudgetScope = "per_robot"
    """'per_robot': each robot's link has the budget (the paper's sizes are per robot)."""
    encoding: EncodingName = "float32"
    """Tensor encoding of federated messages on the wire."""
    experience_per_sync: int = 0
    """SE/SN: transitions uploaded per sync; 0 = all gathered since the last sync."""
    shared_memory_capacity: int = 80_000
    """SE/SN: transitions kept by the server's shared memory (N x the local capacity)."""


@dataclass
class AgentConfig:
    """Root of the configuration tree."""

    seed: int = 0
    """Base seed; robot i uses seed + i."""
    network: NetworkConfig = field(default_factory=NetworkConfig)
    """Actor and critic sizes and action bounds."""
    ddpg: DDPGConfig = field(default_factory=DDPGConfig)
    """Learner hyper-parameters."""
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    """Local replay memory."""
    exploration: ExplorationConfig = field(default_factory=ExplorationConfig)
    """Exploration while training."""
    observation: ObservationConfig = field(default_factory=ObservationConfig)
    """Observation features."""
    reward: RewardConfig = field(default_factory=RewardConfig)
    """Reward terms."""
    training: TrainingConfig = field(default_factory=TrainingConfig)
    """Episode structure."""
    federated: FederatedConfig = field(default_factory=FederatedConfig)
    """Training strategy and communication."""

    def __post_init__(self) -> None:
        validate(self)


T = TypeVar("T")


def validate(config: AgentConfig) -> None:
    """Check cross-field constraints; raise :class:`ConfigError` naming the key."""
    net = config.network
    n = net.action_dim
    for name, bounds in (("action_low", net.action_low), ("action_high", net.action_high)):
        if len(bounds) != n:
            raise ConfigError(f"network.{name} has {len(bounds)} entries, action_dim is {n}")
    if len(net.head) != n:
        raise ConfigError(f"network.head has {len(net.head)} entries, action_dim is {n}")
    for i, (low, high) in enumerate(zip(net.action_low, net.action_high, strict=True)):
        if not low < high:
            raise ConfigError(f"network.action_low[{i}]={low} must be < action_high[{i}]={high}")
    positive: dict[str, int] = {
        "network.obs_dim": net.obs_dim,
        "network.action_dim": n,
        "ddpg.batch_size": config.ddpg.batch_size,
        "ddpg.train_every": config.ddpg.train_every,
        "ddpg.gradient_steps": config.ddpg.gradient_steps,
        "ddpg.target_update_every": config.ddpg.target_update_every,
        "ddpg.policy_delay": config.ddpg.policy_delay,
        "replay.capacity": config.replay.capacity,
        "observation.num_sectors": config.observation.num_sectors,
        "observation.history": config.observation.history,
        "training.episodes": config.training.episodes,
        "training.steps_per_episode": config.training.steps_per_episode,
        "training.num_robots": config.training.num_robots,
        "training.torch_threads": config.training.torch_threads,
        "training.curriculum_window": config.training.curriculum_window,
        "federated.min_participants": config.federated.min_participants,
        "federated.shared_memory_capacity": config.federated.shared_memory_capacity,
    }
    for key, value in positive.items():
        if value <= 0:
            raise ConfigError(f"{key} must be > 0, got {value}")
    if not config.federated.resend_period_s > 0:
        raise ConfigError(
            f"federated.resend_period_s must be > 0, got {config.federated.resend_period_s}"
        )
    if min(net.hidden_sizes) <= 0:
        raise ConfigError(f"network.hidden_sizes must be > 0, got {net.hidden_sizes}")
    unit: dict[str, float] = {
        "ddpg.gamma": config.ddpg.gamma,
        "ddpg.polyak_tau": config.ddpg.polyak_tau,
        "federated.soft_update_tau": config.federated.soft_update_tau,
        "exploration.random_action_start": config.exploration.random_action_start,
        "exploration.random_action_decay": config.exploration.random_action_decay,
        "exploration.random_action_min": config.exploration.random_action_min,
        "exploration.sigma_decay": config.exploration.sigma_decay,
        "training.curriculum_success": config.training.curriculum_success,
    }
    for key, fraction in unit.items():
        if not 0.0 <= fraction <= 1.0:
            raise ConfigError(f"{key} must be in [0, 1], got {fraction}")
    non_negative: dict[str, float] = {
        "ddpg.learning_starts": config.ddpg.learning_starts,
        "ddpg.actor_lr": config.ddpg.actor_lr,
        "ddpg.critic_lr": config.ddpg.critic_lr,
        "ddpg.actor_preactivation_penalty": config.ddpg.actor_preactivation_penalty,
        "ddpg.target_noise": config.ddpg.target_noise,
        "ddpg.target_noise_clip": config.ddpg.target_noise_clip,
        "reward.approach_scale": config.reward.approach_scale,
        "reward.step_cost": config.reward.step_cost,
        "exploration.sigma": config.exploration.sigma,
        "federated.sync_period": config.federated.sync_period,
        "federated.budget_bytes": config.federated.budget_bytes,
        "federated.round_timeout_s": config.federated.round_timeout_s,
        "federated.experience_per_sync": config.federated.experience_per_sync,
        "observation.clip_range": config.observation.clip_range,
        "reward.goal_radius": config.reward.goal_radius,
        "reward.collision_distance": config.reward.collision_distance,
        "training.control_period": config.training.control_period,
        "training.curriculum_start_m": config.training.curriculum_start_m,
        "training.curriculum_step_m": config.training.curriculum_step_m,
    }
    for key, amount in non_negative.items():
        if amount < 0:
            raise ConfigError(f"{key} must be >= 0, got {amount}")
    if config.observation.clip_range == 0:
        raise ConfigError("observation.clip_range must be > 0")
    if not 0 <= config.reward.approach_range <= config.observation.clip_range:
        raise ConfigError(
            f"reward.approach_range must be in [0, observation.clip_range="
            f"{config.observation.clip_range}], got {config.reward.approach_range}"
        )
    if config.network.obs_dim < 1:
        raise ConfigError("network.obs_dim must be >= 1")


# ---------------------------------------------------------------------------------------------
# Conversion between dataclasses and plain data, with type checks.


def _check_value(value: Any, hint: Any, key: str) -> Any:
    """Return ``value`` converted to ``hint`` (lists to tuples, ints to floats) or raise."""
    origin = typing.get_origin(hint)
    args = typing.get_args(hint)
    if dataclasses.is_dataclass(hint) and isinstance(hint, type):
        if not isinstance(value, Mapping):
            raise ConfigError(f"{key}: expected a mapping, got {type(value).__name__} {value!r}")
        return _from_mapping(hint, value, key + ".")
    if origin is Literal:
        if value not in args:
            allowed = ", ".join(repr(a) for a in args)
            raise ConfigError(f"{key}: expected one of {allowed}, got {value!r}")
        return value
    if origin in (types.UnionType, typing.Union):
        errors = []
        for arg in args:
            if arg is type(None):
                if value is None:
                    return None
                continue
            try:
                return _check_value(value, arg, key)
            except ConfigError as exc:
                errors.append(str(exc))
        raise ConfigError("; ".join(errors) or f"{key}: unexpected value {value!r}")
    if origin is tuple:
        if not isinstance(value, list | tuple):
            raise ConfigError(f"{key}: expected a list, got {type(value).__name__} {value!r}")
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_check_value(v, args[0], f"{key}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ConfigError(f"{key}: expected {len(args)} entries, got {len(value)}")
        return tuple(
            _check_value(v, a, f"{key}[{i}]")
            for i, (v, a) in enumerate(zip(value, args, strict=True))
        )
    if hint is bool:
        if not isinstance(value, bool):
            raise ConfigError(f"{key}: expected a bool, got {type(value).__name__} {value!r}")
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"{key}: expected an int, got {type(value).__name__} {value!r}")
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ConfigError(f"{key}: expected a float, got {type(value).__name__} {value!r}")
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise ConfigError(f"{key}: expected a string, got {type(value).__name__} {value!r}")
        return value
    raise ConfigError(f"{key}: unsupported field type {hint!r}")  # pragma: no cover


def _from_mapping(cls: type[T], data: Mapping[str, Any], prefix: str) -> T:
    hints = typing.get_type_hints(cls)
    names = [f.name for f in dataclasses.fields(cls)]  # type: ignore[arg-type]
    unknown = sorted(set(data) - set(names))
    if unknown:
        raise ConfigError(
            f"unknown key(s) {', '.join(prefix + str(u) for u in unknown)}; "
            f"known: {', '.join(prefix + n for n in names)}"
        )
    kwargs = {name: _check_value(data[name], hints[name], prefix + name) for name in data}
    try:
        return cls(**kwargs)
    except ConfigError:
        raise
    except (TypeError, ValueError) as exc:  # pragma: no cover - defensive
        raise ConfigError(f"{prefix or 'config'}: {exc}") from exc


def from_dict(data: Mapping[str, Any] | None) -> AgentConfig:
    """Build an :class:`AgentConfig` from nested plain data; missing keys keep their defaults."""
    return _from_mapping(AgentConfig, data or {}, "")


def to_dict(config: Any) -> dict[str, Any]:
    """Nested plain data (tuples as lists) of a config dataclass, in field order."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            out[f.name] = to_dict(value)
        elif isinstance(value, tuple):
            out[f.name] = list(value)
        else:
            out[f.name] = value
    return out


def load_yaml(path: str | Path) -> AgentConfig:
    """Load a YAML file (a subset of the tree is fine) over the defaults."""
    with open(path, encoding="utf-8") as stream:
        data = yaml.safe_load(stream)
    if data is not None and not isinstance(data, Mapping):
        raise ConfigError(f"{path}: the top level must be a mapping, got {type(data).__name__}")
    try:
        return from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from exc


def _split_override(item: str) -> tuple[str, Any]:
    if "=" not in item:
        raise ConfigError(f"override {item!r} must look like 'section.key=value'")
    key, raw = item.split("=", 1)
    return key.strip(), yaml.safe_load(raw) if raw.strip() else ""


def apply_overrides(
    config: AgentConfig, overrides: Mapping[str, Any] | Iterable[str]
) -> AgentConfig:
    """A new config with flat dotted overrides applied.

    ``overrides`` is either a mapping ``{"ddpg.batch_size": 256}`` (ROS parameters) or strings
    ``["ddpg.batch_size=256"]`` (CLI; values parsed as YAML scalars/lists).
    """
    pairs = (
        list(overrides.items())
        if isinstance(overrides, Mapping)
        else [_split_override(item) for item in overrides]
    )
    data = to_dict(config)
    for key, value in pairs:
        parts = key.split(".")
        node: Any = data
        for depth, part in enumerate(parts):
            if not isinstance(node, dict) or part not in node:
                raise ConfigError(
                    f"unknown key {'.'.join(parts[: depth + 1])!r} in override {key!r}"
                )
            if depth == len(parts) - 1:
                if isinstance(node[part], dict):
                    raise ConfigError(f"override {key!r} names a section, not a value")
                node[part] = list(value) if isinstance(value, tuple) else value
            else:
                node = node[part]
    return from_dict(data)


def flat_items(config: Any, prefix: str = "") -> dict[str, Any]:
    """Every leaf of the tree as ``{"ddpg.batch_size": 512, ...}`` (e.g. to declare ROS params)."""
    out: dict[str, Any] = {}
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        if dataclasses.is_dataclass(value):
            out.update(flat_items(value, f"{prefix}{f.name}."))
        else:
            out[prefix + f.name] = value
    return out


# ---------------------------------------------------------------------------------------------
# Field docstrings (PEP 257 attribute docstrings) for generated YAML comments and ROS parameter
# descriptions.


def field_docs(cls: type) -> dict[str, str]:
    """The attribute docstrings of a dataclass, read from its source."""
    tree = ast.parse(inspect.getsource(cls))
    body = tree.body[0].body  # type: ignore[attr-defined]
    docs: dict[str, str] = {}
    for node, following in zip(body, [*body[1:], None], strict=True):
        if (
            isinstance(node, ast.AnnAssign)
            and isinstance(node.target, ast.Name)
            and isinstance(following, ast.Expr)
            and isinstance(following.value, ast.Constant)
            and isinstance(following.value.value, str)
        ):
            docs[node.target.id] = following.value.value.strip()
    return docs


def flat_docs(cls: type = AgentConfig, prefix: str = "") -> dict[str, str]:
    """``{"ddpg.batch_size": "Transitions per gradient step ...", ...}``."""
    docs = field_docs(cls)
    hints = typing.get_type_hints(cls)
    out: dict[str, str] = {}
    for f in dataclasses.fields(cls):
        hint = hints[f.name]
        if dataclasses.is_dataclass(hint) and isinstance(hint, type):
            out.update(flat_docs(hint, f"{prefix}{f.name}."))
        else:
            out[prefix + f.name] = docs.get(f.name, "")
    return out


def render_yaml(config: AgentConfig | None = None) -> str:
    """YAML text of ``config`` (default: the defaults) with each field's docstring as a comment."""
    config = config or AgentConfig()
    lines = [
        "# fl-swarm learning configuration. GENERATED from fl_swarm_agent/config.py:",
        "#   python -m fl_swarm_agent.config --write-default",
        "# Edit the dataclasses, not this file (a test checks the two are equal).",
    ]
    root_docs = field_docs(AgentConfig)
    for f in dataclasses.fields(config):
        value = getattr(config, f.name)
        lines.append("")
        lines.append(f"# {root_docs.get(f.name, '')}")
        if dataclasses.is_dataclass(value):
            lines.append(f"{f.name}:")
            docs = field_docs(type(value))
            for sub in dataclasses.fields(value):
                text = yaml.safe_dump(
                    {sub.name: _plain(getattr(value, sub.name))},
                    default_flow_style=True,
                    width=1000,
                ).strip()[1:-1]
                lines.append(f"  # {docs.get(sub.name, '')}")
                lines.append(f"  {text}")
        else:
            text = yaml.safe_dump({f.name: value}, default_flow_style=True).strip()[1:-1]
            lines.append(text)
    return "\n".join(lines) + "\n"


def _plain(value: Any) -> Any:
    return list(value) if isinstance(value, tuple) else value


def main(argv: list[str] | None = None) -> None:
    """``--write-default`` regenerates config/default.yaml; otherwise print the YAML."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write-default", action="store_true")
    parser.add_argument("overrides", nargs="*", help="dotted overrides, e.g. ddpg.batch_size=256")
    args = parser.parse_args(argv)
    config = apply_overrides(AgentConfig(), args.overrides)
    if args.write_default:
        DEFAULT_YAML_PATH.parent.mkdir(parents=True, exist_ok=True)
        DEFAULT_YAML_PATH.write_text(render_yaml(AgentConfig()), encoding="utf-8")
    else:
        print(render_yaml(config), end="")


if __name__ == "__main__":
    main()
