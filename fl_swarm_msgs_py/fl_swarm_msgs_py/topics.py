"""Every topic and service name fl-swarm uses, in one place.

Per-robot names are relative (``scan``, ``cmd_vel``): a node started in namespace ``/robot_3``
resolves them to ``/robot_3/scan``, and a remap fits any robot (a Kobuki base's velocity topic,
for instance). Swarm-wide names are absolute.
"""

from __future__ import annotations

# Per robot, relative to the robot's namespace.
SCAN = "scan"
"""sensor_msgs/LaserScan from the lidar (or the sim node)."""
POSE = "pose"
"""geometry_msgs/PoseStamped of the robot in frame ``ARENA_FRAME``."""
GOAL = "goal"
"""geometry_msgs/PoseStamped of the current navigation goal in frame ``ARENA_FRAME``."""
CMD_VEL = "cmd_vel"
"""geometry_msgs/Twist velocity command to the base."""
CMD_VEL_STAMPED = "cmd_vel_stamped"
"""geometry_msgs/TwistStamped answer to the sim node in lockstep mode: the command for the
observation whose ``scan`` stamp equals ``header.stamp`` (see ``fl_swarm_sim.sim_node``)."""
RESET_EPISODE = "reset_episode"
"""std_srvs/Trigger: end this robot's episode and start a new one (new start and goal)."""
GROUND_TRUTH_POSE = "ground_truth_pose"
"""geometry_msgs/PoseStamped of the robot's true pose, published by the sim node with its camera
(a debug topic: nothing drives on it; the localiser's ``pose`` is compared against it)."""

# Swarm-wide federated traffic (std_msgs/UInt8MultiArray carrying fl_swarm_msgs_py payloads).
MODEL_UPLOAD = "/fl_swarm/model_upload"
GLOBAL_MODEL = "/fl_swarm/global_model"
EXPERIENCE_UPLOAD = "/fl_swarm/experience_upload"
EXPERIENCE_DOWNLOAD = "/fl_swarm/experience_download"
ROUND_STATUS = "/fl_swarm/round_status"

# Simulation time and localisation.
CLOCK = "/clock"
"""rosgraph_msgs/Clock published by the sim node so every node can run on ``use_sim_time``."""
CAMERA_IMAGE = "/overhead_camera/image_raw"
"""sensor_msgs/Image of the overhead camera (the sim node's, with ``camera:=true``, or a driver)."""
CAMERA_INFO = "/overhead_camera/camera_info"
"""sensor_msgs/CameraInfo of the overhead camera, stamped like its image."""
MARKER_DETECTIONS = "/whycode/detections"
"""std_msgs/String (JSON) from the WhyCode localiser: every frame's detections, even when empty."""
LOCALISER_DEBUG_IMAGE = "~/debug_image"
"""sensor_msgs/Image bgr8 with the localiser's overlays (relative to the node's name)."""
LOCALISER_RECALIBRATE = "~/recalibrate"
"""std_srvs/Trigger: the localiser re-fixes the arena frame from the corner markers."""
DIAGNOSTICS = "/diagnostics"
"""diagnostic_msgs/DiagnosticArray, the ROS-wide diagnostics topic."""
TF = "/tf"
"""tf2_msgs/TFMessage: the localiser's ``ARENA_FRAME`` → robot marker transforms."""
MARKER_FRAME = "whycode_marker"
"""A robot's WhyCode marker frame under its namespace prefix, e.g. ``robot_0/whycode_marker``."""

ARENA_FRAME = "arena"
"""Frame id of poses and goals: the arena's floor frame, fixed by its four corner markers."""

ROBOT_NAMESPACE_PREFIX = "robot_"


def robot_namespace(robot_id: int) -> str:
    """The absolute namespace of robot ``robot_id``: ``/robot_<id>``."""
    if robot_id < 0:
        raise ValueError(f"robot id must be >= 0, got {robot_id}")
    return f"/{ROBOT_NAMESPACE_PREFIX}{robot_id}"


def robot_topic(robot_id: int, name: str) -> str:
    """The absolute name of a per-robot topic, e.g. ``robot_topic(2, SCAN) == '/robot_2/scan'``."""
    return f"{robot_namespace(robot_id)}/{name}"


def robot_download_topic(robot_id: int, name: str) -> str:
    """Robot ``robot_id``'s own copy of the swarm-wide download topic ``name`` for the chunked
    transport, e.g. ``robot_download_topic(2, GLOBAL_MODEL) == '/robot_2/fl_swarm/global_model'``.

    A chunk topic has one receiver (acks carry no receiver id), so the aggregator sends each
    robot its download on that robot's own topic."""
    if not name.startswith("/"):
        raise ValueError(f"{name!r} is not a swarm-wide (absolute) topic name")
    return f"{robot_namespace(robot_id)}{name}"


def chunks_topic(name: str) -> str:
    """Where :mod:`fl_swarm_msgs_py.transfer_ros` sends ``name``'s payloads as chunks."""
    return f"{name}/chunks"


def acks_topic(name: str) -> str:
    """Where the receiver of ``chunks_topic(name)`` acknowledges the chunks it holds."""
    return f"{name}/acks"
