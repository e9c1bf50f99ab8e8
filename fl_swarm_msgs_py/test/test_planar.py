import math

import numpy as np
import pytest

from fl_swarm_msgs_py.planar import quaternion_to_yaw, transmitted_yaw, yaw_to_quaternion


@pytest.mark.parametrize("yaw", np.linspace(-math.pi + 1e-9, math.pi, 37))
def test_yaw_survives_the_quaternion_round_trip(yaw):
    assert transmitted_yaw(yaw) == pytest.approx(yaw, abs=1e-12)
    x, y, z, w = yaw_to_quaternion(yaw)
    assert x == y == 0.0
    assert math.isclose(z * z + w * w, 1.0)


def test_tilt_does_not_change_the_yaw_reading():
    # A rotation of 0.7 rad about z followed by a small roll keeps yaw 0.7.
    roll = 0.05
    qz, qw = math.sin(0.35), math.cos(0.35)
    qx_roll, qw_roll = math.sin(roll / 2), math.cos(roll / 2)
    # q = q_yaw * q_roll
    w = qw * qw_roll
    x = qw * qx_roll
    y = qz * qx_roll
    z = qz * qw_roll
    assert quaternion_to_yaw(x, y, z, w) == pytest.approx(0.7, abs=1e-9)
