"""How 1080p camera frames cross DDS on one machine without being lost (pure, no rclpy).

Measured with Fast DDS 2.14 (the rmw_fastrtps_cpp wheels here), 30 Hz 1920×1080 mono8 Images
between two processes: with the defaults about half of the best-effort frames never arrive
(a 576 kB image already loses a third, a 480 kB one none): a frame travels as ~64 kB fragments
through the *writer's* shared-memory segment, 512 kB by default, and a frame whose fragments do
not fit is dropped whole. :data:`FRAMES_PROFILE` gives the writer a 16 MB segment and every
frame arrives; the reader's settings do not matter. It only takes effect with
:func:`frames_environment`: rmw_fastrtps swaps the XML's transports for its own under
``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``, and Fast DDS 2.x ignores
``FASTDDS_DEFAULT_PROFILES_FILE``; the profile itself keeps every socket on 127.0.0.1.
"""

from __future__ import annotations

from pathlib import Path

FRAMES_PROFILE = Path(__file__).with_name("fastdds_frames.xml")
"""Fast DDS XML profile: 16 MB shared-memory segment, UDP and discovery on 127.0.0.1 only."""


def frames_environment(profile: Path = FRAMES_PROFILE) -> dict[str, str]:
    """Environment for each process that publishes (or relays) camera frames on this machine.

    Start the camera driver or the sim node with it (its writer's segment is what counts); the
    localiser needs it too if its debug image is watched."""
    if not profile.is_file():
        raise FileNotFoundError(f"Fast DDS profile {profile} is missing")
    return {
        "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
        "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile),
        # The XML confines traffic to localhost; LOCALHOST would make rmw replace its transports.
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "SYSTEM_DEFAULT",
    }
