"""A mock ArduCopter (4.x) speaking MAVLink 2 on loopback UDP: MockPx4's vehicle, estimator and
flight cascade behind ArduPilot's identity, modes and rules, as a companion meets them.

Where a behaviour comes from (ArduPilot 4.x sources, read through the project's search, and
sitl_configs/ardupilot_nwps.parm):
- HEARTBEAT: MAV_AUTOPILOT_ARDUPILOTMEGA, custom_mode = the mode number of ArduCopter/mode.h
  (STABILIZE 0, ALT_HOLD 2, GUIDED 4, LOITER 5, LAND 9, GUIDED_NOGPS 20); DO_SET_MODE takes it in
  param2 and answers MAV_RESULT_FAILED when the mode refuses to start.
- GUIDED_NOGPS flies SET_ATTITUDE_TARGET. Thrust is thrust (0..1, hover MOT_THST_HOVER) with
  GUID_OPTIONS bit 3, else a climb rate (0.5 = hold). With no setpoint for GUID_TIMEOUT it levels
  and holds its altitude but stays in GUIDED_NOGPS (ArduCopter/mode_guided.cpp,
  angle_control_run: roll, pitch and climb rate go to zero on the attitude timeout).
- External navigation (VISO_TYPE > 0, EK3_SRC1_POSXY = 6): VISION_POSITION_ESTIMATE, whose
  roll/pitch/yaw ArduPilot turns into an attitude quaternion (GCS_Common.cpp,
  handle_common_vision_position_estimate_data), so NaN angles are dropped here; ODOMETRY only
  with frame_id MAV_FRAME_LOCAL_FRD and child_frame_id MAV_FRAME_BODY_FRD (handle_odometry).
  One scalar position error per message: cbrt(var_x^2 + var_y^2 + var_z^2), floored at
  VISO_POS_M_NSE (GCS_Common.cpp, AP_VisualOdom_MAV.cpp); the angle error likewise. A NaN in
  either (when covariance[0] is finite) is an internal error there (constrain_float's
  constraining_nan, which blocks arming): dropped and counted here.
- No GNSS: the EKF has no local position until SET_GPS_GLOBAL_ORIGIN sets its origin; it
  answers with GPS_GLOBAL_ORIGIN once, and ignores later origins (GCS_MAVLINK::set_ekf_origin).
- RC_CHANNELS_OVERRIDE only from system id SYSID_MYGCS; channels 1-8: UINT16_MAX leaves a
  channel alone, 0 releases it; channels 9-18: 0 and UINT16_MAX leave it alone, UINT16_MAX - 1
  releases it (GCS_MAVLINK::handle_rc_channels_override). Each override expires after
  RC_OVERRIDE_TIME s; the receiver's value takes over again.
- Thrusters on SERVO9-12 in [[vehicle.thrusters]] order, driven by the Lua script
  sitl_configs/scripts/nwps_thrusters.lua (SCR_ENABLE 1, SERVOn_FUNCTION Script 1..4 = 94..97):
  it takes MAV_CMD_DO_SET_ACTUATOR params 1-4 (blocked from ArduPilot: no COMMAND_ACK) and holds
  each output for 200 ms (SRV_Channels:set_output_pwm_chan_timeout); then trim (stopped). In
  GUIDED_NOGPS 1.5 s after the last command it switches to LOITER (ALT_HOLD without position).
  Measured on ArduCopter 4.7.0-dev SITL (tests/test_ardupilot_sitl.py).
- The accelerometer: SCALED_IMU (IMU 0), AP_InertialSensor's low-passed get_accel() in mG
  (accel * 1000 / GRAVITY_MSS, cast to int16), gyro in mrad/s, time_boot_ms
  (GCS_MAVLINK::send_scaled_imu). It is in no SRn_ stream group (RAW_SENS holds RAW_IMU and
  SCALED_IMU2/3: ArduCopter/GCS_Mavlink.cpp), so it comes only when SET_MESSAGE_INTERVAL asks.
  HIGHRES_IMU (boards with more than 1 MB of flash only) is not modelled.

GUIDED_NOGPS is accepted as ArduCopter 4.7 accepts it (measured on its SITL): disarmed, on the
ground, without a vision fix or the origin. Disarmed or landed it only holds; that the
companion does not ask for it on the ground is the companion's own guard (flight_modes:
"refused, not flying"), not the autopilot's. Take-off is ArduCopter's "user takeoff":
NAV_TAKEOFF in LOITER, param7 m above home, then LOITER holds.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Mapping
from enum import Enum

from pymavlink.dialects.v20 import common as mavlink

from sensors.geometry import GRAVITY_MPS2
from sim.interfaces import RotorCommand
from sim.mocks.control import AttitudeSetpoint, _setpoint
from sim.mocks.estimation import IMU_NOISE_MPS2, IMU_SAMPLE_S
from sim.mocks.link import ACCEPTED, SYSID
from sim.mocks.parameters import DEFAULT_PARAMS as PX4_PARAMS
from sim.mocks.px4 import MockPx4, for_vehicle, serve
from sim.mocks.px4_modes import Px4Mode
from sim.mocks.telemetry import DEFAULT_RATES_HZ as PX4_RATES_HZ
from sim.physics.vehicle import VehicleSim

FAILED = mavlink.MAV_RESULT_FAILED
RC_UNSET, RC_RELEASE_HIGH = 65535, 65534
SCRIPT_FUNCTION_FIRST = 94  # SERVOn_FUNCTION Script 1 (.. Script 16 = 109)
THRUSTER_SERVO_FIRST = 9  # SERVO9.. carry [[vehicle.thrusters]] in order
THRUSTER_SCRIPT_TIMEOUT_S = 0.2  # nwps_thrusters.lua's TIMEOUT_MS
THRUSTER_SCRIPT_COMPANION_S = 1.5  # its COMPANION_TIMEOUT_MS
GUID_OPTIONS_THRUST = 8  # bit 3: SET_ATTITUDE_TARGET thrust is thrust, not a climb rate

# ArduCopter's defaults (4.6) for what the mock models, except MOT_THST_HOVER: the simulated
# vehicles hover at half thrust (ArduCopter starts at 0.35 and learns it, MOT_HOVER_LEARN).
ARDUPILOT_PARAMS: dict[str, int | float] = {
    "SYSID_THISMAV": 1,
    "SYSID_MYGCS": 255,  # RC_CHANNELS_OVERRIDE is taken from this system id only
    "RC_OVERRIDE_TIME": 3.0,  # s an override holds without a new one
    "RC_FS_TIMEOUT": 1.0,  # s without the receiver's pulses: RC lost (radio failsafe)
    "GUID_TIMEOUT": 3.0,  # s without SET_ATTITUDE_TARGET: level and hold altitude
    "GUID_OPTIONS": 0,
    "SCR_ENABLE": 0,  # 1: the thruster script runs (it needs the script in APM/scripts)
    "VISO_TYPE": 0,  # 0 none: external vision ignored
    "VISO_POS_M_NSE": 0.2,  # m, floor of the position error
    "VISO_DELAY_MS": 10,  # accepted, not modelled
    "EK3_SRC1_POSXY": 3,  # 3 GPS, 6 external nav
    "EK3_SRC1_POSZ": 1,  # 1 baro, 2 rangefinder, 6 external nav
    "EK3_SRC1_YAW": 1,  # accepted; attitude is the truth's
    "MOT_THST_HOVER": 0.5,
    "ANGLE_MAX": 3000,  # cdeg
    "LAND_SPEED": 50,  # cm/s
    "DISARM_DELAY": 10,  # s landed before the automatic disarm
    "RCMAP_ROLL": 1,
    "RCMAP_PITCH": 2,
    "RCMAP_THROTTLE": 3,
    "RCMAP_YAW": 4,
    **{f"SERVO{n}_FUNCTION": 0 for n in range(THRUSTER_SERVO_FIRST, THRUSTER_SERVO_FIRST + 8)},
}

# PX4-named behaviour settings of MockPx4's cascade -> (ArduPilot parameter, scale). The rest
# (the cascade's gains) are the mock's own, not ArduPilot's PSC_* controllers.
FROM_ARDUPILOT = {
    "MPC_THR_HOVER": ("MOT_THST_HOVER", 1.0),
    "MPC_TILTMAX_AIR": ("ANGLE_MAX", 0.01),
    "MPC_LAND_SPEED": ("LAND_SPEED", 0.01),
    "COM_DISARM_LAND": ("DISARM_DELAY", 1.0),
    "EKF2_EVP_NOISE": ("VISO_POS_M_NSE", 1.0),
    "RC_MAP_ROLL": ("RCMAP_ROLL", 1),
    "RC_MAP_PITCH": ("RCMAP_PITCH", 1),
    "RC_MAP_THROTTLE": ("RCMAP_THROTTLE", 1),
    "RC_MAP_YAW": ("RCMAP_YAW", 1),
}

# PX4's streams and rates, but the IMU is SCALED_IMU, off until asked for (0 Hz).
ARDUPILOT_RATES_HZ = {name: hz for name, hz in PX4_RATES_HZ.items() if name != "HIGHRES_IMU"}
ARDUPILOT_RATES_HZ["SCALED_IMU"] = 0.0
# SCALED_IMU is the accelerometer after INS_ACCEL_FILTER (20 Hz by default, a 2-pole
# Butterworth, whose noise bandwidth is fc * (pi/4) / sin(pi/4) = 22 Hz). The IMU's white
# noise (variance IMU_NOISE_MPS2^2 spread over 0..1/(2 dt), dt = 2 ms) in that band: 0.03 m/s^2
# per message, about 3 mG; the int16 mG cast adds up to 1 mG.
INS_ACCEL_FILTER_HZ = 20.0
SCALED_IMU_NOISE_MPS2 = IMU_NOISE_MPS2 * math.sqrt(
    2 * IMU_SAMPLE_S * INS_ACCEL_FILTER_HZ * (math.pi / 4) / math.sin(math.pi / 4)
)
INT16_MAX = 32767

CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)
FLIGHT_SW_VERSION = (4 << 24) | (6 << 16) | (0 << 8) | 255  # "4.6.0", official


class CopterMode(Enum):
    """An ArduCopter mode flown here: (mode number, the MockPx4 behaviour that flies it)."""

    STABILIZE = (0, Px4Mode.STABILIZED)
    ALT_HOLD = (2, Px4Mode.ALTCTL)
    LOITER = (5, Px4Mode.POSCTL)
    LAND = (9, Px4Mode.AUTO_LAND)
    GUIDED_NOGPS = (20, Px4Mode.OFFBOARD)

    @property
    def number(self) -> int:
        return self.value[0]

    @property
    def behaviour(self) -> Px4Mode:
        return self.value[1]

    @classmethod
    def from_number(cls, number: int) -> CopterMode | None:
        return next((m for m in cls if m.number == number), None)

    @classmethod
    def flying(cls, behaviour: Px4Mode) -> CopterMode:
        """The mode a behaviour belongs to; user take-off climbs in LOITER."""
        if behaviour in (Px4Mode.AUTO_TAKEOFF, Px4Mode.AUTO_LOITER):
            return cls.LOITER
        return next(m for m in cls if m.behaviour == behaviour)


class MockArduPilot(MockPx4):
    """An ArduCopter-flavoured MockPx4 (same constructor; ``params`` are ArduPilot names).

    Records, beside MockPx4's: ``rc_overrides`` (accepted RC_CHANNELS_OVERRIDE messages),
    ``script_commands`` (DO_SET_ACTUATOR taken by the thruster script), ``origin`` ((lat deg,
    lon deg, alt m) once set, else None). ``mode_name`` is the
    ArduCopter name of the mode flown.
    """

    DEFAULT_PARAMS = ARDUPILOT_PARAMS
    DEFAULT_RATES_HZ = ARDUPILOT_RATES_HZ
    ACCEL_NOISE_MPS2 = SCALED_IMU_NOISE_MPS2
    AUTOPILOT = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    CAPABILITIES = CAPABILITIES
    FLIGHT_SW_VERSION = FLIGHT_SW_VERSION

    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.origin: tuple[float, float, float] | None = None
        self.rc_overrides = 0
        self.script_commands = 0
        self._script: tuple[tuple[float, ...], float] | None = None  # commands, arrival
        self._overrides: dict[int, tuple[int, float]] = {}  # channel index -> (us, time)
        self._handlers["SET_GPS_GLOBAL_ORIGIN"] = self._on_set_gps_global_origin

    # --- identity and modes ---------------------------------------------------------------
    def _mode_label(self, mode: Px4Mode) -> str:
        return CopterMode.flying(mode).name

    def _custom_mode(self) -> int:
        return CopterMode.flying(self.mode).number

    def _decode_mode(self, param2: int, _param3: int) -> Px4Mode | None:
        mode = CopterMode.from_number(param2)
        return None if mode is None else mode.behaviour

    def _decode_custom_mode(self, custom_mode: int) -> Px4Mode | None:
        return self._decode_mode(custom_mode, 0)

    def _request_mode(self, mode: Px4Mode | None, now: float) -> int:
        if mode is None:
            return FAILED
        name = self._mode_label(mode)
        if mode == Px4Mode.POSCTL and not self.estimator.xy_valid:
            self._statustext(now, f"Flight mode change failed: {name} needs position")
            return FAILED
        self._set_mode(now, mode, "Commanded")
        return ACCEPTED

    # --- parameters -------------------------------------------------------------------------
    def _param(self, name: str) -> int | float:
        if name in FROM_ARDUPILOT:
            ardupilot, scale = FROM_ARDUPILOT[name]
            value = self.params[ardupilot]
            return value if scale == 1 else value * scale
        if name == "EKF2_EV_CTRL":  # which axes take external nav
            viso = int(self.params["VISO_TYPE"]) > 0
            xy = viso and int(self.params["EK3_SRC1_POSXY"]) == 6
            z = viso and int(self.params["EK3_SRC1_POSZ"]) == 6
            return int(xy) | (int(z) << 1)
        if name == "EKF2_HGT_REF":
            return {6: 3, 2: 2}.get(int(self.params["EK3_SRC1_POSZ"]), 0)
        return PX4_PARAMS[name]

    @staticmethod
    def _encode_int_param(value: int) -> float:
        return float(value)  # ArduPilot: PARAM_ENCODE_C_CAST

    @staticmethod
    def _decode_int_param(value: float) -> int:
        return round(value)

    # --- take-off ---------------------------------------------------------------------------
    def _cmd_takeoff(self, p: tuple[float, ...], now: float) -> int:
        """User take-off: armed, landed, in LOITER; param7 m above home."""
        if not self.armed or not self.landed or self.mode != Px4Mode.POSCTL:
            return FAILED
        climb = p[6] if math.isfinite(p[6]) and p[6] > 0 else 1.0
        self._set_mode(now, Px4Mode.AUTO_TAKEOFF, "Takeoff")
        self._takeoff_target[2] = self.home_ned[2] - climb
        return ACCEPTED

    def _takeoff_done(self, t: float) -> None:
        self._set_mode(t, Px4Mode.POSCTL, "Takeoff done")
        self._hold = self._takeoff_target.copy()

    # --- GUIDED_NOGPS -------------------------------------------------------------------------
    def _supervise_offboard(self, t: float, has_position: bool) -> None:
        """ArduCopter never leaves GUIDED_NOGPS by itself: a lost stream levels (_offboard).
        The thruster script does, THRUSTER_SCRIPT_COMPANION_S after the companion's last
        command: LOITER, or ALT_HOLD without a position."""
        if self._script is None or t - self._script[1] <= THRUSTER_SCRIPT_COMPANION_S:
            return
        self._script = None  # once per loss, as the script
        self._set_mode(t, Px4Mode.POSCTL if has_position else Px4Mode.ALTCTL, "companion lost")

    def _offboard(self, t: float) -> RotorCommand:
        sp = self._offboard_sp
        lost = t - self._sp_t > float(self.params["GUID_TIMEOUT"])
        if lost or not isinstance(sp, AttitudeSetpoint):  # level, hold the height, keep yaw
            if math.isnan(self._hold[2]):
                self._hold[2] = self.estimator.position[2]
            return self._cascade(_setpoint((math.nan, math.nan, self._hold[2]), yaw=self._yaw_sp))
        self._hold[2], self._yaw_sp = math.nan, sp.yaw
        if int(self.params["GUID_OPTIONS"]) & GUID_OPTIONS_THRUST:
            return super()._offboard(t)
        # The thrust field is a climb rate: 0 full descent, 0.5 hold, 1 full climb.
        climb = (2.0 * sp.thrust - 1.0) * float(self._param("MPC_Z_VEL_MAX_UP"))
        vertical = self._cascade(_setpoint(vel=(math.nan, math.nan, -climb), yaw=sp.yaw))
        boost = 1.0 / max(0.5, math.cos(sp.roll) * math.cos(sp.pitch))  # the tilt's lost lift
        return RotorCommand(sp.roll, sp.pitch, sp.yaw, vertical.thrust_n * boost)

    def _on_set_position_target_local_ned(self, msg, now: float) -> None:
        self.dropped["SET_POSITION_TARGET_LOCAL_NED outside GUIDED (not modelled)"] += 1

    # --- the estimator --------------------------------------------------------------------------
    def _on_set_gps_global_origin(self, msg, now: float) -> None:
        if msg.target_system not in (0, SYSID):
            return
        if self.origin is not None:
            return  # the EKF origin cannot move once set
        self.origin = (msg.latitude * 1e-7, msg.longitude * 1e-7, msg.altitude * 1e-3)
        self._statustext(now, "EKF3 IMU0 origin set")
        self._mav.gps_global_origin_send(msg.latitude, msg.longitude, msg.altitude, int(now * 1e6))

    def _on_vision_position_estimate(self, msg, now: float) -> None:
        if not all(math.isfinite(a) for a in (msg.roll, msg.pitch, msg.yaw)):
            self.dropped["VISION_POSITION_ESTIMATE angle not finite"] += 1
            return
        self._ardupilot_vision(now, (msg.x, msg.y, msg.z), msg.covariance, msg.reset_counter)

    def _on_odometry(self, msg, now: float) -> None:
        frames = (mavlink.MAV_FRAME_LOCAL_FRD, mavlink.MAV_FRAME_BODY_FRD)
        if (msg.frame_id, msg.child_frame_id) != frames:
            self.dropped["ODOMETRY frame (LOCAL_FRD / BODY_FRD only)"] += 1
            return
        if not all(math.isfinite(q) for q in msg.q):
            self.dropped["ODOMETRY quaternion not finite"] += 1
            return
        self._ardupilot_vision(now, (msg.x, msg.y, msg.z), msg.pose_covariance, msg.reset_counter)

    def _ardupilot_vision(self, now: float, xyz, covariance, reset_counter: int) -> None:
        if int(self.params["VISO_TYPE"]) == 0:
            self.dropped["vision with VISO_TYPE 0"] += 1
            return
        if self.origin is None:
            self.dropped["vision before the EKF origin"] += 1
            return
        error = 0.0
        if math.isfinite(covariance[0]):  # ArduPilot reduces position and angles alike
            error = math.cbrt(covariance[0] ** 2 + covariance[6] ** 2 + covariance[11] ** 2)
            angle = math.cbrt(covariance[15] ** 2 + covariance[18] ** 2 + covariance[20] ** 2)
            if math.isnan(error) or math.isnan(angle):
                self.dropped["vision covariance NaN (ArduPilot: constraining_nan error)"] += 1
                return
        error = max(error, float(self.params["VISO_POS_M_NSE"]))
        self._fuse_vision(now, xyz, [error**2] * 3, reset_counter)

    # --- the accelerometer ----------------------------------------------------------------------
    def _send_scaled_imu(self, now: float) -> None:
        """SCALED_IMU: the accelerometer in mG and the truth's rates in mrad/s (body FRD), cast
        to int16 as C does (towards zero); no compass, temperature 0."""

        def int16(value: float) -> int:
            return int(max(-INT16_MAX, min(INT16_MAX, value)))

        accel = [int16(a * 1000 / GRAVITY_MPS2) for a in self._accel_message_frd()]
        gyro = [int16(r * 1000) for r in self.truth.rates_frd]
        self._mav.scaled_imu_send(int(now * 1e3), *accel, *gyro, 0, 0, 0, 0)

    # --- RC and the thrusters -------------------------------------------------------------------
    def _on_rc_channels_override(self, msg, now: float) -> None:
        if not self._for_us(msg):
            return
        if msg.get_srcSystem() != int(self.params["SYSID_MYGCS"]):
            self.dropped["RC_CHANNELS_OVERRIDE not from SYSID_MYGCS"] += 1
            return
        self.rc_overrides += 1
        for i in range(18):
            value = getattr(msg, f"chan{i + 1}_raw")
            ignore = value == RC_UNSET or (i >= 8 and value == 0)
            release = (i < 8 and value == 0) or (i >= 8 and value == RC_RELEASE_HIGH)
            if release:
                self._overrides.pop(i, None)
            elif not ignore:
                self._overrides[i] = (value, now)

    def _override_fresh(self, stamped: float, t: float) -> bool:
        timeout = float(self.params["RC_OVERRIDE_TIME"])
        return timeout < 0 or t - stamped <= timeout  # negative: never expires

    def _rc_input(self, t: float) -> tuple[int, ...]:
        """The receiver's channels with the live overrides on top; () when neither is live."""
        timeout = float(self.params["RC_FS_TIMEOUT"])  # ArduPilot's, not PX4's COM_RC_LOSS_T
        receiver = self._rc if t - self._rc_t <= timeout else ()
        live = {
            i: v for i, (v, stamped) in self._overrides.items() if self._override_fresh(stamped, t)
        }
        if not receiver and not live:
            return ()
        channels = list(receiver) + [0] * (18 - len(receiver))
        for i, value in live.items():
            channels[i] = value
        return tuple(channels)

    def _command(self, msg, params: tuple[float, ...], now: float) -> None:
        """The thruster script blocks DO_SET_ACTUATOR from ArduPilot: it takes it, unanswered."""
        if msg.command != mavlink.MAV_CMD_DO_SET_ACTUATOR or not int(self.params["SCR_ENABLE"]):
            super()._command(msg, params, now)
            return
        if self._for_us(msg) and params[6] == 0:
            self._script = (params[:4], now)
            self.script_commands += 1

    def _cmd_set_actuator(self, _p: tuple[float, ...], _now: float) -> int:
        return mavlink.MAV_RESULT_UNSUPPORTED  # not an ArduPilot command: the script's only

    def _send_rc_channels(self, now: float) -> None:
        """ArduCopter 4.7 (measured): RC_CHANNELS go on with the last values when the
        receiver is lost; SYS_STATUS's RC receiver bit says it."""
        if self._rc:
            live = self._rc_input(now)
            channels = [c if c else 65535 for c in (live or self._rc)[:18]]
            channels += [65535] * (18 - len(channels))
            self._mav.rc_channels_send(int(now * 1e3), len(self._rc[:18]), *channels, 255)

    def _send_sys_status(self, now: float) -> None:
        rc = mavlink.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
        sensors = self._sys_status_sensors() | rc
        health = sensors if self._rc_input(now) else sensors & ~rc
        self._mav.sys_status_send(sensors, sensors, health, 200, 12400, -1, -1, 0, 0, 0, 0, 0, 0)

    def _thruster_outputs(self, t: float) -> list[float]:
        fresh = self._script is not None and t - self._script[1] <= THRUSTER_SCRIPT_TIMEOUT_S
        for k in range(len(self.thruster_commands)):
            function = int(self.params.get(f"SERVO{THRUSTER_SERVO_FIRST + k}_FUNCTION", 0))
            u = 0.0  # the trim
            command = self._script[0][k] if fresh else math.nan
            if function == SCRIPT_FUNCTION_FIRST + k and math.isfinite(command):
                u = max(-1.0, min(1.0, command))
            self.thruster_commands[k] = u
        return super()._thruster_outputs(t)


def ardupilot_for_vehicle(
    vehicle: VehicleSim,
    *,
    listen_port: int,
    companion_port: int | None = None,
    params: Mapping[str, float] | None = None,
    **kwargs,
) -> MockArduPilot:
    """A MockArduPilot flying a VehicleSim: mass, thruster count, dt and rest height from it."""
    return for_vehicle(
        vehicle,
        listen_port=listen_port,
        companion_port=companion_port,
        mock_class=MockArduPilot,
        params=params,
        **kwargs,
    )


def main(argv: list[str] | None = None) -> int:
    return serve(
        argv, prog="python -m sim.mocks.ardupilot", name="ArduCopter", make=ardupilot_for_vehicle
    )


if __name__ == "__main__":
    sys.exit(main())
