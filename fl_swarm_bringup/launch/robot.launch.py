"""One robot: the agent on a Turtlebot2 (Kobuki base, RPLidar A2), or against the simulator.

Starts ``agent_node`` in the robot's namespace with the Turtlebot2 profile
(``config/turtlebot2.yaml``: eval mode, free-running on the lidar's scans, the clamps, the
watchdog and the safety stop), its ``cmd_vel`` remapped to the Kobuki driver's
``commands/velocity``. Optionally the drivers in the same namespace, each only when its package
is in the ament index (asked for but missing: a warning, and the agent starts without it):
``kobuki_node``'s ``kobuki_ros_node`` (listens on ``<namespace>/commands/velocity``) and
``rplidar_ros``' ``rplidar_node`` (publishes ``<namespace>/scan``), with the settings of the
README's Turtlebot2 bring-up. The pose comes from the camera PC (``camera.launch.py``), the goal
from whoever publishes ``<namespace>/goal``.

The same file drives a simulated robot: with ``use_sim_time:=true`` against a free-running
``sim_node`` (``mode:=free_run``), which publishes the scan, pose, goal and ``/clock`` the
drivers and the localiser would.

Arguments:
  namespace       the robot's namespace, robot_<i>              (default robot_0)
  robot_id        its id ('' = the <i> of the namespace); the localiser publishes robot i's
                  pose on /robot_<i>/pose, so the two must agree
  use_sim_time    true against the simulator                    (default false)
  params_file     the agent's parameters      (default: the package's config/turtlebot2.yaml)
  policy          checkpoint directory to drive with    ('' = the profile's /etc/fl_swarm/policy)
  swarm_key_file  the swarm key       ('' = the profile's /etc/fl_swarm/swarm.key)
  kobuki          true: start the Kobuki driver too            (default false)
  kobuki_port     its serial device                            (default /dev/kobuki)
  rplidar         true: start the RPLidar driver too           (default false)
  lidar_port      its serial device                            (default /dev/ttyUSB0)
  lidar_baudrate  115200 for an A2M8, 256000 for an A2M12      (default 115200)
  domain_id, discovery_range   see ros_network.launch.py (SUBNET on hardware)

Example (robot 1 with both drivers, on the swarm's Wi-Fi):
  ros2 launch fl_swarm_bringup robot.launch.py namespace:=robot_1 kobuki:=true rplidar:=true \\
    policy:=/etc/fl_swarm/policy discovery_range:=SUBNET
"""

from launch import LaunchContext, LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription, OpaqueFunction
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.logging import get_logger
from launch.substitutions import PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare

ARGUMENTS = {
    "namespace": ("robot_0", "the robot's namespace, robot_<i>"),
    "robot_id": ("", "the robot's id ('': the <i> of namespace robot_<i>)"),
    "use_sim_time": ("false", "true against the simulator's /clock"),
    "policy": ("", "checkpoint directory to drive with ('': the parameters file's)"),
    "swarm_key_file": ("", "swarm key file ('': the parameters file's)"),
    "kobuki": ("false", "start the Kobuki driver (kobuki_node) too, if installed"),
    "kobuki_port": ("/dev/kobuki", "the Kobuki's serial device"),
    "rplidar": ("false", "start the RPLidar driver (rplidar_ros) too, if installed"),
    "lidar_port": ("/dev/ttyUSB0", "the RPLidar's serial device"),
    "lidar_baudrate": ("115200", "the RPLidar's baud rate (A2M8 115200, A2M12 256000)"),
}


def installed(package: str) -> bool:
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        get_package_prefix(package)
    except PackageNotFoundError:
        return False
    return True


def robot_nodes(context: LaunchContext) -> list:
    from launch_ros.actions import Node

    from fl_swarm_bringup.launch_config import (
        KOBUKI_VELOCITY,
        NODE_STOP_TIMEOUT_S,
        launch_bool,
        robot_identity,
        typed_parameters,
    )
    from fl_swarm_msgs_py import topics

    def value(name: str) -> str:
        return str(context.launch_configurations[name])

    namespace, robot_id = robot_identity(value("namespace"), value("robot_id"))
    overrides = {
        "robot_id": robot_id,
        "use_sim_time": launch_bool("use_sim_time", value("use_sim_time")),
        # '' keeps the parameters file's value (its placeholders are the hardware's paths).
        **{name: value(name) for name in ("policy", "swarm_key_file") if value(name)},
    }
    use_sim_time = overrides["use_sim_time"]
    actions = [
        Node(
            package="fl_swarm_agent",
            executable="agent_node",
            namespace=namespace,
            parameters=[value("params_file"), typed_parameters(overrides)],
            remappings=[(topics.CMD_VEL, KOBUKI_VELOCITY)],
            output="screen",
            sigterm_timeout=str(NODE_STOP_TIMEOUT_S),
        )
    ]
    drivers = {
        "kobuki": (
            "kobuki_node",
            "kobuki_ros_node",
            {"device_port": value("kobuki_port")},
            "kobuki_ros (https://github.com/kobuki-base/kobuki_ros)",
        ),
        "rplidar": (
            "rplidar_ros",
            "rplidar_node",
            {
                "serial_port": value("lidar_port"),
                "serial_baudrate": int(value("lidar_baudrate")),
                "angle_compensate": True,
                "scan_mode": "Boost",
                "frame_id": "laser",
            },
            "ros-jazzy-rplidar-ros",
        ),
    }
    for argument, (package, executable, parameters, source) in drivers.items():
        if not launch_bool(argument, value(argument)):
            continue
        if not installed(package):
            get_logger("robot.launch.py").warning(
                f"{argument}:=true but package {package} is not in the ament index "
                f"(AMENT_PREFIX_PATH): not starting its driver; install {source} and source its "
                "setup.bash"
            )
            continue
        actions.append(
            Node(
                package=package,
                executable=executable,
                namespace=namespace,
                parameters=[{**parameters, "use_sim_time": use_sim_time}],
                output="screen",
            )
        )
    return actions


def generate_launch_description() -> LaunchDescription:
    share = FindPackageShare("fl_swarm_bringup")
    return LaunchDescription(
        [
            IncludeLaunchDescription(
                PythonLaunchDescriptionSource(
                    PathJoinSubstitution([share, "launch", "ros_network.launch.py"])
                )
            ),
            DeclareLaunchArgument(
                "params_file",
                default_value=PathJoinSubstitution([share, "config", "turtlebot2.yaml"]),
                description="the agent's parameters file (the Turtlebot2 profile)",
            ),
            *(
                DeclareLaunchArgument(name, default_value=default, description=text)
                for name, (default, text) in ARGUMENTS.items()
            ),
            OpaqueFunction(function=robot_nodes),
        ]
    )
