"""Differential-drive kinematics of the Turtlebot3 Burger, vectorised over robots.

The base is a unicycle: the wheel controllers track a commanded forward speed ``v`` [m/s] and
turn rate ``ω`` [rad/s]; both are clamped to the hardware limits and reach their targets no faster
than the acceleration limits allow. A physics step integrates the unicycle exactly along its arc
(constant ``v`` and ``ω`` over the step), so the result does not depend on the heading error a
forward-Euler step would add.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]

BURGER_RADIUS_M = 0.105
"""Turtlebot3 Burger footprint radius [m] (ROBOTIS e-manual: 138 x 178 mm base, wheels inside)."""
BURGER_HEIGHT_M = 0.192
"""Burger height [m], to the top of the LDS-01."""
BURGER_MAX_LINEAR_MPS = 0.22
BURGER_MAX_ANGULAR_RPS = 2.84
BURGER_LIDAR_OFFSET_M = (-0.032, 0.0, 0.172)
"""``base_scan`` relative to ``base_footprint`` in the Burger URDF [m]: x forward, y left, z up."""


@dataclass(frozen=True)
class DiffDriveLimits:
    """Velocity and acceleration limits of one differential-drive base."""

    max_linear: float = BURGER_MAX_LINEAR_MPS
    """Largest |v| the base executes [m/s]; larger commands are clamped."""
    max_angular: float = BURGER_MAX_ANGULAR_RPS
    """Largest |ω| the base executes [rad/s]."""
    linear_accel: float = 2.5
    """Largest |dv/dt| [m/s²] (the Burger's nav2 ``acc_lim_x``); ``inf`` = instantaneous."""
    angular_accel: float = 3.2
    """Largest |dω/dt| [rad/s²] (the Burger's nav2 ``acc_lim_theta``); ``inf`` = instantaneous."""

    def __post_init__(self) -> None:
        for name in ("max_linear", "max_angular", "linear_accel", "angular_accel"):
            value = getattr(self, name)
            if not value > 0.0:
                raise ValueError(f"DiffDriveLimits.{name} must be > 0, got {value}")


def clamp_commands(commands: FloatArray, limits: DiffDriveLimits) -> FloatArray:
    """(N, 2) ``[v m/s, ω rad/s]`` commands clamped to the hardware limits (NaN becomes 0)."""
    out = np.nan_to_num(np.asarray(commands, dtype=np.float64), nan=0.0)
    out[:, 0] = np.clip(out[:, 0], -limits.max_linear, limits.max_linear)
    out[:, 1] = np.clip(out[:, 1], -limits.max_angular, limits.max_angular)
    return out


def accelerate(
    velocity: FloatArray, target: FloatArray, limits: DiffDriveLimits, dt: float
) -> FloatArray:
    """(N, 2) velocities after ``dt`` [s] of moving towards ``target`` within the accel limits."""
    max_step = np.array([limits.linear_accel * dt, limits.angular_accel * dt])
    return velocity + np.clip(target - velocity, -max_step, max_step)


def integrate_unicycle(poses: FloatArray, velocity: FloatArray, dt: float) -> FloatArray:
    """(N, 3) poses ``[x m, y m, yaw rad]`` after driving ``velocity`` (N, 2) for ``dt`` [s].

    Exact for constant ``v`` and ``ω``: the robot follows a circular arc (a line when ω = 0).
    Yaw is wrapped to [-π, π).
    """
    v, w = velocity[:, 0], velocity[:, 1]
    dyaw = w * dt
    half = 0.5 * dyaw
    # Chord length of the arc: v·dt·sin(half)/half, → v·dt as ω → 0.
    small = np.abs(half) < 1e-9
    ratio = np.sin(half) / np.where(small, 1.0, half)
    ratio[small] = 1.0
    chord = v * dt * ratio
    mid = poses[:, 2] + half
    out = np.empty_like(poses)
    out[:, 0] = poses[:, 0] + chord * np.cos(mid)
    out[:, 1] = poses[:, 1] + chord * np.sin(mid)
    out[:, 2] = wrap_angle(poses[:, 2] + dyaw)
    return out


def wrap_angle(angle: FloatArray) -> FloatArray:
    """Angles [rad] wrapped to [-π, π)."""
    return (np.asarray(angle) + np.pi) % (2.0 * np.pi) - np.pi
