"""The camera PC: the WhyCode localiser turning overhead-camera frames into robots' poses.

Starts ``whycode_localiser``'s ``localiser_node`` with the arena profile
(``config/arena_4x3.yaml``: the real 4 x 3 m arena, corner markers 1-4, robots 0-3 wearing
markers 5-8). It reads ``<camera_namespace>/image_raw`` and ``<camera_namespace>/camera_info``
(a calibrated camera driver started in that namespace, e.g. usb_cam's) and publishes each
robot's ``/robot_<i>/pose`` in the arena frame, ``/whycode/detections`` and ``/diagnostics``.
Start it before the robots: an agent without poses only sends zero commands.

Arguments:
  camera_namespace  where the camera driver publishes   (default /overhead_camera)
  params_file       the localiser's parameters    (default: the package's config/arena_4x3.yaml)
  use_sim_time      true with the simulator's camera      (default false)
  domain_id, discovery_range   see ros_network.launch.py (SUBNET on hardware)

Example:
  ros2 launch fl_swarm_bringup camera.launch.py camera_namespace:=/usb_cam discovery_range:=SUBNET
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue
from launch_ros.substitutions import FindPackageShare

from fl_swarm_msgs_py import topics


def generate_launch_description() -> LaunchDescription:
    share = FindPackageShare("fl_swarm_bringup")
    camera = LaunchConfiguration("camera_namespace")
    # The localiser reads fixed names (topics.CAMERA_IMAGE, CAMERA_INFO): remap their
    # namespace to the camera's.
    remappings = [
        (name, [camera, "/", name.rsplit("/", 1)[1]])
        for name in (topics.CAMERA_IMAGE, topics.CAMERA_INFO)
    ]
    return LaunchDescription(
        [
            IncludeLaunchDescription(
                PythonLaunchDescriptionSource(
                    PathJoinSubstitution([share, "launch", "ros_network.launch.py"])
                )
            ),
            DeclareLaunchArgument(
                "camera_namespace",
                default_value=topics.CAMERA_IMAGE.rsplit("/", 1)[0],
                description="namespace the camera driver publishes image_raw and camera_info in",
            ),
            DeclareLaunchArgument(
                "params_file",
                default_value=PathJoinSubstitution([share, "config", "arena_4x3.yaml"]),
                description="the localiser's parameters file (the arena profile)",
            ),
            DeclareLaunchArgument(
                "use_sim_time",
                default_value="false",
                choices=["true", "false"],
                description="true with the simulator's camera and /clock",
            ),
            Node(
                package="whycode_localiser",
                executable="localiser_node",
                parameters=[
                    LaunchConfiguration("params_file"),
                    {
                        "use_sim_time": ParameterValue(
                            LaunchConfiguration("use_sim_time"), value_type=bool
                        )
                    },
                ],
                remappings=remappings,
                output="screen",
            ),
        ]
    )
