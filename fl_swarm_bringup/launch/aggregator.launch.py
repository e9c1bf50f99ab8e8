"""The training server alone: the aggregator node of a run, for robots started elsewhere.

Starts ``aggregator_node`` with the parameters ``fl-swarm train`` gives it (the learning tree
of ``config`` with the arguments given, as dotted overrides; its ledger, rounds and checkpoints
in ``<run_dir>/aggregator/``) and writes the run's ``config.yaml``. The agents it serves
(``robot.launch.py`` with ``mode:=train`` in their parameters file, or a simulated swarm) must
use the same learning configuration, transport and swarm key.

Arguments ('' = not given: the config file's value, or the learning default):
  config          learning YAML (default: the package's config/make_run.yaml; '' = defaults)
  robots          number of robots N the rounds wait for   (make_run.yaml: 4)
  strategy        iddpg, snddpg, seddpg or flddpg          (make_run.yaml: flddpg)
  run_dir         the run directory, new or empty (default: runs/<time>-<strategy>-s<seed>)
  transport       dds (default; simulation) or chunked (the Turtlebot2 profile's radio links)
  swarm_key_file  HMAC key file ('' = none; the Turtlebot2 profile uses /etc/fl_swarm/swarm.key)
  domain_id, discovery_range   see ros_network.launch.py (SUBNET to reach robots)

Example (the server of a Turtlebot2 swarm):
  ros2 launch fl_swarm_bringup aggregator.launch.py robots:=4 run_dir:=runs/hw-1 \\
    transport:=chunked swarm_key_file:=/etc/fl_swarm/swarm.key discovery_range:=SUBNET
"""

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare

RUN_ARGUMENTS = {
    "robots": "number of robots N the rounds wait for ('': the config file's)",
    "strategy": "iddpg, snddpg, seddpg or flddpg ('': the config file's)",
    "run_dir": "run directory, new or empty ('': runs/<time>-<strategy>-s<seed>)",
}


def aggregator_node(context: LaunchContext) -> list:
    from fl_swarm_bringup.launch_config import node_action, start_graph

    names = ("config", *RUN_ARGUMENTS, "transport", "swarm_key_file")
    launched, nodes = start_graph({name: context.launch_configurations[name] for name in names})
    context.extend_globals({"fl_swarm_run_claim": launched.claim})
    return [node_action(node) for node in nodes if node.executable == "aggregator_node"]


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
                description="learning YAML ('': the learning defaults)",
            ),
            *(
                DeclareLaunchArgument(name, default_value="", description=text)
                for name, text in RUN_ARGUMENTS.items()
            ),
            *federated_arguments(),
            OpaqueFunction(function=aggregator_node),
        ]
    )
