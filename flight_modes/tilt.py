"""propulsion = "tilt": the horizontal force realised by small attitude angles, no thrusters.

For vehicles without thrusters (and autopilot SITLs that do not simulate them): the same modes
and MPC, but the MPC's horizontal force becomes roll and pitch setpoints. With the altitude
loop holding the vertical thrust component at m*g, a tilt gives a horizontal force of
m*g*tan(tilt), so a force limit is a tilt limit.
"""

from __future__ import annotations

import math

from sensors.geometry import GRAVITY_MPS2


def force_to_attitude(
    force_xy_n: tuple[float, float], mass_kg: float, max_tilt_rad: float
) -> tuple[float, float]:
    """Roll and pitch (rad) that produce the horizontal force (N, heading frame: body FRD x, y
    of the level vehicle), its magnitude limited to the tilt max_tilt_rad (direction kept).

    Thrust along body -z with roll r and pitch p (ZYX) gives forward -T cos r sin p, right
    T sin r and up T cos r cos p = m g, hence p = -atan(fx / mg), r = atan(fy cos p / mg).
    """
    weight = mass_kg * GRAVITY_MPS2
    fx, fy = force_xy_n
    magnitude = math.hypot(fx, fy)
    limit = weight * math.tan(max_tilt_rad)
    if magnitude > limit:
        fx, fy = fx * limit / magnitude, fy * limit / magnitude
    pitch = -math.atan(fx / weight)
    roll = math.atan(fy * math.cos(pitch) / weight)
    return roll, pitch


def thrust_for_tilt(level_thrust: float, roll_rad: float, pitch_rad: float) -> float:
    """Scale the altitude loop's level thrust so the vertical component is kept when tilted."""
    return level_thrust / (math.cos(roll_rad) * math.cos(pitch_rad))
