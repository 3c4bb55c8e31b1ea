"""The companion's own configuration sections, validated with sensors.config.Section:
[link] (the autopilot connection and loop timing) and [log]; and the autopilot flavours.

A flavour is what differs between PX4 and ArduPilot for the companion's mode logic: the mode
names and numbers, the mode the horizontal modes fly in, and the modes assumed or fallen back
to; and the message that carries the accelerometer. How each one enters that mode, its
vision message and its thruster output live in the link (companion/link.py) and the outputs
(companion/outputs.py).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass

from companion import ardupilot, px4
from sensors.config import Section, read_settings, setting
from sensors.geometry import GRAVITY_MPS2


@dataclass(frozen=True)
class Flavour:
    name: str
    modes: Mapping[str, tuple[int, int]]  # name -> DO_SET_MODE (param2, param3)
    mode_name: Callable[[int], str]  # HEARTBEAT.custom_mode -> name, "UNKNOWN" if not listed
    offboard_mode: str  # where the horizontal modes fly (attitude setpoints from us)
    pilot_mode: str  # assumed to be the pilot's until the autopilot reports one
    fallback_mode: str  # handed back to when the pilot's mode is refused (it needs a position)
    position_modes: frozenset[str]  # modes that fly on a position estimate (ours, without GNSS)
    # Its failsafe when that estimate goes is a descent (PX4), so a companion that exits
    # hands the fallback over at once; ArduCopter's (FS_EKF_ACTION 2, ardupilot_nwps.parm) is
    # ALT_HOLD itself, and GUIDED_NOGPS -> ALT_HOLD from an active companion pitched a real
    # ArduCopter 4.7 10 degrees and drifted it 3.5 m, where GUIDED_NOGPS -> LOITER moved it
    # 0.06 m (SITL, measured): there the pilot's mode is handed back.
    position_loss_descends: bool
    # The autopilot's automatic modes that hold a position (PX4's Hold after an auto take-off):
    # without GNSS they are handed back as pilot_mode, the pilot's own position mode, which
    # falls to Altitude when our vision stops (COM_POSCTL_NAVL 0) where Hold descends blind.
    auto_position_modes: frozenset[str]
    imu_message: str  # the accelerometer's message: xacc, yacc, zacc in body FRD
    imu_message_id: int
    accel_to_mps2: float  # its unit in m/s^2
    # The rate the accelerometer is asked for; the link averages what arrives over each
    # ACCEL_WINDOW_S (sensors/readings.py). On the real PX4 v1.16 SIH in flight, HIGHRES_IMU's
    # noise is the same per message at 50 and 250 Hz (0.35 / 1.15 / 0.97 m/s^2 on body x / y /
    # z, lag-1 correlation 0.47 at 250 Hz), so 20 ms means of the 250 Hz stream carry 0.58 of
    # it, and the estimator's along-wall velocity error fell from 0.17 to 0.10-0.12 m/s
    # (docs/px4_sih.md). ArduPilot's SCALED_IMU: its 50 Hz (250 Hz not measured).
    imu_rate_hz: float


FLAVOURS: dict[str, Flavour] = {
    "px4": Flavour(
        "px4",
        px4.PX4_MODES,
        px4.mode_name,
        "OFFBOARD",
        "POSCTL",
        "ALTCTL",
        position_modes=frozenset({"POSCTL", "HOLD", "OFFBOARD", "TAKEOFF"}),
        position_loss_descends=True,
        auto_position_modes=frozenset({"HOLD", "TAKEOFF"}),
        imu_message="HIGHRES_IMU",  # float m/s^2, minus the EKF's bias estimate
        imu_message_id=105,
        accel_to_mps2=1.0,
        imu_rate_hz=250.0,
    ),
    "ardupilot": Flavour(
        "ardupilot",
        ardupilot.COPTER_MODES,
        ardupilot.mode_name,
        "GUIDED_NOGPS",  # SET_ATTITUDE_TARGET without a position controller
        "LOITER",
        "ALT_HOLD",
        position_modes=frozenset({"LOITER", "POSHOLD", "GUIDED", "GUIDED_NOGPS", "BRAKE"}),
        position_loss_descends=False,
        auto_position_modes=frozenset(),  # LOITER is the pilot's; FS_EKF_ACTION is ALT_HOLD
        imu_message="SCALED_IMU",  # int16 mG (HIGHRES_IMU only on boards with > 1 MB flash)
        imu_message_id=26,
        accel_to_mps2=GRAVITY_MPS2 / 1000,  # mG; ArduPilot's GRAVITY_MSS is the same
        imu_rate_hz=50.0,
    ),
}


@dataclass(frozen=True)
class LinkSettings:
    url: str = setting(
        "serial:///dev/ttyAMA0:921600",
        help="MAVSDK connection URL (udpout://, udpin://, tcpout://, serial://); "
        "a real vehicle: the autopilot's TELEM port",
    )
    autopilot: str = setting(
        "px4", choices=tuple(FLAVOURS), help="the autopilot flavour ([ArduPilot](ardupilot.md))"
    )
    # On ArduPilot the companion is a component of that system (MAV_COMP_ID_ONBOARD_COMPUTER,
    # 191), not a ground station: ArduPilot's GCS failsafe and MAV_GCS_SYSID (SYSID_MYGCS
    # before 4.7) stay the real ground station's.
    autopilot_system_id: int = setting(
        1,
        min=1,
        help="the autopilot's system id (MAV_SYS_ID, SYSID_THISMAV), 1..255; "
        "on ArduPilot the companion is its component 191, not a ground station",
    )
    connect_timeout_s: float = setting(
        10.0, unit="s", positive=True, help="wait for the autopilot's first HEARTBEAT"
    )
    heartbeat_timeout_s: float = setting(
        3.0, unit="s", positive=True, help="no HEARTBEAT for this long = link lost (thrusters zero)"
    )
    control_rate_hz: float = setting(
        50.0, unit="Hz", min=5.0, max=200.0, help="control ticks; the vision feed's rate"
    )
    poll_period_s: float = setting(
        0.002,
        unit="s",
        min=0.0005,
        max=0.02,
        help="LIDAR UART polling; sets the frame-to-command latency floor",
    )
    telemetry_rate_hz: float = setting(
        10.0,
        unit="Hz",
        min=0.5,
        max=50.0,
        help="DISTANCE_SENSOR x4 and NAMED_VALUE_FLOAT to the ground station",
    )
    # The EKF origin (lat deg, lon deg, alt m AMSL) sent with SET_GPS_GLOBAL_ORIGIN: without
    # GNSS neither autopilot has a global position until it is set (ArduPilot: no local
    # position either; PX4: no Hold, no arming), and they take the compass declination from
    # it, so it is the site's real location. ArduPilot: required; PX4: when it has no GNSS.
    ekf_origin: tuple[float, float, float] | None = None  # [lat_deg, lon_deg, alt_m]: below

    @property
    def flavour(self) -> Flavour:
        return FLAVOURS[self.autopilot]


def read_link_settings(s: Section) -> LinkSettings:
    """Validate a [link] table; problems go to the section's list (keys named)."""
    settings = read_settings(s, LinkSettings, ekf_origin=None)
    if settings.autopilot_system_id > 255:
        s.fail(
            "autopilot_system_id",
            f"expected a MAVLink system id 1..255, got {settings.autopilot_system_id}",
        )
    origin = _ekf_origin(s, settings.autopilot)
    s.finish()
    return dataclasses.replace(settings, ekf_origin=origin)


def _ekf_origin(s: Section, autopilot: str) -> tuple[float, float, float] | None:
    """ArduPilot must have it; PX4 needs it without GNSS (its Hold and arming want a global
    position), and with GNSS it must not be given (GNSS sets it)."""
    if autopilot != "ardupilot" and not s.has("ekf_origin"):
        return None
    origin = s.vector("ekf_origin")
    finite = all(math.isfinite(v) for v in origin)  # else vector() has said so
    if finite and not (-90 <= origin[0] <= 90 and -180 <= origin[1] <= 180):
        s.fail("ekf_origin", f"expected [lat_deg, lon_deg, alt_m], got {list(origin)}")
    return origin
