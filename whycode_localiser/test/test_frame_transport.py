"""The camera-frames Fast DDS profile takes effect and keeps every socket on localhost."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from whycode_localiser.frame_transport import FRAMES_PROFILE, frames_environment

# A participant with an Image publisher reports its shared-memory segments and UDP sockets.
_PROBE = r"""
import json, os
import rclpy
from sensor_msgs.msg import Image
rclpy.init()
node = rclpy.create_node("frames_profile_probe")
node.create_publisher(Image, "/frames_profile_probe", 1)
segments = {line.split()[-1] for line in open("/proc/self/maps") if "/dev/shm/fastrtps_" in line}
inodes = set()
for fd in os.listdir("/proc/self/fd"):
    try:
        link = os.readlink(f"/proc/self/fd/{fd}")
    except OSError:  # the listing's own descriptor, closed by now
        continue
    if link.startswith("socket:["):
        inodes.add(int(link[8:-1]))
bound = []
for row in open("/proc/net/udp").read().splitlines()[1:]:
    f = row.split()
    if int(f[9]) in inodes:
        ip = ".".join(str(int(f[1][i:i + 2], 16)) for i in (6, 4, 2, 0))
        bound.append(ip)
print(json.dumps({"segments": [os.path.getsize(s) for s in segments], "udp": bound}))
node.destroy_node()
rclpy.shutdown()
"""


def _probe(env: dict[str, str]) -> dict[str, list]:
    out = subprocess.run(
        [sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True, timeout=60
    )
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_profile_is_localhost_only_with_a_16_mb_segment() -> None:
    root = ET.parse(FRAMES_PROFILE).getroot()
    ns = {"f": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    assert root.find(".//f:transport_descriptor[f:type='SHM']/f:segment_size", ns).text == str(
        16 * 1024 * 1024
    )
    assert [a.text for a in root.iterfind(".//f:interfaceWhiteList/f:address", ns)] == ["127.0.0.1"]
    env = frames_environment()
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(FRAMES_PROFILE)
    with pytest.raises(FileNotFoundError):
        frames_environment(FRAMES_PROFILE.with_name("missing.xml"))


@pytest.mark.ros
def test_a_participant_on_the_profile_gets_the_big_segment_and_binds_only_localhost() -> None:
    # Execute: the same probe on the session's isolated settings and on the profile.
    default = _probe(dict(os.environ))
    profiled = _probe({**os.environ, **frames_environment()})
    # Assert: the default writer segment is ~512 kB; the profile's 16 MB, sockets on 127.0.0.1.
    assert max(default["segments"]) < 1024 * 1024
    assert max(profiled["segments"]) >= 16 * 1024 * 1024
    assert profiled["udp"] and set(profiled["udp"]) == {"127.0.0.1"}
