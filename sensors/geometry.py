"""The geometry every package shares: standard gravity, the body-to-world rotation, angles.

Frames as in DESIGN.md: body FRD, world NED; attitudes are Z-Y-X Euler angles (rad), roll,
pitch, yaw of the body w.r.t. NED. Pure functions, NumPy only for the 3x3 matrices.
"""

from __future__ import annotations

import math
from enum import StrEnum

import numpy as np

GRAVITY_MPS2 = 9.80665  # standard gravity: the accelerometer's unit g (mG on ArduPilot)


class Frame(StrEnum):
    """The frame a horizontal velocity request is given in (its text is the configuration's):
    body FRD x, y, or the wall frame (x along the wall normal, y along the wall)."""

    BODY = "body"
    WALL = "wall"


def wrap_angle(a):
    """An angle (rad, or an array of them) in [-pi, pi)."""
    return (a + math.pi) % (2 * math.pi) - math.pi


def rotation_from_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """Body FRD -> world NED rotation matrix (v_ned = R @ v_body) for Z-Y-X Euler angles."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def rpy_from_rotation(r: np.ndarray) -> tuple[float, float, float]:
    """The Z-Y-X Euler angles (rad) of a body FRD -> world NED rotation matrix."""
    return (
        math.atan2(r[2, 1], r[2, 2]),
        -math.asin(max(-1.0, min(1.0, r[2, 0]))),
        math.atan2(r[1, 0], r[0, 0]),
    )
