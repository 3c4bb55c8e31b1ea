"""The geometry every package shares: standard gravity, the body-to-world rotation, angles,
and the one wall frame.

Frames as in DESIGN.md: body FRD, world NED; attitudes are Z-Y-X Euler angles (rad), roll,
pitch, yaw of the body w.r.t. NED. Pure functions, NumPy only for the 3x3 matrices.

The wall frame (the estimator, the flight modes, the MPC and the simulator all use this one):
- x along the wall normal n, from the vehicle towards the wall; y along the wall, to the right
  when facing it (n turned 90 deg clockwise seen from above); z down. In world NED its rows
  are sensors.fusion.WallPose.to_wall_frame.
- The distance D > 0 from the body origin to the wall along n (n . p = D on the wall, in the
  body frame). It falls as the vehicle moves towards the wall: dD/dt = -v_x.
- The relative yaw psi (rad; NwpsEstimate.wall_yaw_rad, MpcState.relative_yaw_rad) is the
  bearing of n from body x, positive clockwise seen from above: n = (cos psi, sin psi, 0) in
  the body frame, and the vehicle faces the wall squarely after yawing right by psi (psi = 0:
  it faces it now). Body (x, y) vectors map into the wall frame by [[c, s], [-s, c]], c, s =
  cos psi, sin psi (mpc.model.rotation).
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
