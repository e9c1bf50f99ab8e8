"""The launch files and every executable, started with the real ROS 2 command line.

``ros2 launch``/``ros2 run`` come from the PATH (an apt ROS, or ../shared/ros2-tools, which
.ci/run installs); without them these tests skip, in CI they fail (tests/ros2_cli.py). They
start the colcon-installed tree (`make build`), on the session's isolated domain with
localhost-only discovery, and wait for events: a file, a log line, a message, a node that
answers; the timeouts only guard against a hang. The node-set comparison needs only the
``launch``/``launch_ros`` Python packages.
"""

from __future__ import annotations

import ast
import inspect
import itertools
import os
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml

from fl_swarm_bringup import cli, training
from fl_swarm_bringup.launch_config import KOBUKI_VELOCITY, NODE_STOP_TIMEOUT_S
from fl_swarm_bringup.node_set import NODE_ENVIRONMENT
from fl_swarm_bringup.run_config import CONFIG_YAML, resolve_config

sys.path.insert(0, str(Path(__file__).resolve().parent))

from ros2_cli import (
    Command,
    require_launch_packages,
    require_ros2,
    ros2_environment,
)
from swarm_runs import TINY, closed_rounds, latest_episodes_done
from test_packaging import PACKAGES, ROOT, console_scripts

BRINGUP = "fl_swarm_bringup"
EPISODES = 2
"""Episodes per robot of the launched training run (a round after each)."""


@pytest.fixture
def tiny_config(tmp_path: Path) -> Path:
    """A run config file: test_graph's tiny networks and a round after every episode."""
    tree: dict[str, Any] = {"training": {"episodes": EPISODES, "steps_per_episode": 20}}
    for override in TINY:
        key, _, value = override.partition("=")
        *parents, leaf = key.split(".")
        node = tree
        for parent in parents:
            node = node.setdefault(parent, {})
        node[leaf] = yaml.safe_load(value)
    path = tmp_path / "tiny.yaml"
    path.write_text(yaml.safe_dump(tree))
    return path


@pytest.fixture
def swarm_key(tmp_path: Path) -> Path:
    path = tmp_path / "swarm.key"
    path.write_bytes(os.urandom(32))
    path.chmod(0o600)
    return path


def installed_launch_file(name: str) -> Path:
    """The installed launch file ``name``, which must be the source tree's (`make build`)."""
    from ament_index_python.packages import get_package_share_directory

    installed = Path(get_package_share_directory(BRINGUP)) / "launch" / name
    source = ROOT / BRINGUP / "launch" / name
    assert installed.is_file() and installed.read_text() == source.read_text(), "run `make build`"
    return installed


def installed(package: str) -> bool:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        get_package_prefix(package)
    except PackageNotFoundError:
        return False
    return True


@pytest.fixture
def commands() -> Iterator[list[Command]]:
    """The test's ``ros2`` commands; any still running afterwards (a failed test) is killed."""
    started: list[Command] = []
    yield started
    for command in started:
        if command.left_over() or command.process.poll() is None:
            command.kill()


def stop(command: Command, *, whole_session: bool) -> int:
    """Ctrl-C ``command`` and wait for it; its exit code."""
    command.interrupt(whole_session=whole_session)
    return command.wait(timeout_s=2 * NODE_STOP_TIMEOUT_S + 30)


def spin_until(executor: Any, condition: Callable[[], bool], command: Command, what: str) -> None:
    """Spin ``executor`` until ``condition()``, failing if ``command`` dies first."""
    command.wait_for(
        lambda: executor.spin_once(timeout_sec=0.05) or condition(), what, timeout_s=120
    )


def node_parameters(
    command: Command, observer: Any, executor: Any, node: str, names: list[str]
) -> dict[str, Any]:
    """The values of parameters ``names`` of the node ``node`` (full name) that ``command``
    started, once it answers: a node serves parameter requests only when it is built and
    spinning, so this is also the event "it has started" (Ctrl-C before would interrupt its
    construction)."""
    from rcl_interfaces.srv import GetParameters
    from rclpy.parameter import parameter_value_to_python

    client = observer.create_client(GetParameters, f"{node}/get_parameters")
    command.wait_for(lambda: client.wait_for_service(timeout_sec=0.1), f"node {node}", 120)
    future = client.call_async(GetParameters.Request(names=names))
    spin_until(executor, future.done, command, f"{node}'s answer to get_parameters")
    values = future.result().values
    return {
        name: parameter_value_to_python(value) for name, value in zip(names, values, strict=True)
    }


# ------------------------------------------------------------------------------ sim_swarm
@pytest.mark.ros
@pytest.mark.slow
def test_sim_swarm_launch_trains_and_merges_rounds_then_stops_cleanly_on_sigint(
    tmp_path, tiny_config, commands
):
    # Prepare
    ros2 = require_ros2()
    installed_launch_file("sim_swarm.launch.py")
    run_dir = tmp_path / "run"
    argv = [ros2, "launch", BRINGUP, "sim_swarm.launch.py", "robots:=2", "seed:=7"]
    argv += [f"config:={tiny_config}", f"run_dir:={run_dir}"]
    launch = Command(argv, tmp_path / "launch.log", ros2_environment(tmp_path))
    commands.append(launch)

    # Execute: train until both robots wrote their final checkpoint, then Ctrl-C the launch
    # (SIGINT to `ros2 launch` alone: it must stop its nodes itself).
    launch.wait_for(
        lambda: all(latest_episodes_done(run_dir, robot) >= EPISODES for robot in range(2)),
        "final checkpoint of both robots",
        timeout_s=300,
    )
    during = launch.processes()
    code = stop(launch, whole_session=False)

    # Assert: the run's config, rounds merged by both robots, every node stopped by SIGINT
    # (none escalated to SIGTERM), and no process of the launch left.
    out = launch.output()
    saved = yaml.safe_load((run_dir / CONFIG_YAML).read_text())
    assert (saved["training"]["num_robots"], saved["seed"]) == (2, 7)
    rounds = closed_rounds(run_dir)
    assert [(r["round"], r["reason"], r["contributors"]) for r in rounds] == [
        (str(n), "quorum", "0 1") for n in range(1, EPISODES + 1)
    ]
    for robot in range(2):
        assert f"[robot_{robot}.agent]: merged GlobalModel of round 1" in out
    assert out.count("process started with pid") == 4  # sim, aggregator, 2 agents
    assert len(during) >= 5, during  # ... and `ros2 launch` itself
    assert out.count("process has finished cleanly") == 4, launch.tail()
    assert "escalating to 'SIGTERM'" not in out
    assert code == 0, launch.tail()
    assert launch.left_over() == []


# ------------------------------------------------------------------------------ robot
@pytest.mark.ros
@pytest.mark.slow
def test_robot_launch_drives_the_kobuki_topic_with_the_simulator_as_the_hardware(
    tmp_path, swarm_key, commands, make_node, rclpy_context
):
    # Prepare: a policy checkpoint (the profile runs in eval mode), the sim node free-running
    # as the robot's hardware: it publishes scan, pose, goal and /clock, and drives robot 0
    # on the Kobuki's velocity topic.
    ros2 = require_ros2()
    installed_launch_file("robot.launch.py")
    from geometry_msgs.msg import Twist
    from rclpy.executors import SingleThreadedExecutor

    from fl_swarm_agent.config import AgentConfig
    from fl_swarm_agent.ddpg import DDPGAgent
    from fl_swarm_msgs_py import topics
    from fl_swarm_msgs_py.qos import COMMAND_QOS

    policy = tmp_path / "policy"
    DDPGAgent(AgentConfig()).save(str(policy), include_replay=False)
    kobuki_topic = topics.robot_topic(0, KOBUKI_VELOCITY)
    env = ros2_environment(tmp_path)
    sim_argv = [ros2, "run", "fl_swarm_sim", "sim_node", "--ros-args", "-p", "num_robots:=1"]
    sim_argv += ["-p", "mode:=free_run", "-p", "layout:=eval_real_4x3"]
    sim_argv += ["-r", f"{topics.robot_topic(0, topics.CMD_VEL)}:={kobuki_topic}"]
    # Ask for the drivers only where they are missing (here they would open serial ports).
    missing = [p for p in ("kobuki_node", "rplidar_ros") if not installed(p)]
    asks = {"kobuki_node": "kobuki:=true", "rplidar_ros": "rplidar:=true"}
    robot_argv = [ros2, "launch", BRINGUP, "robot.launch.py", "namespace:=robot_0"]
    robot_argv += ["use_sim_time:=true", f"policy:={policy}", f"swarm_key_file:={swarm_key}"]
    robot_argv += [asks[p] for p in missing]
    commands_seen: list[tuple[float, float]] = []
    listener = make_node("kobuki_listener")
    listener.create_subscription(
        Twist, kobuki_topic, lambda m: commands_seen.append((m.linear.x, m.angular.z)), COMMAND_QOS
    )
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(listener)

    # Execute
    sim = Command(sim_argv, tmp_path / "sim.log", env)
    commands.append(sim)
    robot = Command(robot_argv, tmp_path / "robot.log", env)
    commands.append(robot)
    spin_until(
        executor,
        lambda: any(v != 0.0 or w != 0.0 for v, w in commands_seen),
        robot,
        f"a driving Twist on {kobuki_topic}",
    )
    publishers = listener.get_publishers_info_by_topic(kobuki_topic)
    on_cmd_vel = listener.count_publishers(topics.robot_topic(0, topics.CMD_VEL))
    executor.shutdown()
    robot_code = stop(robot, whole_session=False)
    sim_code = stop(sim, whole_session=True)

    # Assert: the agent in /robot_0 drove on the Kobuki's topic and nothing on cmd_vel; a
    # driver asked for but not installed was named; both commands stopped on SIGINT.
    assert [(p.node_namespace, p.node_name) for p in publishers] == [("/robot_0", "agent")]
    assert on_cmd_vel == 0
    out = robot.output()
    assert "robot 0: eval with" in out
    for package in missing:
        assert f"package {package} is not in the ament index" in out
    assert "escalating to 'SIGTERM'" not in out
    assert (robot_code, sim_code) == (0, 0), robot.tail() + sim.tail()
    assert robot.left_over() == [] and sim.left_over() == []


# ------------------------------------------------------------------------------ camera, server
@pytest.mark.ros
@pytest.mark.slow
def test_camera_launch_reads_the_camera_in_its_namespace_with_the_arena_profile(
    tmp_path, commands, make_node, rclpy_context
):
    # Prepare
    ros2 = require_ros2()
    installed_launch_file("camera.launch.py")
    from rclpy.executors import SingleThreadedExecutor

    argv = [ros2, "launch", BRINGUP, "camera.launch.py", "camera_namespace:=/test_camera"]
    observer = make_node("camera_observer")
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(observer)
    topics_wanted = ("/test_camera/image_raw", "/test_camera/camera_info")

    # Execute: the localiser is up when it answers (/whycode_localiser: the README's name).
    camera = Command(argv, tmp_path / "camera.log", ros2_environment(tmp_path))
    commands.append(camera)
    profile = node_parameters(
        camera, observer, executor, "/whycode_localiser", ["arena_size", "corner_ids"]
    )
    subscribed = {name: observer.count_subscribers(name) for name in topics_wanted}
    executor.shutdown()
    code = stop(camera, whole_session=False)

    # Assert: the arena profile, the camera's topics in its namespace, stopped on SIGINT.
    assert profile == {"arena_size": [4.0, 3.0], "corner_ids": [1, 2, 3, 4]}
    assert subscribed == dict.fromkeys(topics_wanted, 1)
    assert code == 0, camera.tail()
    assert camera.left_over() == []


@pytest.mark.ros
@pytest.mark.slow
def test_aggregator_launch_serves_a_run_alone(
    tmp_path, tiny_config, commands, make_node, rclpy_context
):
    # Prepare
    ros2 = require_ros2()
    installed_launch_file("aggregator.launch.py")
    from rclpy.executors import SingleThreadedExecutor

    run_dir = tmp_path / "server"
    argv = [ros2, "launch", BRINGUP, "aggregator.launch.py", "robots:=3", "strategy:=flddpg"]
    argv += [f"config:={tiny_config}", f"run_dir:={run_dir}"]
    observer = make_node("server_observer")
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(observer)

    # Execute
    server = Command(argv, tmp_path / "aggregator.log", ros2_environment(tmp_path))
    commands.append(server)
    served = node_parameters(server, observer, executor, "/aggregator", ["run_dir", "transport"])
    executor.shutdown()
    code = stop(server, whole_session=False)

    # Assert: one node, its run's config written, its journals under aggregator/.
    assert served == {"run_dir": str(run_dir / "aggregator"), "transport": "dds"}
    assert "flddpg for robots [0, 1, 2]" in server.output()
    assert server.output().count("process started with pid") == 1
    assert yaml.safe_load((run_dir / CONFIG_YAML).read_text())["training"]["num_robots"] == 3
    assert (run_dir / "aggregator" / "rounds.csv").is_file()
    assert code == 0, server.tail()
    assert server.left_over() == []


# ------------------------------------------------------------------------------ ros2 run
def node_and_tool_executables() -> list[tuple[str, str, bool]]:
    """(package, executable, is a node) of every console script; a node's module is *_node."""
    return [
        (package, name, target.split(":")[0].endswith("_node"))
        for package in PACKAGES
        for name, target in sorted(console_scripts(package).items())
    ]


@pytest.mark.ros
def test_ros2_pkg_executables_lists_every_console_script(tmp_path):
    # Prepare
    ros2 = require_ros2()
    import subprocess

    # Execute
    listed = set()
    for package in PACKAGES:
        result = subprocess.run(
            [ros2, "pkg", "executables", package],
            capture_output=True, text=True, timeout=60, env=ros2_environment(tmp_path),
        )  # fmt: skip
        assert result.returncode == 0, result.stderr
        listed |= {tuple(line.split()) for line in result.stdout.splitlines()}

    # Assert
    assert listed == {(p, e) for p, e, _ in node_and_tool_executables()}


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.parametrize(
    ("package", "executable", "is_node"),
    node_and_tool_executables(),
    ids=[f"{p}/{e}" for p, e, _ in node_and_tool_executables()],
)
def test_ros2_run_starts_every_executable(
    package, executable, is_node, tmp_path, commands, make_node, rclpy_context
):
    # Prepare
    ros2 = require_ros2()
    env = ros2_environment(tmp_path)
    if not is_node:
        # Execute / Assert: a command-line tool answers --help.
        tool = Command([ros2, "run", package, executable, "--help"], tmp_path / "help.log", env)
        commands.append(tool)
        assert tool.wait(timeout_s=120) == 0, tool.tail()
        assert "usage:" in tool.output()
        assert tool.left_over() == []
        return
    from rclpy.executors import SingleThreadedExecutor

    name = f"probe_{executable}"
    observer = make_node("run_observer")
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(observer)
    lean = LEAN_NODES.get(executable)
    argv = [ros2, "run", package, executable, "--ros-args", "-r", f"__node:={name}"]
    argv += lean[0] if lean else []
    # In tmp_path: a node that writes where it is started (the recorder's file) leaves it there.
    node = Command(argv, tmp_path / f"{executable}.log", env, cwd=tmp_path)
    commands.append(node)

    # Execute: the node is up when it answers a parameter request (it spins only once built),
    # a lean node as LEAN_NODES says; then Ctrl-C, as in a terminal.
    node.wait_for(
        lambda: ("/", name) in _names_and_namespaces(observer), f"node /{name}", timeout_s=120
    )
    if lean:
        node.wait_for(lambda: lean[1](observer, node), f"/{name} built", timeout_s=120)
    else:
        answer = node_parameters(node, observer, executor, f"/{name}", ["use_sim_time"])
        assert answer == {"use_sim_time": False}
    executor.shutdown()
    code = stop(node, whole_session=True)

    # Assert: it stopped with exit code 0 and left nothing.
    assert code == 0, node.tail()
    assert node.left_over() == []


def _names_and_namespaces(node: Any) -> set[tuple[str, str]]:
    return {(namespace, name) for name, namespace in node.get_node_names_and_namespaces()}


LEAN_NODES: dict[str, tuple[list[str], Callable[[Any, Command], bool]]] = {
    # The lockstep hot path's nodes serve no parameter services; (their extra arguments, "it
    # is built": its start-up line, or what it creates last). They spin with the events
    # executor, whose SIGINT handler only asks the spin to stop, so even an early Ctrl-C ends
    # them cleanly.
    "sim_node": (
        ["-p", "num_robots:=1"],
        lambda observer, command: "1 robots in layout" in command.output(),
    ),
    "responder_node": (
        [],
        lambda observer, command: observer.count_subscribers("/robot_0/scan") == 1,
    ),
}


# ------------------------------------------------------------------------------ one node set
def command_line(argv: list[str]) -> tuple[str, str | None, dict[str, Any]]:
    """(executable path, namespace, parameters) of a node's command line as the node reads
    it: ``-p name:=value`` as YAML, ``--params-file`` files' ``/**`` parameters."""
    assert argv[1] == "--ros-args", argv
    namespace, parameters = None, {}
    for flag, value in zip(argv[2::2], argv[3::2], strict=True):
        if flag == "-r" and value.startswith("__ns:="):
            namespace = value.removeprefix("__ns:=")
        elif flag == "-p":
            name, _, text = value.partition(":=")
            parameters[name] = yaml.safe_load(text)
        elif flag == "--params-file":
            (scope, tree), *others = yaml.safe_load(Path(value).read_text()).items()
            assert (scope, others) == ("/**", []), value
            parameters.update(tree["ros__parameters"])
        else:
            raise AssertionError(f"unexpected {flag} {value} in {argv}")
    return argv[0], namespace, parameters


def launched_command_lines(
    launch_file: Path, arguments: dict[str, str]
) -> tuple[list[tuple[str, str | None, dict[str, Any]]], dict[str, str]]:
    """The command lines of the Node actions ``launch_file`` yields for ``arguments`` (its
    OpaqueFunctions expanded in a LaunchContext, nothing started), and the environment the
    nodes would inherit."""
    from launch import LaunchContext
    from launch.launch_description_sources import PythonLaunchDescriptionSource
    from launch.utilities import perform_substitutions
    from launch_ros.actions import Node

    saved = dict(os.environ)  # SetEnvironmentVariable writes os.environ
    context = LaunchContext()
    context.launch_configurations.update(arguments)
    try:
        source = PythonLaunchDescriptionSource(str(launch_file))
        pending = list(source.get_launch_description(context).entities)
        nodes = []
        while pending:
            entity = pending.pop(0)
            if isinstance(entity, Node):
                nodes.append(entity)
            else:
                pending[0:0] = entity.visit(context) or []
        lines = []
        for node in nodes:
            node._perform_substitutions(context)  # what Node.execute does before it starts
            ns = node.expanded_node_namespace
            context.extend_locals({"ros_specific_arguments": {"ns": f"__ns:={ns}"}})
            argv = [perform_substitutions(context, part) for part in node.cmd]
            lines.append(command_line(argv))
            for flag, value in itertools.pairwise(argv):
                if flag == "--params-file" and Path(value).name.startswith("launch_params_"):
                    Path(value).unlink()
        environment = dict(os.environ)  # what the nodes inherit
    finally:
        os.environ.clear()
        os.environ.update(saved)
        # The launch holds the run directory while it lives; this one ends here.
        claim = getattr(context.locals, "fl_swarm_run_claim", None)
        if claim is not None:
            claim.release()
    return lines, environment


def cli_command_lines(
    train: list[str], *, transport: str = "dds", swarm_key: Path | None = None
) -> tuple[list[tuple[str, str | None, dict[str, Any]]], list[dict[str, str]]]:
    """The command lines ``fl-swarm train`` (graph mode) starts its nodes with for the options
    ``train`` (``training.graph_specs`` with ``train_graph``'s defaults), and their extra
    environments."""
    args = cli.build_parser().parse_args(train)
    run = resolve_config(args)
    federated: dict[str, Any] = {"transport": transport}  # as train_graph passes them
    if swarm_key is not None:
        federated["swarm_key_file"] = str(swarm_key.resolve())
    step_timeout = inspect.signature(training.train_graph).parameters["step_timeout_s"].default
    specs = training.graph_specs(
        run, resume=False, step_timeout_s=step_timeout, federated_params=federated, agent_params={}
    )
    return [command_line(list(spec.argv)) for spec in specs], [dict(spec.env) for spec in specs]


@pytest.mark.parametrize("chunked", [False, True], ids=["defaults", "chunked-keyed"])
def test_sim_swarm_launch_starts_the_node_set_fl_swarm_train_starts(
    chunked, tmp_path, tiny_config, swarm_key
):
    # Prepare: one run, as launch arguments and as `fl-swarm train` options; the defaults
    # case leaves the config file (make_run.yaml) to both sides' defaults.
    require_launch_packages()
    launch_file = installed_launch_file("sim_swarm.launch.py")
    run_dir = tmp_path / "runs" / "same"
    arguments = {"run_dir": str(run_dir)}
    train = ["train", "--runs-dir", str(run_dir.parent), "--name", run_dir.name]
    if chunked:
        arguments.update(config=str(tiny_config), robots="3", strategy="seddpg", seed="5")
        arguments.update(episodes="4", steps="30", transport="chunked")
        arguments["swarm_key_file"] = str(swarm_key)
        train += ["--config", str(tiny_config), "--robots", "3", "--strategy", "seddpg"]
        train += ["--seed", "5", "--episodes", "4", "--steps", "30"]
    else:
        from ament_index_python.packages import get_package_share_directory

        make_run = Path(get_package_share_directory(BRINGUP)) / "config" / "make_run.yaml"
        train += ["--config", str(make_run)]

    # Execute
    launched, environment = launched_command_lines(launch_file, arguments)
    expected, environments = cli_command_lines(
        train, transport="chunked" if chunked else "dds", swarm_key=swarm_key if chunked else None
    )

    # Assert: the same executables, namespaces and parameters, in the same order, the same
    # environment for the nodes, and the run's config.yaml written as the CLI writes it.
    assert launched == expected
    assert [(Path(exe).name, ns) for exe, ns, _ in launched] == [
        ("sim_node", None),
        ("aggregator_node", None),
        *((("agent_node", f"/robot_{i}")) for i in range(3 if chunked else 4)),
    ]
    assert all(env.items() <= environment.items() for env in environments)
    assert dict(NODE_ENVIRONMENT).items() <= environment.items()
    saved = resolve_config(cli.build_parser().parse_args(train)).to_yaml()
    assert (run_dir / CONFIG_YAML).read_text() == saved


def test_aggregator_launch_starts_the_aggregator_fl_swarm_train_starts(
    tmp_path, tiny_config, swarm_key
):
    # Prepare
    require_launch_packages()
    launch_file = installed_launch_file("aggregator.launch.py")
    run_dir = tmp_path / "runs" / "server"
    arguments = {"config": str(tiny_config), "robots": "3", "strategy": "iddpg"}
    arguments.update(run_dir=str(run_dir), transport="chunked", swarm_key_file=str(swarm_key))
    train = ["train", "--config", str(tiny_config), "--robots", "3", "--strategy", "iddpg"]
    train += ["--runs-dir", str(run_dir.parent), "--name", run_dir.name]

    # Execute
    launched, _ = launched_command_lines(launch_file, arguments)
    expected, _ = cli_command_lines(train, transport="chunked", swarm_key=swarm_key)

    # Assert: the graph run's aggregator, alone.
    assert launched == [line for line in expected if Path(line[0]).name == "aggregator_node"]
    assert launched[0][2]["swarm_key_file"] == str(swarm_key)


def test_launch_files_document_what_they_start_and_describe_every_argument():
    # Each launch file's header says what it starts, its arguments and an example; each
    # argument it declares (its own and those of what it includes) has a description, a
    # default, and a line in the header (or the included file's).
    require_launch_packages()
    from launch.launch_description_sources import PythonLaunchDescriptionSource

    headers = {
        path.name: ast.get_docstring(ast.parse(path.read_text())) or ""
        for path in sorted((ROOT / BRINGUP / "launch").glob("*.launch.py"))
    }
    assert set(headers) >= {
        "sim_swarm.launch.py", "robot.launch.py", "camera.launch.py", "aggregator.launch.py",
    }  # fmt: skip
    for name, header in headers.items():
        assert "Arguments" in header and "ros2 launch fl_swarm_bringup" in header, name
        source = PythonLaunchDescriptionSource(str(installed_launch_file(name)))
        description = source.try_get_launch_description_without_context()
        own = {a.name for a in description.get_launch_arguments()}
        documented = header + "".join(
            text for other, text in headers.items() if other != name and other in header
        )
        for argument in description.get_launch_arguments(conditional_inclusion=True):
            assert argument.description and argument.default_value is not None, argument.name
            if argument.name in own:
                assert argument.name in documented, (name, argument.name)
