"""Checkpoints of a :class:`~fl_swarm_agent.ddpg.DDPGAgent` without pickle.

A checkpoint is a directory with two files:

- ``tensors.safetensors``: actor, critic, both targets, Adam moments and step counts, the replay
  buffer's filled part, and torch's RNG state. safetensors holds raw tensors only, so loading a
  checkpoint of unknown origin cannot execute code.
- ``state.json``: format version, robot id, seed, the full configuration, counters, replay
  position, exploration state, NumPy and Python RNG states, optimiser hyper-parameters.

Loading into a fresh agent built with the same configuration and continuing gives the same
actions and weights as the agent that was saved (a test proves it).
"""

from __future__ import annotations

import json
import random
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from safetensors.torch import load_file, save_file
from torch import nn

from fl_swarm_agent.config import AgentConfig, to_dict
from fl_swarm_agent.noise import Exploration
from fl_swarm_agent.replay_buffer import ReplayBuffer

FORMAT_NAME = "fl_swarm_agent.checkpoint"
FORMAT_VERSION = 1
TENSORS_FILE = "tensors.safetensors"
STATE_FILE = "state.json"


class CheckpointError(ValueError):
    """A checkpoint is missing, of another format or version, or does not fit the agent."""


class Learner(Protocol):
    """What a checkpoint holds of a learner, the :class:`~fl_swarm_agent.ddpg.DDPGAgent` whose
    ``save`` and ``load`` call this module (named here so this module needs nothing of it)."""

    robot_id: int
    seed: int

    @property
    def config(self) -> AgentConfig: ...

    @property
    def actor(self) -> nn.Module: ...

    @property
    def critic(self) -> nn.Module: ...

    @property
    def target_actor(self) -> nn.Module: ...

    @property
    def target_critic(self) -> nn.Module: ...

    @property
    def actor_optimizer(self) -> torch.optim.Optimizer: ...

    @property
    def critic_optimizer(self) -> torch.optim.Optimizer: ...

    @property
    def replay(self) -> ReplayBuffer: ...

    @property
    def exploration(self) -> Exploration: ...

    @property
    def rng(self) -> np.random.Generator: ...

    def counters(self) -> dict[str, Any]: ...

    def set_counters(self, counters: Mapping[str, Any]) -> None: ...


def checkpoint_name(robot_id: int, episode: int, step: int) -> str:
    """A name that says what and when: ``robot_2_ep0040_step0040960``."""
    return f"robot_{robot_id}_ep{episode:04d}_step{step:07d}"


OPTIMIZER_IMPLEMENTATION_OPTIONS = ("fused", "foreach", "capturable", "differentiable")


def _optimizer_parts(
    prefix: str, optimizer: torch.optim.Optimizer
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    state = optimizer.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    plain: dict[str, dict[str, Any]] = {}
    for index, values in state["state"].items():
        plain[str(index)] = {}
        for name, value in values.items():
            if isinstance(value, torch.Tensor):
                tensors[f"{prefix}.state.{index}.{name}"] = value.detach().clone().contiguous()
            else:
                plain[str(index)][name] = value
    return tensors, {"param_groups": state["param_groups"], "plain_state": plain}


def _load_optimizer(
    prefix: str, optimizer: torch.optim.Optimizer, tensors: dict[str, torch.Tensor], meta: Any
) -> None:
    state: dict[int, dict[str, Any]] = {}
    for index, plain in meta["plain_state"].items():
        state[int(index)] = dict(plain)
    marker = f"{prefix}.state."
    for key, value in tensors.items():
        if key.startswith(marker):
            index, name = key[len(marker) :].split(".", 1)
            state.setdefault(int(index), {})[name] = value
    groups = meta["param_groups"]
    # Which kernel runs the step (fused or not) is this build's choice, not saved state: an
    # older checkpoint would otherwise turn the fused step back off.
    implementation = {
        key: optimizer.param_groups[0][key]
        for key in OPTIMIZER_IMPLEMENTATION_OPTIONS
        if key in optimizer.param_groups[0]
    }
    for group in groups:
        if "betas" in group:
            group["betas"] = tuple(group["betas"])
        group.update(implementation)
    optimizer.load_state_dict({"state": state, "param_groups": groups})


def save_agent(agent: Learner, path: str | Path, *, include_replay: bool = True) -> None:
    """Write the checkpoint directory ``path`` (created if needed)."""
    directory = Path(path)
    directory.mkdir(parents=True, exist_ok=True)
    tensors: dict[str, torch.Tensor] = {}
    for prefix, module in (
        ("actor", agent.actor),
        ("critic", agent.critic),
        ("target_actor", agent.target_actor),
        ("target_critic", agent.target_critic),
    ):
        for key, value in module.state_dict().items():
            tensors[f"{prefix}.{key}"] = value.detach().clone().contiguous()
    optim_meta: dict[str, Any] = {}
    for prefix, optimizer in (
        ("optim.actor", agent.actor_optimizer),
        ("optim.critic", agent.critic_optimizer),
    ):
        part, meta = _optimizer_parts(prefix, optimizer)
        tensors.update(part)
        optim_meta[prefix] = meta
    if include_replay:
        for key, array in agent.replay.state_arrays().items():
            tensors[f"replay.{key}"] = torch.from_numpy(array)
    tensors["rng.torch"] = torch.get_rng_state()
    save_file(tensors, str(directory / TENSORS_FILE))
    version, internal, gauss = random.getstate()
    state = {
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "robot_id": agent.robot_id,
        "seed": agent.seed,
        "config": to_dict(agent.config),
        "counters": agent.counters(),
        "replay": agent.replay.state_counters() if include_replay else None,
        "exploration": agent.exploration.get_state(),
        "rng": {
            "numpy": agent.rng.bit_generator.state,
            "python": [version, list(internal), gauss],
        },
        "optimizers": optim_meta,
    }
    tmp = directory / (STATE_FILE + ".tmp")
    tmp.write_text(json.dumps(state, indent=1), encoding="utf-8")
    tmp.replace(directory / STATE_FILE)


def load_agent(agent: Learner, path: str | Path, *, restore_global_rng: bool = True) -> None:
    """Restore ``agent`` in place from the checkpoint directory ``path``.

    With ``restore_global_rng`` torch's and Python's process-global RNG states are restored too
    (right for a robot process that resumes; an in-process runner hosting several agents may
    prefer not to).
    """
    directory = Path(path)
    try:
        state = json.loads((directory / STATE_FILE).read_text(encoding="utf-8"))
    except FileNotFoundError as exc:
        raise CheckpointError(f"no {STATE_FILE} in {directory}") from exc
    if state.get("format") != FORMAT_NAME or state.get("version") != FORMAT_VERSION:
        raise CheckpointError(
            f"{directory}: format {state.get('format')!r} v{state.get('version')}, "
            f"expected {FORMAT_NAME!r} v{FORMAT_VERSION}"
        )
    if state["config"]["network"] != to_dict(agent.config.network):
        raise CheckpointError(
            f"{directory}: network config {state['config']['network']} does not match the agent's"
        )
    tensors = load_file(str(directory / TENSORS_FILE))
    for prefix, module in (
        ("actor", agent.actor),
        ("critic", agent.critic),
        ("target_actor", agent.target_actor),
        ("target_critic", agent.target_critic),
    ):
        sub = {k[len(prefix) + 1 :]: v for k, v in tensors.items() if k.startswith(prefix + ".")}
        # Checkpoints of older versions also hold the action bounds; the config sets them now.
        settings = {name for name, _ in module.named_buffers()} - set(module.state_dict())
        module.load_state_dict({k: v for k, v in sub.items() if k not in settings})
    _load_optimizer(
        "optim.actor", agent.actor_optimizer, tensors, state["optimizers"]["optim.actor"]
    )
    _load_optimizer(
        "optim.critic", agent.critic_optimizer, tensors, state["optimizers"]["optim.critic"]
    )
    if state["replay"] is not None:
        arrays = {
            k[len("replay.") :]: v.numpy() for k, v in tensors.items() if k.startswith("replay.")
        }
        agent.replay.load_state(arrays, state["replay"])
    agent.set_counters(state["counters"])
    agent.exploration.set_state(state["exploration"])
    agent.rng.bit_generator.state = state["rng"]["numpy"]
    if restore_global_rng:
        torch.set_rng_state(tensors["rng.torch"])
        python = state["rng"]["python"]
        random.setstate((python[0], tuple(python[1]), python[2]))
    agent.robot_id = int(state["robot_id"])
    agent.seed = int(state["seed"])
