"""The ROS network every fl-swarm launch file starts its nodes on (included by the others).

Sets, for every node the including launch file starts:

- ``ROS_DOMAIN_ID`` from the argument ``domain_id`` (default: the environment's
  ``ROS_DOMAIN_ID``, else 0). Robots, camera PC and server of one swarm need the same id.
- ``ROS_AUTOMATIC_DISCOVERY_RANGE`` from ``discovery_range`` (default: the environment's
  value, else ``LOCALHOST``): with nothing set, traffic never leaves this machine (ROS' own
  default would be ``SUBNET``). On hardware, where the robots, the camera PC and the server
  talk over Wi-Fi, export ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` or pass
  ``discovery_range:=SUBNET``.

Arguments:
  domain_id        ROS domain of the nodes             (default: $ROS_DOMAIN_ID, else 0)
  discovery_range  LOCALHOST, SUBNET, SYSTEM_DEFAULT   (default: $ROS_AUTOMATIC_DISCOVERY_RANGE,
                   or OFF                               else LOCALHOST)

Example (alone it starts nothing; another launch file includes it):
  ros2 launch fl_swarm_bringup sim_swarm.launch.py domain_id:=42 discovery_range:=LOCALHOST
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.substitutions import EnvironmentVariable, LaunchConfiguration


def generate_launch_description() -> LaunchDescription:
    return LaunchDescription(
        [
            DeclareLaunchArgument(
                "domain_id",
                default_value=EnvironmentVariable("ROS_DOMAIN_ID", default_value="0"),
                description="ROS_DOMAIN_ID of every node (default: the environment's, else 0)",
            ),
            DeclareLaunchArgument(
                "discovery_range",
                default_value=EnvironmentVariable(
                    "ROS_AUTOMATIC_DISCOVERY_RANGE", default_value="LOCALHOST"
                ),
                choices=["LOCALHOST", "SUBNET", "SYSTEM_DEFAULT", "OFF"],
                description="ROS_AUTOMATIC_DISCOVERY_RANGE of every node (default: the "
                "environment's, else LOCALHOST: nothing leaves this machine)",
            ),
            SetEnvironmentVariable("ROS_DOMAIN_ID", LaunchConfiguration("domain_id")),
            SetEnvironmentVariable(
                "ROS_AUTOMATIC_DISCOVERY_RANGE", LaunchConfiguration("discovery_range")
            ),
        ]
    )
