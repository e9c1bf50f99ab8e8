"""A simulated swarm: the sim node, N agent nodes and the aggregator, training one run.

Starts the node set of ``fl-swarm train`` in graph mode (``fl_swarm_bringup.node_set``), with
the same executables and parameters: ``sim_node`` (lockstep pybullet arena),
``aggregator_node`` (the training server) and one ``agent_node`` per robot in ``/robot_<i>``.
The arguments are resolved as ``fl-swarm train`` resolves the options of the same names (the
config file, then the arguments given), and the run directory gets its ``config.yaml``. Each
agent writes its episodes and checkpoints to ``<run_dir>/robot_<i>/``, the aggregator its
ledger and rounds to ``<run_dir>/aggregator/``. The nodes keep running after the last episode
(each agent logs its final ``checkpoint``): stop them with Ctrl-C. ``fl-swarm train`` does the
same through its own supervisor and then also writes ``summary.json`` and the plots.

The nodes run on the ROS domain of ``domain_id`` (default: the environment's ``ROS_DOMAIN_ID``)
with discovery on this machine only unless ``discovery_range`` (or the environment) says
otherwise (included ``ros_network.launch.py``). Two runs on one domain would mix their
traffic: give each its own ``domain_id``.

Arguments ('' = not given: the config file's value, or the learning default):
  config          learning YAML with an optional ``sim:`` section
                  (default: the package's config/make_run.yaml, the scale of ``make run``;
                  config:='' for the learning defaults, the paper's scale)
  robots          number of robots N                       (make_run.yaml: 4)
  strategy        iddpg, snddpg, seddpg or flddpg          (make_run.yaml: flddpg)
  episodes        episodes per robot                       (make_run.yaml: 50)
  steps           steps per episode                        (make_run.yaml: 250)
  seed            seed of the run                          (default 0)
  run_dir         the run directory (default: runs/<time>-<strategy>-s<seed> under the
                  current directory, as ``fl-swarm train`` names it); must be new or empty
  transport       dds (default) or chunked, as ``fl-swarm train --transport``
  swarm_key_file  HMAC key file for every federated message ('' = none)
  domain_id, discovery_range   see ros_network.launch.py

Example:
  ros2 launch fl_swarm_bringup sim_swarm.launch.py robots:=2 strategy:=flddpg episodes:=10 \\
    run_dir:=runs/launch-demo
"""

from launch import LaunchContext, LaunchDescription
from launch.actions import (
    DeclareLaunchArgument,
    IncludeLaunchDescription,
    LogInfo,
    OpaqueFunction,
    SetEnvironmentVariable,
)
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare

RUN_ARGUMENTS = {
    "robots": "number of robots N ('': the config file's)",
    "strategy": "iddpg, snddpg, seddpg or flddpg ('': the config file's)",
    "episodes": "episodes per robot ('': the config file's)",
    "steps": "steps per episode ('': the config file's)",
    "seed": "seed of the run ('': the config file's, default 0)",
    "run_dir": "run directory, new or empty ('': runs/<time>-<strategy>-s<seed>)",
}


def swarm_nodes(context: LaunchContext) -> list:
    from fl_swarm_bringup.launch_config import node_action, start_graph
    from fl_swarm_bringup.node_set import NODE_ENVIRONMENT

    names = ("config", *RUN_ARGUMENTS, "transport", "swarm_key_file")
    launched, nodes = start_graph({name: context.launch_configurations[name] for name in names})
    # The claim on the run directory lasts as long as this launch (as fl-swarm train's).
    context.extend_globals({"fl_swarm_run_claim": launched.claim})
    run = launched.run
    training = run.learning.training
    return [
        *(SetEnvironmentVariable(name, value) for name, value in NODE_ENVIRONMENT.items()),
        LogInfo(
            msg=f"training {run.learning.federated.strategy} with {training.num_robots} robots "
            f"x {training.episodes} episodes <= {training.steps_per_episode} steps "
            f"-> {run.run_dir}"
        ),
        *(node_action(node) for node in nodes),
    ]


def generate_launch_description() -> LaunchDescription:
    from fl_swarm_bringup.launch_config import federated_arguments

    share = FindPackageShare("fl_swarm_bringup")
    return LaunchDescription(
        [
            IncludeLaunchDescription(
                PythonLaunchDescriptionSource(
                    PathJoinSubstitution([share, "launch", "ros_network.launch.py"])
                )
            ),
            DeclareLaunchArgument(
                "config",
                default_value=PathJoinSubstitution([share, "config", "make_run.yaml"]),
                description="learning YAML with an optional 'sim:' section ('': the learning "
                "defaults, the paper's scale)",
            ),
            *(
                DeclareLaunchArgument(name, default_value="", description=text)
                for name, text in RUN_ARGUMENTS.items()
            ),
            *federated_arguments(),
            OpaqueFunction(function=swarm_nodes),
        ]
    )
