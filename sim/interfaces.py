"""The seam between the simulated vehicle and whoever flies it (the mock autopilot).

The autopilot's outer loops (position/altitude hold, offboard setpoints) produce a
RotorCommand for the main rotors' fast inner loop; thrusters are commanded separately,
each in -1..1 (the same normalised value MAV_CMD_DO_SET_ACTUATOR or the thruster board
carries). The simulator answers with the truth.
"""

from __future__ import annotations

from dataclasses import dataclass

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class RotorCommand:
    """Attitude setpoint (rad, body FRD w.r.t. world NED); collective thrust (N, along -z body)."""

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    thrust_n: float


@dataclass(frozen=True)
class TruthState:
    """Ground truth of the simulated vehicle at time t (s). Vectors in world NED unless noted."""

    t: float
    position_ned: Vec3
    velocity_ned: Vec3
    attitude_rpy: Vec3  # roll, pitch, yaw (rad)
    rates_frd: Vec3  # body angular rates p, q, r (rad/s)
    thruster_forces_n: tuple[float, ...]  # actual force of each thruster, in config order
    tool_tip_ned: Vec3
    contact: bool
    contact_force_n: float
    contact_speed_mps: float  # tool-tip speed into the wall at the current contact (0 if none)
