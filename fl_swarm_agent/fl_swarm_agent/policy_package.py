"""A trained policy as a small package a robot can drive with: the actor's weights and the
configuration they were trained with, nothing else (no critic, replay or optimiser: a checkpoint
has those, at ~30× the size).

Layout of a package directory::

    actor.safetensors   the actor's float32 tensors (``actor.<state_dict key>``), safetensors
    policy.yaml         format and version, the learning configuration (``learning``: the whole
                        tree) and the simulator parameters of the run that trained it (``sim``)

A robot that drives with a package takes from it what defines the policy's inputs and outputs —
the ``network`` and ``observation`` sections and ``ddpg.algorithm`` — and keeps its own for
everything else (its scan geometry, safety distances, episode settings): :func:`driving_config`.
Model cards and evaluations live beside these files (``fl_swarm_bringup.policy``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import NDArray
from safetensors.numpy import load_file, save_file

from fl_swarm_agent.config import AgentConfig, ConfigError, from_dict, to_dict

WEIGHTS_FILE = "actor.safetensors"
CONFIG_FILE = "policy.yaml"
FORMAT_NAME = "fl-swarm-policy"
FORMAT_VERSION = 1
POLICY_SECTIONS = ("network", "observation")
"""What a package's configuration decides for a robot that drives with it (and ddpg.algorithm)."""


class PolicyError(ValueError):
    """A directory is not a readable policy package; the message says what is wrong."""


@dataclass(frozen=True)
class PolicyPackage:
    learning: AgentConfig
    """The learning configuration the policy was trained with."""
    weights: dict[str, NDArray[np.float32]]
    """The actor's tensors, ``actor.<key>``, as :meth:`DDPGAgent.set_weights` takes them."""
    sim: dict[str, Any] = field(default_factory=dict)
    """The simulator parameters of the run that trained it."""


def is_policy_package(path: str | Path) -> bool:
    directory = Path(path)
    return (directory / WEIGHTS_FILE).is_file() and (directory / CONFIG_FILE).is_file()


def save_policy(
    path: str | Path,
    learning: AgentConfig,
    actor_weights: Mapping[str, NDArray[np.floating]],
    sim: Mapping[str, Any] | None = None,
) -> Path:
    """Write the package directory ``path`` (created if needed) and return it."""
    directory = Path(path)
    directory.mkdir(parents=True, exist_ok=True)
    names = sorted(actor_weights)
    if not names or not all(name.startswith("actor.") for name in names):
        raise PolicyError(f"a policy is an actor's tensors ('actor.*'), got {names[:3]}...")
    tensors = {k: np.ascontiguousarray(actor_weights[k], dtype=np.float32) for k in names}
    save_file(tensors, str(directory / WEIGHTS_FILE), metadata={"format": FORMAT_NAME})
    text = yaml.safe_dump(
        {
            "format": FORMAT_NAME,
            "version": FORMAT_VERSION,
            "learning": to_dict(learning),
            "sim": dict(sim or {}),
        },
        sort_keys=False,
    )
    (directory / CONFIG_FILE).write_text(text, encoding="utf-8")
    return directory


def load_policy(path: str | Path) -> PolicyPackage:
    """Read a package; raise :class:`PolicyError` naming what is missing or wrong."""
    directory = Path(path)
    if not is_policy_package(directory):
        raise PolicyError(f"{directory} is not a policy package ({WEIGHTS_FILE} + {CONFIG_FILE})")
    data = yaml.safe_load((directory / CONFIG_FILE).read_text(encoding="utf-8"))
    if not isinstance(data, dict) or data.get("format") != FORMAT_NAME:
        raise PolicyError(f"{directory / CONFIG_FILE} is not an {FORMAT_NAME} file")
    if data.get("version") != FORMAT_VERSION:
        raise PolicyError(
            f"{directory / CONFIG_FILE}: version {data.get('version')!r}, expected {FORMAT_VERSION}"
        )
    try:
        learning = from_dict(data.get("learning"))
    except ConfigError as error:
        raise PolicyError(f"{directory / CONFIG_FILE}: {error}") from error
    weights = load_file(str(directory / WEIGHTS_FILE))
    if not weights or not all(name.startswith("actor.") for name in weights):
        raise PolicyError(f"{directory / WEIGHTS_FILE} holds no actor tensors")
    return PolicyPackage(learning, dict(weights), dict(data.get("sim") or {}))


def driving_config(robot: AgentConfig, package: PolicyPackage) -> AgentConfig:
    """``robot``'s configuration with the package's network, observation and algorithm."""
    data = to_dict(robot)
    policy = to_dict(package.learning)
    for section in POLICY_SECTIONS:
        data[section] = policy[section]
    data["ddpg"]["algorithm"] = policy["ddpg"]["algorithm"]
    return from_dict(data)


def policy_differences(robot: AgentConfig, package: PolicyPackage) -> list[str]:
    """The ``section.key`` values :func:`driving_config` changes in ``robot`` (to say so)."""
    before, after = to_dict(robot), to_dict(driving_config(robot, package))
    return [
        f"{section}.{key}: {before[section][key]!r} -> {value!r}"
        for section in (*POLICY_SECTIONS, "ddpg")
        for key, value in after[section].items()
        if before[section][key] != value
    ]
