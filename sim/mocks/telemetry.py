"""What the mock autopilot sends: its streams at their rates and the message intervals that change
them (SET_MESSAGE_INTERVAL, REQUEST_MESSAGE), HEARTBEAT, the attitude, position, altitude,
status, RC, truth (HIL_STATE_QUATERNION) and accelerometer (HIGHRES_IMU) messages,
AUTOPILOT_VERSION and HOME_POSITION.
"""

from __future__ import annotations

import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sensors.geometry import GRAVITY_MPS2, rotation_from_rpy
from sim.mocks.estimation import IMU_NOISE_MPS2, IMU_SAMPLE_S
from sim.mocks.link import (
    ACCEPTED,
    EARTH_RADIUS_M,
    REF_ALT_M,
    REF_LAT_DEG,
    REF_LON_DEG,
    UNSUPPORTED,
    _whole,
    euler_to_quaternion,
)
from sim.mocks.px4_modes import (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    Px4Mode,
)

# HIGHRES_IMU is PX4's vehicle_imu: the accelerometer integrated over IMU_INTEG_RATE's window
# (200 Hz: 5 ms), as delta velocity / dt, minus the EKF's bias estimate (streams/HIGHRES_IMU.hpp).
# The mean of 2.5 samples of white noise: 0.1 / sqrt(2.5) = 0.063 m/s^2 per message.
PX4_IMU_WINDOW_S = 0.005
HIGHRES_IMU_NOISE_MPS2 = IMU_NOISE_MPS2 * math.sqrt(IMU_SAMPLE_S / PX4_IMU_WINDOW_S)
# The real PX4 v1.16 SIH's HIGHRES_IMU at 50 Hz, white noise per message and body axis
# (python -m bench.px4_attitude_steps: accelerometer_noise_mps2): 6-18 times the mock's.
PX4_SIH_ACCEL_NOISE_MPS2 = (0.34, 1.15, 0.98)
# PX4's HIGHRES_IMU carries a new sample every 4 ms (250 Hz), each sample's noise correlated
# with its neighbour's (lag-1 0.47 on the real SIH, in flight and on the ground; none at lag 2):
# the mock's is the mean of two white draws, so 50 Hz messages carry independent noise, and
# the companion's 20 ms means of the 250 Hz stream 0.58 of it, both as measured.
PX4_IMU_SAMPLE_S = 0.004
HIGHRES_IMU_ACCEL_GYRO = 0b111111  # fields_updated: xacc..zgyro, set by PX4 in every message
# Streams: name -> default rate (Hz). SET_MESSAGE_INTERVAL changes them.
DEFAULT_RATES_HZ: dict[str, float] = {
    "HEARTBEAT": 1.0,
    "ATTITUDE": 50.0,
    "ATTITUDE_QUATERNION": 50.0,
    "LOCAL_POSITION_NED": 30.0,
    "ALTITUDE": 10.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "RC_CHANNELS": 20.0,
    "HIL_STATE_QUATERNION": 50.0,
    "HIGHRES_IMU": 50.0,  # PX4's onboard-mode rate (mavlink_main.cpp)
}
CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
)
FLIGHT_SW_VERSION = (1 << 24) | (16 << 16) | (0 << 8) | 255  # "v1.16.0", release


class TelemetryMixin:
    """MockPx4's sending: ``_send_streams(now)`` each tick, ``_send_<message>`` each message,
    and the commands that ask for messages or set their intervals."""

    def _cmd_request_message(self, p: tuple[float, ...], now: float) -> int:
        msg_id = _whole(p[0])
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            self._send_autopilot_version()
        elif msg_id == mavlink.MAVLINK_MSG_ID_HOME_POSITION:
            self._send_home_position(now)
        elif self._stream_name(msg_id) is not None:
            self._send_stream(self._stream_name(msg_id), now)
        else:
            return UNSUPPORTED
        return ACCEPTED

    def _cmd_request_capabilities(self, _p: tuple[float, ...], _now: float) -> int:
        self._send_autopilot_version()
        return ACCEPTED

    def _cmd_get_home_position(self, _p: tuple[float, ...], now: float) -> int:
        self._send_home_position(now)
        return ACCEPTED

    def _cmd_set_message_interval(self, p: tuple[float, ...], now: float) -> int:
        name = self._stream_name(_whole(p[0]))
        if name is None:
            return UNSUPPORTED
        interval_us = p[1]
        if interval_us < 0:
            self._stream_period[name] = math.inf
        else:
            default = self._default_period(name)
            self._stream_period[name] = interval_us * 1e-6 if interval_us > 0 else default
        self._next_send[name] = now
        return ACCEPTED

    def _default_period(self, name: str) -> float:
        rate_hz = self.DEFAULT_RATES_HZ[name]
        return 1.0 / rate_hz if rate_hz > 0 else math.inf

    def _stream_name(self, msg_id: int) -> str | None:
        for name in self.DEFAULT_RATES_HZ:
            if getattr(mavlink, f"MAVLINK_MSG_ID_{name}") == msg_id:
                return name
        return None

    def _send_streams(self, now: float) -> None:
        for name, period in self._stream_period.items():
            if now >= self._next_send[name] and math.isfinite(period):
                due = self._next_send[name] + period
                self._next_send[name] = due if due > now else now + period
                self._send_stream(name, now)

    def _send_stream(self, name: str, now: float) -> None:
        getattr(self, f"_send_{name.lower()}")(now)

    def _base_mode(self) -> int:
        mode = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
        if self.armed:
            mode |= MAV_MODE_FLAG_SAFETY_ARMED
        if self.mode.is_manual or self.mode in (Px4Mode.ALTCTL, Px4Mode.POSCTL):
            mode |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
        else:
            mode |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
        return mode

    def _send_heartbeat(self, _now: float) -> None:
        state = mavlink.MAV_STATE_ACTIVE if self.armed else mavlink.MAV_STATE_STANDBY
        self._mav.heartbeat_send(
            mavlink.MAV_TYPE_OCTOROTOR,
            self.AUTOPILOT,
            self._base_mode(),
            self._custom_mode(),
            state,
        )

    def _send_attitude(self, now: float) -> None:
        roll, pitch, yaw = self.attitude_estimate
        self._mav.attitude_send(int(now * 1e3), roll, pitch, yaw, *self.truth.rates_frd)

    def _send_attitude_quaternion(self, now: float) -> None:
        q = euler_to_quaternion(*self.attitude_estimate)
        self._mav.attitude_quaternion_send(int(now * 1e3), *q, *self.truth.rates_frd)

    def _send_local_position_ned(self, now: float) -> None:
        if self.estimator.xy_valid:
            p, v = self.estimator.position, self.estimator.velocity
            self._mav.local_position_ned_send(int(now * 1e3), *map(float, p), *map(float, v))

    def _send_altitude(self, now: float) -> None:
        z = float(self.estimator.position[2])
        self._mav.altitude_send(
            int(now * 1e6),
            REF_ALT_M - z,
            REF_ALT_M - z,
            -z,
            self.home_ned[2] - z,
            math.nan,
            self._range_m,
        )

    def _sys_status_sensors(self) -> int:
        sensors = (
            mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
            | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
            | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        )
        if self.estimator.xy_valid:
            sensors |= mavlink.MAV_SYS_STATUS_SENSOR_VISION_POSITION
        return sensors

    def _send_sys_status(self, _now: float) -> None:
        """Flavour hook."""
        sensors = self._sys_status_sensors()
        self._mav.sys_status_send(sensors, sensors, sensors, 200, 12400, -1, -1, 0, 0, 0, 0, 0, 0)

    def _send_extended_sys_state(self, _now: float) -> None:
        if not self.armed or self.landed:
            state = mavlink.MAV_LANDED_STATE_ON_GROUND
        elif self.mode == Px4Mode.AUTO_TAKEOFF:
            state = mavlink.MAV_LANDED_STATE_TAKEOFF
        elif self.mode == Px4Mode.AUTO_LAND:
            state = mavlink.MAV_LANDED_STATE_LANDING
        else:
            state = mavlink.MAV_LANDED_STATE_IN_AIR
        self._mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, state)

    def _send_rc_channels(self, now: float) -> None:
        rc = self._rc_input(now)
        if not rc:
            return  # streamed only while a receiver delivers
        channels = [c if c else 65535 for c in rc[:18]]
        channels += [65535] * (18 - len(channels))
        self._mav.rc_channels_send(int(now * 1e3), len(rc[:18]), *channels, 255)

    def _send_hil_state_quaternion(self, now: float) -> None:
        """The truth, as PX4's SIH publishes it (lat/lon from a flat Earth at REF_LAT/LON)."""
        truth = self.truth
        n, e, d = truth.position_ned
        lat = REF_LAT_DEG + math.degrees(n / EARTH_RADIUS_M)
        lon = REF_LON_DEG + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(REF_LAT_DEG))))
        specific = self._specific_force_frd() / GRAVITY_MPS2 * 1000  # mG, FRD
        vel_cm = [int(max(-32767, min(32767, v * 100))) for v in truth.velocity_ned]
        self._mav.hil_state_quaternion_send(
            int(now * 1e6),
            euler_to_quaternion(*truth.attitude_rpy),
            *truth.rates_frd,
            int(lat * 1e7),
            int(lon * 1e7),
            int((REF_ALT_M - d) * 1000),
            *vel_cm,
            0,
            0,
            *[int(max(-32767, min(32767, a))) for a in specific],
        )

    def _send_highres_imu(self, now: float) -> None:
        """PX4's HIGHRES_IMU: the accelerometer (m/s^2) and the truth's rates (rad/s), body FRD.
        The mock has no magnetometer or barometer sample to add: 0, their bits clear."""
        accel = (float(a) for a in self._accel_message_frd())
        self._mav.highres_imu_send(
            int(now * 1e6), *accel, *self.truth.rates_frd, *(0.0,) * 7, HIGHRES_IMU_ACCEL_GYRO
        )

    def _specific_force_frd(self) -> np.ndarray:
        """The truth's specific force (m/s^2, body FRD): R_ned->body (a_ned - g_ned), with the
        acceleration of the last step (what a 2 ms sample of the IMU sees)."""
        rotation = rotation_from_rpy(*self.truth.attitude_rpy)
        return rotation.T @ (self._accel - np.array([0.0, 0.0, GRAVITY_MPS2]))

    def _accel_message_frd(self) -> np.ndarray:
        """The accelerometer as the autopilot streams it (m/s^2, body FRD): the truth's
        specific force, the IMU's bias (for PX4: what its EKF's bias estimate leaves) and the
        current sample's noise (accel_noise_mps2 per message, PX4_IMU_SAMPLE_S samples)."""
        return self._specific_force_frd() + self._imu_bias + self._accel_sample_noise()

    def _accel_sample_noise(self) -> np.ndarray:
        sample = math.floor(self.t / PX4_IMU_SAMPLE_S + 1e-6)
        if sample != self._accel_sample:
            draws = min(sample - self._accel_sample, 2) if self._accel_sample is not None else 2
            for _ in range(draws):
                self._accel_draws = (
                    self._accel_draws[1],
                    self._accel_message_rng.normal(0.0, 1.0, 3),
                )
            self._accel_sample = sample
        return self._accel_noise * (self._accel_draws[0] + self._accel_draws[1]) / math.sqrt(2.0)

    def _send_autopilot_version(self) -> None:
        self._mav.autopilot_version_send(
            self.CAPABILITIES,
            self.FLIGHT_SW_VERSION,
            0,
            0,
            0,
            [0] * 8,
            [0] * 8,
            [0] * 8,
            0,
            0,
            0x4E575053,
            [0] * 18,
        )

    def _send_home_position(self, now: float) -> None:
        n, e, d = (float(x) for x in self.home_ned)
        lat = REF_LAT_DEG + math.degrees(n / EARTH_RADIUS_M)
        lon = REF_LON_DEG + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(REF_LAT_DEG))))
        self._mav.home_position_send(
            int(lat * 1e7), int(lon * 1e7), int((REF_ALT_M - d) * 1000), n, e, d,
            [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, int(now * 1e6),
        )  # fmt: skip
