"""What the launch files (``fl_swarm_bringup/launch/``) compute: runs, robots, node actions.

``sim_swarm.launch.py`` and ``aggregator.launch.py`` take a run's settings as launch arguments
and resolve them exactly as ``fl-swarm train`` resolves its options: :func:`train_argv` writes
the arguments as that command line, which the CLI's own parser and
:func:`~fl_swarm_bringup.run_config.resolve_config` turn into a
:class:`~fl_swarm_bringup.run_config.RunConfig`. Launch arguments are strings; an empty one
means "not given", so the config file's value (or the learning default) stands.

Everything here but :func:`node_action` is plain Python without ROS; :func:`node_action`
imports ``launch_ros``, which only a launch needs.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Final

from fl_swarm_bringup.node_set import DEFAULT_STEP_TIMEOUT_S, NodeSpec, graph_nodes
from fl_swarm_bringup.run_config import LaunchError, RunConfig, prepare_run_dir, resolve_config
from fl_swarm_bringup.run_lock import RunBusyError, RunClaim, claim_run
from fl_swarm_msgs_py.topics import ROBOT_NAMESPACE_PREFIX, robot_namespace
from fl_swarm_msgs_py.transport import TRANSPORTS

TRAIN_OPTIONS: Final[Mapping[str, str]] = {
    "config": "--config",
    "strategy": "--strategy",
    "robots": "--robots",
    "episodes": "--episodes",
    "steps": "--steps",
    "seed": "--seed",
}
"""Launch argument → the ``fl-swarm train`` option it stands for."""

KOBUKI_VELOCITY: Final = "commands/velocity"
"""kobuki_node's velocity command topic, relative to the robot's namespace: the agent's
``cmd_vel`` is remapped to it on a Turtlebot2."""

NODE_STOP_TIMEOUT_S: Final = 30
"""How long a launch waits after SIGINT before it escalates to SIGTERM (launch's default: 5 s).
A torch node's teardown takes 2-3 s alone and more than 5 s when four stop at once on two busy
cores; cut short, it would lose its last log lines and files."""

_TRUE = ("true", "1", "yes", "on")
_FALSE = ("false", "0", "no", "off", "")


def launch_bool(name: str, value: str) -> bool:
    """The launch argument ``name:=value`` as a boolean (true/false, 1/0, yes/no, on/off)."""
    text = value.strip().lower()
    if text in _TRUE:
        return True
    if text in _FALSE:
        return False
    raise LaunchError(f"launch argument {name}:={value!r} must be true or false")


def train_argv(arguments: Mapping[str, str]) -> list[str]:
    """The ``fl-swarm train`` command line that means what the launch ``arguments`` say.

    ``run_dir`` (a path) becomes ``--runs-dir`` (its parent) and ``--name`` (its last part);
    without it the run is named as ``fl-swarm train`` names it (``runs/<time>-<strategy>-s<seed>``
    under the current directory).
    """
    argv = ["train"]
    for name, option in TRAIN_OPTIONS.items():
        value = arguments.get(name, "").strip()
        if value:
            argv += [option, value]
    run_dir = arguments.get("run_dir", "").strip()
    if run_dir:
        path = Path(run_dir).expanduser()
        argv += ["--runs-dir", str(path.parent), "--name", path.name]
    return argv


def resolve_launch_run(arguments: Mapping[str, str]) -> RunConfig:
    """The run the launch ``arguments`` describe, resolved by ``fl-swarm train``'s parser and
    rules."""
    # Imported here: the CLI pulls in torch and matplotlib, which `--show-args` does not need.
    from fl_swarm_bringup.cli import build_parser

    argv = train_argv(arguments)
    try:
        args = build_parser().parse_args(argv)
    except SystemExit:
        given = " ".join(f"{k}:={v}" for k, v in arguments.items() if v)
        raise LaunchError(
            f"the launch arguments ({given}) are not valid as `fl-swarm {' '.join(argv)}`: "
            "see the message above"
        ) from None
    return resolve_config(args)


@dataclass
class LaunchedRun:
    """A run a launch file starts: its configuration and this process's hold on its directory
    (released when the launch process ends, as ``fl-swarm train``'s)."""

    run: RunConfig
    claim: RunClaim


def start_run(arguments: Mapping[str, str]) -> LaunchedRun:
    """Resolve a new run, hold its directory and write its ``config.yaml``, as ``fl-swarm
    train`` does before it starts the nodes."""
    run = resolve_launch_run(arguments)
    try:
        claim = claim_run(run.run_dir)
    except RunBusyError as error:
        raise LaunchError(str(error)) from error
    try:
        prepare_run_dir(run, resume=False)
    except LaunchError as error:
        claim.release()
        raise LaunchError(f"{error} (launch: give another run_dir)") from error
    return LaunchedRun(run, claim)


def federated_parameters(transport: str, swarm_key_file: str) -> dict[str, Any]:
    """The parameters the aggregator and every agent share, as ``fl-swarm train`` passes them:
    the transport, and the swarm key's absolute path only when there is one (an empty string
    cannot be written as ``-p name:=``)."""
    if transport not in TRANSPORTS:
        raise LaunchError(f"launch argument transport:={transport!r} must be one of {TRANSPORTS}")
    parameters: dict[str, Any] = {"transport": transport}
    if swarm_key_file.strip():
        from fl_swarm_msgs_py.swarm_key import SwarmKeyError, load_swarm_key

        path = Path(swarm_key_file.strip()).expanduser().resolve()
        try:
            load_swarm_key(str(path))
        except SwarmKeyError as error:
            raise LaunchError(f"launch argument swarm_key_file: {error}") from error
        parameters["swarm_key_file"] = str(path)
    return parameters


def start_graph(arguments: Mapping[str, str]) -> tuple[LaunchedRun, list[NodeSpec]]:
    """Start a run from the launch ``arguments`` (the run's and ``transport``,
    ``swarm_key_file``) and give the node set ``fl-swarm train`` would start for it."""
    launched = start_run(arguments)
    federated = federated_parameters(
        arguments.get("transport", "dds"), arguments.get("swarm_key_file", "")
    )
    nodes = graph_nodes(
        launched.run, step_timeout_s=DEFAULT_STEP_TIMEOUT_S, federated_params=federated
    )
    return launched, nodes


_ROBOT_NAMESPACE = re.compile(rf"/?{ROBOT_NAMESPACE_PREFIX}(\d+)")


def robot_identity(namespace: str, robot_id: str) -> tuple[str, int]:
    """A robot's absolute namespace and id from ``robot.launch.py``'s ``namespace`` and
    ``robot_id`` arguments; they must agree, since the localiser publishes robot i's pose on
    ``/robot_<i>/pose``. An empty ``robot_id`` is read from a ``robot_<i>`` namespace."""
    match = _ROBOT_NAMESPACE.fullmatch(namespace.strip())
    if robot_id.strip():
        try:
            number = int(robot_id)
        except ValueError:
            message = f"launch argument robot_id:={robot_id!r} must be an integer"
            raise LaunchError(message) from None
        if number < 0:
            raise LaunchError(f"launch argument robot_id:={number} must be >= 0")
    elif match is None:
        raise LaunchError(
            f"launch argument namespace:={namespace!r} is not {ROBOT_NAMESPACE_PREFIX}<i>: "
            "give robot_id:=<i> too"
        )
    else:
        number = int(match.group(1))
    if match is not None and int(match.group(1)) != number:
        raise LaunchError(
            f"namespace:={namespace} and robot_id:={number} disagree: the localiser publishes "
            f"robot {number}'s pose on {robot_namespace(number)}/pose"
        )
    absolute = "/" + namespace.strip().strip("/")
    if absolute == "/":
        raise LaunchError("launch argument namespace must not be empty (e.g. robot_0)")
    return absolute, number


def typed_parameters(values: Mapping[str, Any]) -> dict[str, Any]:
    """``values`` for ``launch_ros`` as the node would get them from ``-p name:=value``.

    launch_ros reads a string parameter as YAML ('10' would become an int, 'true' a bool), so
    strings and lists of strings are marked as such; other values pass as they are.
    """
    from launch_ros.parameter_descriptions import ParameterValue

    typed: dict[str, Any] = {}
    for name, value in values.items():
        if isinstance(value, str):
            typed[name] = ParameterValue(value, value_type=str)
        elif isinstance(value, list | tuple) and value and all(isinstance(v, str) for v in value):
            typed[name] = ParameterValue(list(value), value_type=list[str])
        else:
            typed[name] = list(value) if isinstance(value, tuple) else value
    return typed


def federated_arguments() -> list[Any]:
    """The launch arguments every node of a swarm shares, as ``fl-swarm train``'s options:
    ``transport`` and ``swarm_key_file`` (``DeclareLaunchArgument`` actions)."""
    from launch.actions import DeclareLaunchArgument

    return [
        DeclareLaunchArgument(
            "transport",
            default_value=TRANSPORTS[0],
            choices=list(TRANSPORTS),
            description="how federated payloads travel, the same for every node of the swarm "
            "(fl-swarm train --transport)",
        ),
        DeclareLaunchArgument(
            "swarm_key_file",
            default_value="",
            description="HMAC-SHA256 key file for every federated message ('': none)",
        ),
    ]


def node_action(spec: NodeSpec, *, output: str = "screen") -> Any:
    """``spec`` as a ``launch_ros.actions.Node``: the package, executable, namespace and
    parameters ``fl-swarm train`` starts a new run's node with."""
    from launch_ros.actions import Node

    return Node(
        package=spec.package,
        executable=spec.executable,
        namespace=spec.namespace,
        parameters=[typed_parameters(spec.start_parameters(resume=False))],
        output=output,
        sigterm_timeout=str(NODE_STOP_TIMEOUT_S),
    )
