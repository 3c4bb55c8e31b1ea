"""What the estimator publishes: plain frozen data for flight modes, the vision feed and logs.

Frames: body FRD for the wall as the LIDARs see it, world local NED for positions, the wall
frame and the relative yaw of sensors.geometry. Angles in rad; relative yaw is 0 when the
vehicle faces the wall squarely and positive when the wall normal points to the vehicle's
right (the vehicle must yaw right to face it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class WallEstimate:
    """The wall from one LIDAR cycle (sensors/wallfit.py).

    distance_m: perpendicular distance from the body origin to the wall; yaw_rad: relative
    yaw; normal_body: unit normal towards the wall, body FRD; sigma_m: the paper's fit quality
    (NaN without redundancy); tool_distance_m: from the tool tip to the wall along the normal;
    used: which sensors (configuration order) entered the fit; reason: why it is not valid.
    """

    t: float
    distance_m: float
    yaw_rad: float
    normal_body: Vec3
    sigma_m: float
    tool_distance_m: float
    used: tuple[bool, ...]
    valid: bool
    reason: str = ""


@dataclass(frozen=True)
class NwpsEstimate:
    """The fused near-wall pose at time t (s).

    wall_distance_m / wall_yaw_rad: body origin to wall and relative yaw (as WallEstimate);
    position_ned, velocity_ned: body origin in world NED (m, m/s) with covariance_ned (3x3,
    m^2); yaw_rad: the vehicle's heading in world NED; healthy: every source this estimate
    relies on is fresh; reset_counter: incremented when the filter restarts (a jump the
    autopilot must not smooth over); lidars_used: sensors in the last fit; source: the fusion.

    The wall edges (docs/estimator.md, "Wall edges"): wall_valid is false when the LIDARs have
    lost the wall (its end, an opening, a pillar, a recess: the beams left it or jumped to
    another surface), with wall_reason saying why; wall_distance_m is then the fusion's
    prediction from the UWB and the IMU, never the other surface's. along_wall_m: the body
    origin's along-wall coordinate (wall frame, + to the right facing the wall; UWB + IMU);
    along_limits_m: the along-wall range of the body origin that keeps every beam's footprint
    on the surveyed wall ((-inf, inf) without a survey); edge_side: +1 / -1 when beams on the
    right / left left the wall in the last cycle while others kept it, else 0.

    position_measured: the world position rests on a fix within its stale time (the UWB's, or
    the LIDARs' for fusion = "lidar"); false while it is dead reckoning alone.
    """

    t: float
    wall_distance_m: float
    wall_yaw_rad: float
    sigma_m: float
    position_ned: Vec3
    velocity_ned: Vec3
    covariance_ned: tuple[Vec3, Vec3, Vec3]
    yaw_rad: float
    healthy: bool
    reset_counter: int
    lidars_used: tuple[bool, ...]
    source: str
    wall_valid: bool = True
    wall_reason: str = ""
    along_wall_m: float = math.nan
    along_limits_m: tuple[float, float] = (-math.inf, math.inf)
    edge_side: int = 0
    position_measured: bool = False
