"""A mock PX4 autopilot speaking MAVLink 2 (pymavlink) on loopback UDP.

Enough of PX4's behaviour that the companion, through real MAVSDK and pymavlink, cannot tell it
from a PX4 SITL: HEARTBEAT with PX4 custom modes, the requests MAVSDK makes at connection
(AUTOPILOT_VERSION, HOME_POSITION, message intervals, parameters), COMMAND_LONG/COMMAND_INT
with acks, PX4's OFFBOARD rules, external vision fused into its own position estimate (with no
GNSS it has no horizontal position without vision), and its own flight modes flying the vehicle
by tilting with the main rotors: a cascade position P -> velocity PI -> acceleration -> tilt
and collective thrust (a RotorCommand for the simulated vehicle).

It is driven by a clock it is given: ``tick(now_s)`` does all that is due at ``now_s``
(simulated or real time); ``run_realtime(stop)`` is the loop for real time. The vehicle is a
callback ``vehicle_step(rotor, thruster_commands) -> TruthState`` that advances it by ``dt``.
Frames: world local NED, body FRD, angles in rad; MAVLink's own units only on the wire.
"""

from __future__ import annotations

import argparse
import math
import select
import socket
import struct
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.config import load_config
from sensors.config import ConfigError
from sensors.geometry import GRAVITY_MPS2, rotation_from_rpy, wrap_angle
from sim.interfaces import RotorCommand, TruthState
from sim.mocks.px4_modes import (
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    Px4Mode,
)
from sim.vehicle import X930, VehicleSim, rng_for
from sim.world import paper_lab

SYSID, COMPID = 1, 1
REF_LAT_DEG, REF_LON_DEG, REF_ALT_M = 43.3336, -8.4115, 0.0  # A Coruna: local origin on Earth
EARTH_RADIUS_M = 6_371_000.0
PEER_TIMEOUT_S = 5.0  # keep talking to a peer this long after it last sent something
VISION_TIMEOUT_S = 0.5  # no vision for longer: the next one is a jump, not a correction
RC_LOSS_S = 0.5  # PX4 COM_RC_LOSS_T
SETPOINT_GAP_S = 0.5  # a gap longer than this breaks the stream (the 2 Hz minimum)
OFFBOARD_WARMUP_S = 1.0  # PX4 docs: setpoints must stream for > 1 s before OFFBOARD
STICK_DEADZONE = 0.1  # PX4 MPC_HOLD_DZ
HEIGHT_SENSOR_PERIOD_S = 0.02  # barometer / rangefinder at 50 Hz
BARO_NOISE_M, RANGE_NOISE_M = 0.05, 0.02  # 1-sigma: a good baro indoors, a TFMini-class ranger
IMU_BIAS_MPS2 = 0.03  # residual accelerometer bias after calibration, 1 sigma per axis
IMU_NOISE_MPS2 = 0.1  # white accelerometer noise per 2 ms sample (~4.5 mm/s^2/sqrt(Hz))
IMU_SAMPLE_S = 0.002  # the sample IMU_NOISE_MPS2 is given for
# HIGHRES_IMU is PX4's vehicle_imu: the accelerometer integrated over IMU_INTEG_RATE's window
# (200 Hz: 5 ms), as delta velocity / dt, minus the EKF's bias estimate (streams/HIGHRES_IMU.hpp).
# The mean of 2.5 samples of white noise: 0.1 / sqrt(2.5) = 0.063 m/s^2 per message.
PX4_IMU_WINDOW_S = 0.005
HIGHRES_IMU_NOISE_MPS2 = IMU_NOISE_MPS2 * math.sqrt(IMU_SAMPLE_S / PX4_IMU_WINDOW_S)
# The real PX4 v1.16 SIH's HIGHRES_IMU at 50 Hz, white noise per message and body axis
# (python -m bench.px4_attitude_steps: accelerometer_noise_mps2): 6-18 times the mock's.
PX4_SIH_ACCEL_NOISE_MPS2 = (0.34, 1.15, 0.98)
HIGHRES_IMU_ACCEL_GYRO = 0b111111  # fields_updated: xacc..zgyro, set by PX4 in every message
LANDED_HEIGHT_M, AIRBORNE_HEIGHT_M = 0.10, 0.30
FORCE_ARM_MAGIC = 21196  # ARM_DISARM param2 that skips the checks, as in PX4
PARAM_INT32, PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32

# PX4 parameter names; ints travel as raw bytes in PARAM_VALUE's float like PX4 does.
DEFAULT_PARAMS: dict[str, int | float] = {
    "COM_OF_LOSS_T": 0.5,  # s without setpoints before OFFBOARD falls back (px4_nwps.params)
    "COM_OBL_RC_ACT": 1,  # 0: Position (Altitude without a position), 1: Altitude
    "COM_DISARM_LAND": 2.0,  # s landed after a flight before auto-disarm
    "EKF2_EV_CTRL": 3,  # vision: bit 0 horizontal, bit 1 vertical
    "EKF2_HGT_REF": 3,  # 0 baro, 2 rangefinder, 3 vision (falls back to baro)
    "EKF2_GPS_CTRL": 0,  # no GNSS indoors
    "EKF2_EV_DELAY": 0.0,  # ms; accepted, not modelled
    "EKF2_EVP_NOISE": 0.1,  # m, vision position noise assumed when no covariance comes
    "EKF2_NOAID_TOUT": 1_000_000,  # us of dead reckoning, then no horizontal position
    "MPC_THR_HOVER": 0.5,  # normalised thrust that hovers: thrust 1.0 = weight / this
    "MPC_TILTMAX_AIR": 20.0,  # deg
    "MPC_XY_P": 0.95,
    "MPC_XY_VEL_P_ACC": 1.8,
    "MPC_XY_VEL_I_ACC": 0.4,
    "MPC_XY_VEL_MAX": 3.0,
    "MPC_VEL_MANUAL": 2.0,  # m/s at full stick in Position mode
    "MPC_Z_P": 1.0,
    "MPC_Z_VEL_P_ACC": 4.0,
    "MPC_Z_VEL_I_ACC": 2.0,
    "MPC_Z_VEL_MAX_UP": 1.5,
    "MPC_Z_VEL_MAX_DN": 1.0,
    "MPC_MAN_Y_MAX": 90.0,  # deg/s at full yaw stick
    "MPC_TKO_SPEED": 1.0,
    "MPC_LAND_SPEED": 0.7,
    "MIS_TAKEOFF_ALT": 2.5,
    "RC_MAP_ROLL": 1,
    "RC_MAP_PITCH": 2,
    "RC_MAP_THROTTLE": 3,
    "RC_MAP_YAW": 4,
}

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

ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED

# MAVLink frames and type_mask bits used by the setpoint messages.
FRAME_LOCAL_NED, FRAME_BODY_NED = mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED
VISION_ESTIMATORS = (
    mavlink.MAV_ESTIMATOR_TYPE_UNKNOWN,
    mavlink.MAV_ESTIMATOR_TYPE_VISION,
    mavlink.MAV_ESTIMATOR_TYPE_VIO,
    mavlink.MAV_ESTIMATOR_TYPE_MOCAP,
)
ODOMETRY_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_LOCAL_FRD)
COV_DIAGONAL = (0, 6, 11)  # x, y, z variances in a 21-element upper-triangular covariance


def euler_to_quaternion(roll: float, pitch: float, yaw: float) -> list[float]:
    """ZYX Euler angles (rad, body FRD w.r.t. NED) -> quaternion [w, x, y, z]."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return [
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    ]


def _quat_to_euler(q: Sequence[float]) -> tuple[float, float, float]:
    """Quaternion [w, x, y, z] -> ZYX Euler angles (roll, pitch, yaw) in rad."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def _heading_to_ned(forward: float, right: float, yaw: float) -> tuple[float, float]:
    """A horizontal vector in the heading frame (forward, right) -> (north, east)."""
    return (
        forward * math.cos(yaw) - right * math.sin(yaw),
        forward * math.sin(yaw) + right * math.cos(yaw),
    )


def _whole(value: float) -> int:
    """A MAVLink float parameter that carries an integer; NaN (MAVSDK's "unset") -> 0."""
    return round(value) if math.isfinite(value) else 0


def int_to_param_float(value: int) -> float:
    """PX4's PARAM_VALUE encoding of an INT32 parameter: its raw bytes read as a float."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def param_float_to_int(value: float) -> int:
    """Inverse of int_to_param_float."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


def tilt_and_thrust(
    accel_ned: np.ndarray, yaw: float, mass_kg: float, max_tilt_rad: float, max_thrust_n: float
) -> RotorCommand:
    """The attitude and collective thrust that give the vehicle the acceleration accel_ned.

    accel_ned (m/s^2, world NED) excludes gravity. Vertical acceleration has priority: the
    horizontal part is cut down to max_tilt_rad; thrust is kept between 10 % of the weight and
    max_thrust_n. yaw (rad) is passed through.
    """
    thrust = mass_kg * (accel_ned - np.array([0.0, 0.0, GRAVITY_MPS2]))  # NED, points up (z < 0)
    thrust[2] = min(thrust[2], -0.1 * mass_kg * GRAVITY_MPS2)
    horizontal = math.hypot(thrust[0], thrust[1])
    limit = -thrust[2] * math.tan(max_tilt_rad)
    if horizontal > limit:
        thrust[:2] *= limit / horizontal
    magnitude = float(np.linalg.norm(thrust))
    z_body = -thrust / magnitude  # body z axis (down) in NED
    cy, sy = math.cos(yaw), math.sin(yaw)
    zx, zy = cy * z_body[0] + sy * z_body[1], -sy * z_body[0] + cy * z_body[1]
    roll = math.asin(max(-1.0, min(1.0, -zy)))
    pitch = math.atan2(zx, z_body[2])
    return RotorCommand(roll, pitch, yaw, min(magnitude, max_thrust_n))


@dataclass
class Estimator:
    """The mock's EKF stand-in: an alpha-beta filter per NED axis (world NED, m, m/s).

    Prediction integrates the acceleration it is given (the truth's plus an IMU's bias and
    noise).
    Horizontal position exists only while vision arrives; the vertical always has a source.
    """

    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    vision_t: float = -math.inf
    vision_reset_counter: int = -1
    xy_valid: bool = False
    z_from_vision: bool = False

    def predict(self, accel_ned: np.ndarray, dt: float) -> None:
        self.velocity = self.velocity + accel_ned * dt
        self.position = self.position + self.velocity * dt

    def correct(self, axes: Sequence[int], measured: np.ndarray, alpha: float, dt: float) -> None:
        """Pull the given axes towards a measurement; dt is the time since the previous one."""
        # The IMU is good (small bias and noise), so the velocity needs only a light trim:
        # beta well below the critically damped alpha^2 / (2 - alpha) keeps noise out.
        beta = alpha * alpha / 8.0
        for i in axes:
            error = measured[i] - self.position[i]
            self.position[i] += alpha * error
            self.velocity[i] += beta * error / max(dt, 0.01)

    def fuse_vision(
        self,
        t: float,
        position_ned: np.ndarray,
        alpha: np.ndarray,
        reset_counter: int,
        ev_ctrl: int,
    ) -> None:
        """A vision position (world NED, m); alpha per axis from its covariance."""
        horizontal, vertical = bool(ev_ctrl & 1), bool(ev_ctrl & 2)
        fresh = t - self.vision_t > VISION_TIMEOUT_S or reset_counter != self.vision_reset_counter
        axes = [i for i, use in ((0, horizontal), (1, horizontal), (2, vertical)) if use]
        if fresh:  # first sample, after a timeout or a reset: jump to it
            self.position[axes] = position_ned[axes]
        else:
            for i in axes:
                self.correct([i], position_ned, float(alpha[i]), t - self.vision_t)
        self.vision_t, self.vision_reset_counter = t, reset_counter
        self.xy_valid = self.xy_valid or horizontal

    def expire(self, t: float, dead_reckoning_s: float) -> bool:
        """Drop the horizontal position dead_reckoning_s after the vision stopped; True if it
        just became invalid."""
        if self.xy_valid and t - self.vision_t > dead_reckoning_s:
            self.xy_valid = False
            return True
        return False

    def vision_fresh(self, t: float) -> bool:
        return t - self.vision_t <= VISION_TIMEOUT_S


@dataclass
class Setpoint:
    """What a flight mode asks of the cascade, per NED axis: NaN means "not controlled".

    An axis with a position is held there (velocity as feed-forward); with only a velocity it
    tracks it; with neither it takes the acceleration directly. World NED, m, m/s, m/s^2, rad.
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: float
    max_up_mps: float | None = None


def _setpoint(
    pos: Sequence[float] = (math.nan,) * 3,
    vel: Sequence[float] = (math.nan,) * 3,
    *,
    yaw: float,
    up: float | None = None,
) -> Setpoint:
    """A position and/or velocity setpoint with no acceleration feed-forward (world NED)."""
    return Setpoint(np.array(pos, float), np.array(vel, float), np.zeros(3), yaw, up)


@dataclass(frozen=True)
class AttitudeErrorParams:
    """The EKF's attitude error (estimate - truth) per axis roll, pitch, yaw: mean_rad plus a
    first-order Gauss-Markov process of standard deviation sigma_rad, correlation time tau_s."""

    mean_rad: tuple[float, float, float]
    sigma_rad: tuple[float, float, float]
    tau_s: tuple[float, float, float]


# Measured on the real PX4 v1.16 SIH in offboard attitude steps of up to 8 deg (bench/
# px4_attitude_steps.py, docs/px4_sih.md; two flights): ATTITUDE - HIL_STATE_QUATERNION over
# 30 s had a std of 0.9-1.0 deg in roll, 0.55 in pitch (each wandering over seconds), and in
# yaw a mean of +7 to +8 deg (std 2, max 11-12). PX4 holds a setpoint on its estimate, so the
# true attitude is off by this error: the yaw by 8 deg, as the hold flight drifted.
PX4_SIH_ATTITUDE_ERROR = AttitudeErrorParams(
    mean_rad=(0.0, 0.0, math.radians(7.5)),
    sigma_rad=(math.radians(0.9), math.radians(0.55), math.radians(2.0)),
    tau_s=(3.0, 3.0, 10.0),
)
NO_ATTITUDE_ERROR = AttitudeErrorParams((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))


class AttitudeError:
    """The current attitude-estimate error (rad, roll, pitch, yaw), from its own generator.

    The wander is smooth, as an EKF's error is (it comes from slowly estimated biases, not
    from white noise): a Gauss-Markov process of correlation time tau filtered once more by
    a first-order lag of the same tau, scaled so that its standard deviation is sigma (the
    cascade halves the variance). It starts at a draw from its stationary distribution."""

    def __init__(self, p: AttitudeErrorParams, rng: np.random.Generator):
        self.mean, self.sigma = np.array(p.mean_rad), np.array(p.sigma_rad)
        self.tau, self.rng = np.array(p.tau_s), rng
        self._drive = math.sqrt(2.0) * self.sigma * rng.standard_normal(3)
        self._wander = self._drive.copy()
        self.value = self.mean + self._wander

    def step(self, dt: float) -> None:
        if not self.sigma.any():
            return
        decay = np.exp(-dt / self.tau)
        noise = math.sqrt(2.0) * self.sigma * np.sqrt(1.0 - decay**2)
        self._drive = decay * self._drive + noise * self.rng.standard_normal(3)
        self._wander = decay * self._wander + (1.0 - decay) * self._drive
        self.value = self.mean + self._wander


@dataclass(frozen=True)
class AttitudeSetpoint:
    """An OFFBOARD SET_ATTITUDE_TARGET: attitude (rad, FRD w.r.t. NED), thrust 0..1."""

    roll: float
    pitch: float
    yaw: float
    thrust: float


class _PeerWriter:
    """A file-like sink for pymavlink: each packed message goes to every live peer."""

    def __init__(self, sock: socket.socket, fixed: tuple[str, int] | None):
        self.sock = sock
        self.fixed = fixed
        self.peers: dict[tuple[str, int], float] = {}
        self.now = 0.0
        self.errors = 0
        self.muted = False  # a dead link: nothing leaves (fault injection)

    def write(self, buf: bytes) -> None:
        if self.muted:
            return
        targets = {a for a, t in self.peers.items() if self.now - t <= PEER_TIMEOUT_S}
        if self.fixed:
            targets.add(self.fixed)
        for addr in targets:
            try:
                self.sock.sendto(buf, addr)
            except OSError:
                self.errors += 1


class MockPx4:
    """A PX4-flavoured autopilot on ``udpin:127.0.0.1:listen_port`` (sysid 1, compid 1).

    It sends to every peer heard from in the last 5 s, and to ``127.0.0.1:companion_port``
    if given (as PX4 sends to 14540 before anyone talks). ``listen_port=0`` picks a free port
    (``.port``). ``vehicle_step`` advances the vehicle by ``dt`` s; None means no vehicle (a
    vehicle at rest at the origin, for link tests). ``params`` overrides DEFAULT_PARAMS.
    ``mass_kg`` turns accelerations into thrust (N): thrust 1.0 is weight / MPC_THR_HOVER.
    ``rest_height_m`` is the height of the body origin above the floor (down = 0) when standing
    on the gear: the rangefinder and the land detector measure from there.
    ``for_vehicle(vehicle_sim, ...)`` takes mass, thruster count, dt and rest height from it.
    ``attitude_error``: how far its attitude estimate wanders from the truth (AttitudeErrorParams;
    PX4_SIH_ATTITUDE_ERROR is the real PX4 SIH's, measured; default the class's ATTITUDE_ERROR,
    none). ``accel_noise_mps2``: the streamed accelerometer's white noise per body axis
    (PX4_SIH_ACCEL_NOISE_MPS2 is the real SIH's; default the class's ACCEL_NOISE_MPS2).

    Records for tests: ``received`` (message counts by type), ``dropped`` (reasons), ``stalls``,
    ``actuator_commands`` (last DO_SET_ACTUATOR params 1-4), ``thruster_commands``,
    ``mode_history`` [(t, mode)], ``statustexts`` [(t, text)], ``acks`` [(t, command, result)].

    Subclasses for other autopilots (sim/mocks/ardupilot.py) override the class attributes and
    the hooks marked "flavour hook": the identity on the wire, the mode encoding and rules, the
    parameter table, vision and RC handling, and the offboard-loss behaviour. ``mode`` is
    always the PX4 mode whose behaviour is flown; ``mode_name`` is what the autopilot calls it.
    """

    DEFAULT_PARAMS: Mapping[str, int | float] = DEFAULT_PARAMS
    DEFAULT_RATES_HZ: Mapping[str, float] = DEFAULT_RATES_HZ  # 0: only on request
    ACCEL_NOISE_MPS2 = HIGHRES_IMU_NOISE_MPS2  # white noise of the streamed accelerometer
    AUTOPILOT = mavlink.MAV_AUTOPILOT_PX4
    # Off unless asked for (attitude_error=PX4_SIH_ATTITUDE_ERROR): the tests written against
    # an exact attitude (wall ends, multipath, level thruster flights) are not re-derived yet.
    ATTITUDE_ERROR = NO_ATTITUDE_ERROR
    CAPABILITIES = CAPABILITIES
    FLIGHT_SW_VERSION = FLIGHT_SW_VERSION

    def __init__(
        self,
        *,
        vehicle_step: Callable[[RotorCommand, list[float]], TruthState] | None,
        listen_port: int,
        companion_port: int | None = None,
        params: Mapping[str, float] | None = None,
        mass_kg: float = 4.5,
        n_thrusters: int = 4,
        dt: float = 0.002,
        seed: int = 0,
        initial_mode: Px4Mode = Px4Mode.POSCTL,
        rest_height_m: float = X930.rest_height_m,
        attitude_error: AttitudeErrorParams | None = None,
        accel_noise_mps2: tuple[float, float, float] | None = None,
    ):
        self.params: dict[str, int | float] = dict(self.DEFAULT_PARAMS)
        for name, value in (params or {}).items():
            if name not in self.DEFAULT_PARAMS:
                raise ValueError(f"mock autopilot: unknown parameter {name!r}")
            kind = int if isinstance(self.DEFAULT_PARAMS[name], int) else float
            self.params[name] = kind(value)
        self._vehicle_step = vehicle_step
        self.mass_kg, self.dt, self.rest_height_m = mass_kg, dt, rest_height_m
        self._rng = np.random.default_rng(seed)
        # A MEMS accelerometer as the EKF sees it after calibration: a small constant bias
        # per axis and white noise (so the velocity it feeds the companion is not the truth's).
        self._imu_bias = self._rng.normal(0.0, IMU_BIAS_MPS2, 3)
        # Its own stream: whether the companion asks for the IMU leaves the flight unchanged.
        self._accel_message_rng = rng_for(seed, "accelerometer message")
        self._accel_noise = np.array(accel_noise_mps2 or (self.ACCEL_NOISE_MPS2,) * 3, float)
        self._attitude_error = AttitudeError(
            attitude_error or self.ATTITUDE_ERROR, rng_for(seed, "attitude estimate")
        )

        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", listen_port))
        self._sock.setblocking(False)
        self.port: int = self._sock.getsockname()[1]
        fixed = ("127.0.0.1", companion_port) if companion_port else None
        self._writer = _PeerWriter(self._sock, fixed)
        self._mav = mavlink.MAVLink(self._writer, srcSystem=SYSID, srcComponent=COMPID)

        self.received: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self.mode_history: list[tuple[float, Px4Mode]] = [(0.0, initial_mode)]
        self.statustexts: list[tuple[float, str]] = []
        self.acks: list[tuple[float, int, int]] = []
        self.senders: set[tuple[int, int]] = set()  # (system, component) ids heard from
        self.actuator_commands: tuple[float, ...] = (math.nan,) * 4
        self.thruster_commands: list[float] = [0.0] * n_thrusters
        self.stalls = 0  # real-time loop stalls skipped by run_realtime

        self.t = 0.0  # the mock's clock (s): the time of the last vehicle step
        self.truth = TruthState(
            0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
            (0.0,) * n_thrusters, (0.0, 0.0, 0.0), False, 0.0, 0.0,
        )  # fmt: skip
        self.estimator = Estimator()
        self.mode = initial_mode
        self.armed = False
        self.rotor_command = RotorCommand(0.0, 0.0, 0.0, 0.0)
        self.home_ned = np.zeros(3)
        self._range_m = 0.0
        self._accel = np.zeros(3)  # the truth's acceleration over the last step (NED)
        self._next_height_t = 0.0
        self._height_unset = True
        self._landed_since: float | None = 0.0
        self._airborne = False
        self._hold = np.full(3, math.nan)
        self._yaw_sp = 0.0
        self._vel_integral = np.zeros(3)
        self._takeoff_target = np.full(3, math.nan)
        self._rc: tuple[int, ...] = ()
        self._rc_t = -math.inf
        self._offboard_sp: Setpoint | AttitudeSetpoint | None = None
        self._offboard_yaw_rate = math.nan
        self._sp_t = -math.inf
        self._sp_stream_start = math.inf
        self._stream_period = {n: self._default_period(n) for n in self.DEFAULT_RATES_HZ}
        self._next_send = dict.fromkeys(self.DEFAULT_RATES_HZ, 0.0)
        self._handlers: dict[str, Callable] = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "SET_ATTITUDE_TARGET": self._on_set_attitude_target,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target_local_ned,
            "VISION_POSITION_ESTIMATE": self._on_vision_position_estimate,
            "ODOMETRY": self._on_odometry,
            "RC_CHANNELS_OVERRIDE": self._on_rc_channels_override,
            "TIMESYNC": self._on_timesync,
        }
        self._commands: dict[int, Callable[[tuple[float, ...], float], int]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._cmd_land,
            mavlink.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink.MAV_CMD_DO_SET_ACTUATOR: self._cmd_set_actuator,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_capabilities,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._cmd_get_home_position,
        }

    # ------------------------------------------------------------------ driving
    def tick(self, now_s: float) -> None:
        """Do everything due at now_s (s, the mock's clock): receive, fly, send."""
        self._writer.now = now_s
        self._receive(now_s)
        while self.t + self.dt <= now_s + 1e-9:
            self._step()
        self._send_streams(now_s)

    def wait(self, timeout_s: float) -> None:
        """Block until a message arrives or timeout_s (wall time) passes."""
        select.select([self._sock], [], [], max(0.0, timeout_s))

    def run_realtime(self, stop: threading.Event) -> None:
        """tick() against the wall clock until stop is set. A stall longer than 0.25 s is
        skipped rather than caught up, so the vehicle never runs faster than real time."""
        start = time.monotonic()
        while not stop.is_set():
            now = time.monotonic() - start
            if now - self.t > 0.25:
                start += now - self.t - self.dt
                now = self.t + self.dt
                self.stalls += 1
            self.tick(now)
            self.wait(self.t + self.dt - (time.monotonic() - start))

    def set_link_muted(self, muted: bool) -> None:
        """Fault injection: while muted the autopilot sends nothing (its radio or cable died);
        it still hears the companion."""
        self._writer.muted = muted

    def pilot_takeover(self, t: float) -> None:
        """The pilot flicks the autopilot's own mode switch to POSCTL (as COM_RC_OVERRIDE or a
        mode change from the transmitter does on PX4), whatever the companion wants."""
        self._set_mode(t, Px4Mode.POSCTL, "Pilot took over")

    def set_rc_channels(self, t: float, channels: Sequence[int]) -> None:
        """The pilot's transmitter at time t: channel values in us (index 0 = channel 1)."""
        self._rc, self._rc_t = tuple(int(c) for c in channels), t

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> MockPx4:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

    # ------------------------------------------------------------------ state
    @property
    def mode_name(self) -> str:
        return self._mode_label(self.mode)

    def _mode_label(self, mode: Px4Mode) -> str:
        """Flavour hook: the autopilot's name for a mode flown."""
        return mode.name

    def _param(self, name: str) -> int | float:
        """Flavour hook: a behaviour setting by its PX4 name (here: the parameter itself)."""
        return self.params[name]

    @property
    def max_thrust_n(self) -> float:
        return self.mass_kg * GRAVITY_MPS2 / float(self._param("MPC_THR_HOVER"))

    @property
    def landed(self) -> bool:
        return self._landed_since is not None

    def offboard_ready(self, t: float) -> bool:
        """PX4's rule: setpoints arriving at > 2 Hz for more than a second."""
        return t - self._sp_t <= SETPOINT_GAP_S and t - self._sp_stream_start > OFFBOARD_WARMUP_S

    def _set_mode(self, t: float, mode: Px4Mode, why: str = "") -> None:
        if mode == self.mode:
            return
        self.mode = mode
        self.mode_history.append((t, mode))
        self._hold[:] = math.nan
        self._yaw_sp = self.attitude_estimate[2]
        if mode == Px4Mode.AUTO_TAKEOFF:
            self._takeoff_target = self.estimator.position.copy()
            self._takeoff_target[2] -= float(self._param("MIS_TAKEOFF_ALT"))
        self._statustext(t, f"{why}{': ' if why else ''}mode {self._mode_label(mode)}")

    def _statustext(self, t: float, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.statustexts.append((t, text))
        self._mav.statustext_send(severity, text.encode()[:50])

    def _arm(self, t: float, armed: bool, why: str) -> None:
        self.armed = armed
        self._vel_integral[:] = 0.0
        self._hold[:] = math.nan
        self._yaw_sp = self.attitude_estimate[2]
        if armed:
            self.home_ned = self.estimator.position.copy()
        self._statustext(t, f"{'Armed' if armed else 'Disarmed'} {why}".strip())

    # ------------------------------------------------------------------ receiving
    def _receive(self, now: float) -> None:
        while True:
            try:
                data, addr = self._sock.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:
                self.dropped["socket error"] += 1
                return
            self._writer.peers[addr] = now
            parser = mavlink.MAVLink(None)  # fresh per datagram: a bad one cannot eat the next
            parser.robust_parsing = True
            try:
                messages = parser.parse_buffer(data) or []
            except mavlink.MAVError:
                self.dropped["corrupt datagram"] += 1
                continue
            if parser.buf_len():
                self.dropped["truncated packet"] += 1
            for msg in messages:
                self._handle(msg, now)

    def _handle(self, msg, now: float) -> None:
        name = msg.get_type()
        if name == "BAD_DATA":
            self.dropped["corrupt bytes"] += 1
            return
        if msg.get_srcSystem() == SYSID and msg.get_srcComponent() == COMPID:
            return  # our own echo
        self.received[name] += 1
        self.senders.add((msg.get_srcSystem(), msg.get_srcComponent()))
        handler = self._handlers.get(name)
        if handler is None:
            return
        try:
            handler(msg, now)
        except (ValueError, TypeError, OverflowError, IndexError):
            self.dropped[f"malformed {name}"] += 1

    @staticmethod
    def _for_us(msg) -> bool:
        component = getattr(msg, "target_component", 0)  # SET_MODE has none
        return msg.target_system in (0, SYSID) and component in (0, COMPID)

    def _on_command_long(self, msg, now: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6)
        self._command(msg, params + (msg.param7,), now)

    def _on_command_int(self, msg, now: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y))
        self._command(msg, params + (msg.z,), now)

    def _command(self, msg, params: tuple[float, ...], now: float) -> None:
        if not self._for_us(msg):
            return
        handler = self._commands.get(msg.command)
        result = handler(params, now) if handler else UNSUPPORTED
        self.acks.append((now, msg.command, result))
        self._mav.command_ack_send(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _cmd_arm_disarm(self, p: tuple[float, ...], now: float) -> int:
        force = _whole(p[1]) == FORCE_ARM_MAGIC
        if _whole(p[0]) not in (0, 1):
            return DENIED
        if _whole(p[0]) == 0:
            if not self.armed:
                return ACCEPTED
            if not (self.landed or force):
                self._statustext(now, "Disarming denied: not landed", mavlink.MAV_SEVERITY_WARNING)
                return DENIED
            self._arm(now, False, "by command")
            return ACCEPTED
        if self.armed:
            return ACCEPTED
        problem = self._arming_problem(now)
        if problem and not force:
            self._statustext(now, f"Arming denied: {problem}", mavlink.MAV_SEVERITY_CRITICAL)
            return DENIED
        self._arm(now, True, "by command")
        return ACCEPTED

    def _arming_problem(self, now: float) -> str:
        if self.mode.needs_position and not self.estimator.xy_valid:
            return "no position estimate"
        if self.mode == Px4Mode.OFFBOARD and not self.offboard_ready(now):
            return "no offboard signal"
        if self.mode == Px4Mode.AUTO_LAND:
            return "in Land mode"
        return ""

    def _cmd_takeoff(self, p: tuple[float, ...], now: float) -> int:
        if not self.armed or not self.estimator.xy_valid:
            return DENIED
        self._set_mode(now, Px4Mode.AUTO_TAKEOFF, "Takeoff")
        if math.isfinite(p[4]) and math.isfinite(p[5]):  # lat, lon: PX4 flies there (NaN: here)
            north = math.radians(p[4] - REF_LAT_DEG) * EARTH_RADIUS_M
            east = math.radians(p[5] - REF_LON_DEG) * EARTH_RADIUS_M
            self._takeoff_target[:2] = (north, east * math.cos(math.radians(REF_LAT_DEG)))
        if math.isfinite(p[6]):  # param7: altitude AMSL; local down 0 is REF_ALT_M
            self._takeoff_target[2] = REF_ALT_M - p[6]
        return ACCEPTED

    def _cmd_land(self, _p: tuple[float, ...], now: float) -> int:
        if not self.armed:
            return DENIED
        self._set_mode(now, Px4Mode.AUTO_LAND, "Land")
        return ACCEPTED

    def _cmd_set_mode(self, p: tuple[float, ...], now: float) -> int:
        if not _whole(p[0]) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DENIED
        return self._request_mode(self._decode_mode(_whole(p[1]), _whole(p[2])), now)

    def _on_set_mode(self, msg, now: float) -> None:
        if msg.target_system in (0, SYSID) and msg.base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._request_mode(self._decode_custom_mode(msg.custom_mode), now)

    def _decode_mode(self, param2: int, param3: int) -> Px4Mode | None:
        """Flavour hook: the mode DO_SET_MODE(param2, param3) asks for, None if not flown."""
        return Px4Mode.from_main_sub(param2, param3)

    def _decode_custom_mode(self, custom_mode: int) -> Px4Mode | None:
        """Flavour hook: the mode a SET_MODE.custom_mode asks for, None if not flown."""
        return Px4Mode.from_custom_mode(custom_mode)

    def _custom_mode(self) -> int:
        """Flavour hook: HEARTBEAT.custom_mode for the mode flown."""
        return self.mode.custom_mode

    def _request_mode(self, mode: Px4Mode | None, now: float) -> int:
        if mode is None:
            return DENIED
        if mode.needs_position and not self.estimator.xy_valid:
            self._statustext(now, f"{mode.name} denied: no position", mavlink.MAV_SEVERITY_WARNING)
            return DENIED
        if mode == Px4Mode.OFFBOARD and not self.offboard_ready(now):
            self._statustext(
                now, "OFFBOARD denied: no setpoint stream", mavlink.MAV_SEVERITY_WARNING
            )
            return REJECTED
        self._set_mode(now, mode, "Commanded")
        return ACCEPTED

    def _cmd_set_actuator(self, p: tuple[float, ...], _now: float) -> int:
        values = p[:4]
        if any(math.isfinite(v) and abs(v) > 1.0 for v in values):
            self.dropped["DO_SET_ACTUATOR out of -1..1"] += 1
            return DENIED
        self.actuator_commands = tuple(values)
        for i, v in enumerate(values[: len(self.thruster_commands)]):
            if math.isfinite(v):
                self.thruster_commands[i] = float(v)
        return ACCEPTED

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

    def _on_param_request_list(self, msg, _now: float) -> None:
        if self._for_us(msg):
            for index, name in enumerate(self.params):
                self._send_param(name, index)

    def _on_param_request_read(self, msg, _now: float) -> None:
        if not self._for_us(msg):
            return
        names = list(self.params)
        if msg.param_index >= 0:
            name = names[msg.param_index] if msg.param_index < len(names) else None
        else:
            name = msg.param_id if msg.param_id in self.params else None
        if name is None:
            self.dropped["unknown parameter"] += 1
            return
        self._send_param(name, names.index(name))

    def _on_param_set(self, msg, _now: float) -> None:
        if not self._for_us(msg):
            return
        name = msg.param_id
        if name not in self.params:
            self.dropped["unknown parameter"] += 1
            return
        if msg.param_type == PARAM_REAL32:
            value: float = msg.param_value
        else:
            value = self._decode_int_param(msg.param_value)
        if not math.isfinite(value):
            self.dropped["parameter not finite"] += 1
            return
        self.params[name] = round(value) if isinstance(self.params[name], int) else float(value)
        self._send_param(name, list(self.params).index(name))

    def _send_param(self, name: str, index: int) -> None:
        value = self.params[name]
        if isinstance(value, int):
            encoded, kind = self._encode_int_param(value), PARAM_INT32
        else:
            encoded, kind = value, PARAM_REAL32
        self._mav.param_value_send(name.encode(), encoded, kind, len(self.params), index)

    @staticmethod
    def _encode_int_param(value: int) -> float:
        """Flavour hook: PX4 sends an integer parameter's raw bytes (PARAM_ENCODE_BYTEWISE)."""
        return int_to_param_float(value)

    @staticmethod
    def _decode_int_param(value: float) -> int:
        """Flavour hook: the inverse of _encode_int_param."""
        return param_float_to_int(value)

    def _on_set_attitude_target(self, msg, now: float) -> None:
        if not self._for_us(msg):
            return
        needed = (
            mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
            | mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
        )
        if msg.type_mask & needed:
            self.dropped["SET_ATTITUDE_TARGET without attitude and thrust"] += 1
            return
        if not all(math.isfinite(v) for v in (*msg.q, msg.thrust)):
            self.dropped["SET_ATTITUDE_TARGET not finite"] += 1
            return
        roll, pitch, yaw = _quat_to_euler(msg.q)
        self._accept_setpoint(
            AttitudeSetpoint(roll, pitch, yaw, min(1.0, max(0.0, msg.thrust))), now
        )

    def _on_set_position_target_local_ned(self, msg, now: float) -> None:
        if not self._for_us(msg):
            return
        if msg.coordinate_frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
            self.dropped["SET_POSITION_TARGET_LOCAL_NED frame"] += 1
            return
        mask = msg.type_mask
        fields = ((msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz))
        vectors = [
            np.array([v if not mask & (1 << (3 * k + i)) else math.nan for i, v in enumerate(f)])
            for k, f in enumerate(fields)
        ]
        if all(np.isnan(v).all() for v in vectors):
            self.dropped["SET_POSITION_TARGET_LOCAL_NED ignores everything"] += 1
            return
        pos, vel, acc = vectors
        if msg.coordinate_frame == FRAME_BODY_NED:  # relative to the vehicle, heading-aligned
            yaw = self.attitude_estimate[2]
            pos[:2] = _heading_to_ned(pos[0], pos[1], yaw)
            pos = pos + self.estimator.position
            vel[:2] = _heading_to_ned(vel[0], vel[1], yaw)
            acc[:2] = _heading_to_ned(acc[0], acc[1], yaw)
        yaw_sp = math.nan if mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE else msg.yaw
        self._offboard_yaw_rate = (
            math.nan if mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else msg.yaw_rate
        )
        self._accept_setpoint(Setpoint(pos, vel, np.nan_to_num(acc), yaw_sp), now)

    def _accept_setpoint(self, sp: Setpoint | AttitudeSetpoint, now: float) -> None:
        if now - self._sp_t > SETPOINT_GAP_S:
            self._sp_stream_start = now
        self._sp_t = now
        self._offboard_sp = sp

    def _alpha(self, variances: Sequence[float]) -> np.ndarray:
        """Per-axis vision gain: lower for a larger reported variance (a loose weighting)."""
        r0 = float(self._param("EKF2_EVP_NOISE")) ** 2
        r = np.array([v if math.isfinite(v) and v > 0 else r0 for v in variances])
        return 0.3 * r0 / (r0 + r)

    def _on_vision_position_estimate(self, msg, now: float) -> None:
        cov = msg.covariance
        variances = [cov[i] for i in COV_DIAGONAL] if math.isfinite(cov[0]) else [math.nan] * 3
        self._fuse_vision(now, (msg.x, msg.y, msg.z), variances, msg.reset_counter)

    def _on_odometry(self, msg, now: float) -> None:
        if msg.frame_id not in ODOMETRY_FRAMES or msg.estimator_type not in VISION_ESTIMATORS:
            self.dropped["ODOMETRY frame or estimator type"] += 1
            return
        cov = msg.pose_covariance
        variances = [cov[i] for i in COV_DIAGONAL] if math.isfinite(cov[0]) else [math.nan] * 3
        self._fuse_vision(now, (msg.x, msg.y, msg.z), variances, msg.reset_counter)

    def _fuse_vision(self, now: float, xyz, variances, reset_counter: int) -> None:
        if not all(math.isfinite(v) for v in xyz):
            self.dropped["vision not finite"] += 1
            return
        ev_ctrl = int(self._param("EKF2_EV_CTRL"))
        if int(self._param("EKF2_HGT_REF")) != 3:
            ev_ctrl &= ~2  # vision height only when it is the height reference
        was_valid = self.estimator.xy_valid
        self.estimator.fuse_vision(
            now, np.array(xyz), self._alpha(variances), reset_counter, ev_ctrl
        )
        if self.estimator.xy_valid and not was_valid:
            self._statustext(now, "Vision position fused: local position valid")

    def _on_rc_channels_override(self, msg, now: float) -> None:
        if not self._for_us(msg):
            return
        old = list(self._rc) + [0] * (18 - len(self._rc))
        values = [getattr(msg, f"chan{i}_raw") for i in range(1, 19)]
        # 0 releases a channel, UINT16_MAX leaves it as it was
        merged = [old[i] if v == 65535 else v for i, v in enumerate(values)]
        self.set_rc_channels(now, merged)

    def _on_timesync(self, msg, now: float) -> None:
        if msg.tc1 == 0:
            self._mav.timesync_send(int(now * 1e9), msg.ts1)

    # ------------------------------------------------------------------ flying
    def _step(self) -> None:
        t = self.t + self.dt
        self._supervise(t)
        self.rotor_command = self._control(t)
        thrusters = self._thruster_outputs(t)
        before = np.array(self.truth.velocity_ned)
        if self._vehicle_step is not None:
            self.truth = self._vehicle_step(self._held_on_estimate(self.rotor_command), thrusters)
        self._accel = (np.array(self.truth.velocity_ned) - before) / self.dt
        self.estimator.predict(self._accel + self._imu_error(), self.dt)
        if t >= self._next_height_t:
            self._next_height_t = t + HEIGHT_SENSOR_PERIOD_S
            self._fuse_height(t)
        self._detect_landing(t)
        self._attitude_error.step(self.dt)
        self.t = t

    @property
    def attitude_estimate(self) -> tuple[float, float, float]:
        """The attitude as the mock's EKF has it (rad): the truth plus its error. What it
        reports (ATTITUDE) and what it holds a setpoint on."""
        error = self._attitude_error.value
        roll, pitch, yaw = self.truth.attitude_rpy
        return roll + error[0], pitch + error[1], wrap_angle(yaw + error[2])

    def _held_on_estimate(self, command: RotorCommand) -> RotorCommand:
        """The true attitude that puts the estimate at the command's: each angle less the
        estimate's error (the vehicle's attitude loop closes on the truth)."""
        e = self._attitude_error.value
        return RotorCommand(
            command.roll_rad - e[0],
            command.pitch_rad - e[1],
            wrap_angle(command.yaw_rad - e[2]),
            command.thrust_n,
        )

    def _thruster_outputs(self, _t: float) -> list[float]:
        """Flavour hook: what the thrusters get this step (-1..1); zero while disarmed."""
        if not self.armed:
            return [0.0] * len(self.thruster_commands)
        return list(self.thruster_commands)

    def _fuse_height(self, t: float) -> None:
        down = self.truth.position_ned[2]
        clearance = -down - self.rest_height_m
        self._range_m = max(0.0, clearance + self._rng.normal(0.0, RANGE_NOISE_M))
        vision_z = int(self._param("EKF2_HGT_REF")) == 3 and int(self._param("EKF2_EV_CTRL")) & 2
        if vision_z and self.estimator.vision_fresh(t):
            return  # vision carries the height
        if int(self._param("EKF2_HGT_REF")) == 2:
            measured = -(self._range_m + self.rest_height_m)
        else:
            measured = down + self._rng.normal(0.0, BARO_NOISE_M)
        if self._height_unset:  # the first sample initialises the height, as an EKF does
            self.estimator.position[2], self._height_unset = measured, False
        self.estimator.correct([2], np.array([0.0, 0.0, measured]), 0.05, HEIGHT_SENSOR_PERIOD_S)

    def _detect_landing(self, t: float) -> None:
        on_ground = self._range_m < LANDED_HEIGHT_M and abs(self.estimator.velocity[2]) < 0.3
        if self._range_m > AIRBORNE_HEIGHT_M:
            self._airborne = True
        if not on_ground:
            self._landed_since = None
            return
        if self._landed_since is None:
            self._landed_since = t
        landed_for = t - self._landed_since
        if self.armed and self._airborne and landed_for > float(self._param("COM_DISARM_LAND")):
            self._airborne = False
            self._arm(t, False, "after landing")

    def _supervise(self, t: float) -> None:
        """PX4's failsafes that the mock models: vision loss, offboard loss, take-off done."""
        if self.estimator.expire(t, float(self._param("EKF2_NOAID_TOUT")) * 1e-6):
            self._statustext(t, "Vision lost: no position estimate", mavlink.MAV_SEVERITY_WARNING)
        has_position = self.estimator.xy_valid
        if not self.armed:
            return  # PX4 only refuses to arm; failsafes act in flight
        if self.mode == Px4Mode.OFFBOARD:
            self._supervise_offboard(t, has_position)
        elif self.mode == Px4Mode.POSCTL and not has_position:
            self._set_mode(t, Px4Mode.ALTCTL, "Position lost")
        elif self.mode in (Px4Mode.AUTO_TAKEOFF, Px4Mode.AUTO_LOITER) and not has_position:
            self._set_mode(t, Px4Mode.AUTO_LAND, "Position lost")
        elif self.mode == Px4Mode.AUTO_TAKEOFF and self._takeoff_reached():
            self._takeoff_done(t)

    def _supervise_offboard(self, t: float, has_position: bool) -> None:
        """Flavour hook: PX4 leaves OFFBOARD after COM_OF_LOSS_T without setpoints."""
        lost = t - self._sp_t > float(self._param("COM_OF_LOSS_T"))
        needs = isinstance(self._offboard_sp, Setpoint)
        if lost or (needs and not has_position):
            position = has_position and int(self._param("COM_OBL_RC_ACT")) == 0
            fallback = Px4Mode.POSCTL if position else Px4Mode.ALTCTL
            reason = "Offboard signal lost" if lost else "No position for offboard"
            self._set_mode(t, fallback, reason)

    def _takeoff_done(self, t: float) -> None:
        """Flavour hook: PX4 hovers in AUTO.LOITER at the take-off altitude."""
        self._set_mode(t, Px4Mode.AUTO_LOITER, "Takeoff done")
        self._hold = self._takeoff_target.copy()

    def _imu_error(self) -> np.ndarray:
        return self._imu_bias + self._rng.normal(0.0, IMU_NOISE_MPS2, 3)

    def _specific_force_frd(self) -> np.ndarray:
        """The truth's specific force (m/s^2, body FRD): R_ned->body (a_ned - g_ned), with the
        acceleration of the last step (what a 2 ms sample of the IMU sees)."""
        rotation = rotation_from_rpy(*self.truth.attitude_rpy)
        return rotation.T @ (self._accel - np.array([0.0, 0.0, GRAVITY_MPS2]))

    def _accel_message_frd(self) -> np.ndarray:
        """The accelerometer as the autopilot streams it (m/s^2, body FRD): the truth's
        specific force, the IMU's bias (for PX4: what its EKF's bias estimate leaves) and the
        message's own white noise (accel_noise_mps2)."""
        noise = self._accel_message_rng.normal(0.0, self._accel_noise)
        return self._specific_force_frd() + self._imu_bias + noise

    def _takeoff_reached(self) -> bool:
        return abs(self.estimator.position[2] - self._takeoff_target[2]) < 0.1

    def _sticks(self, t: float) -> tuple[float, float, float, float]:
        """(roll, pitch, yaw) in -1..1 and throttle in 0..1; centred without a live RC."""
        rc = self._rc_input(t)
        if not rc:
            return 0.0, 0.0, 0.0, 0.5

        def channel(param: str) -> float:
            i = int(self._param(param)) - 1
            value = rc[i] if 0 <= i < len(rc) else 0
            return value if 0 < value < 65535 else 1500  # 0 / UINT16_MAX: no value

        def centred(value: float) -> float:
            return max(-1.0, min(1.0, (value - 1500) / 500))

        throttle = max(0.0, min(1.0, (channel("RC_MAP_THROTTLE") - 1000) / 1000))
        return (
            centred(channel("RC_MAP_ROLL")),
            centred(channel("RC_MAP_PITCH")),
            centred(channel("RC_MAP_YAW")),
            throttle,
        )

    def _rc_input(self, t: float) -> tuple[int, ...]:
        """Flavour hook: the RC channels the autopilot flies on (us), () while RC is lost."""
        return self._rc if t - self._rc_t <= RC_LOSS_S else ()

    @staticmethod
    def _deadzone(stick: float) -> float:
        if abs(stick) <= STICK_DEADZONE:
            return 0.0
        return math.copysign((abs(stick) - STICK_DEADZONE) / (1 - STICK_DEADZONE), stick)

    def _control(self, t: float) -> RotorCommand:
        if not self.armed:
            return RotorCommand(0.0, 0.0, self.attitude_estimate[2], 0.0)
        if self.mode == Px4Mode.OFFBOARD:
            return self._offboard(t)
        roll_s, pitch_s, yaw_s, throttle = self._sticks(t)
        if not self.mode.is_auto:  # the pilot has the sticks
            self._yaw_sp += math.radians(float(self._param("MPC_MAN_Y_MAX"))) * yaw_s * self.dt
        tilt = math.radians(float(self._param("MPC_TILTMAX_AIR")))
        if self.mode.is_manual:
            hover = float(self._param("MPC_THR_HOVER"))  # mid stick hovers (PX4's thrust curve)
            frac = (
                2 * throttle * hover if throttle < 0.5 else hover + (2 * throttle - 1) * (1 - hover)
            )
            return RotorCommand(
                roll_s * tilt, -pitch_s * tilt, self._yaw_sp, frac * self.max_thrust_n
            )
        climb = self._deadzone(2 * throttle - 1)
        if self.landed and climb <= 0 and self.mode in (Px4Mode.ALTCTL, Px4Mode.POSCTL):
            return self._idle()
        if self.mode == Px4Mode.AUTO_LAND and self.landed:
            return self._idle()
        return self._cascade(self._mode_setpoint(roll_s, pitch_s, climb, tilt))

    def _idle(self) -> RotorCommand:
        """On the ground and not asked to climb: spin at idle, forget the holds."""
        self._vel_integral[:] = 0.0
        self._hold[:] = math.nan
        return RotorCommand(0.0, 0.0, self._yaw_sp, 0.1 * self.mass_kg * GRAVITY_MPS2)

    def _mode_setpoint(self, roll_s: float, pitch_s: float, climb: float, tilt: float) -> Setpoint:
        p = self.estimator.position
        if self.mode == Px4Mode.AUTO_TAKEOFF:
            up = float(self._param("MPC_TKO_SPEED"))
            return _setpoint(self._takeoff_target, yaw=self._yaw_sp, up=up)
        if self.mode == Px4Mode.AUTO_LOITER:
            self._hold = np.where(np.isnan(self._hold), p, self._hold)
            return _setpoint(self._hold, yaw=self._yaw_sp)
        if self.mode == Px4Mode.AUTO_LAND:
            if self.estimator.xy_valid:
                self._hold[:2] = np.where(np.isnan(self._hold[:2]), p[:2], self._hold[:2])
            land = float(self._param("MPC_LAND_SPEED"))
            return _setpoint(
                (self._hold[0], self._hold[1], math.nan), (0, 0, land), yaw=self._yaw_sp
            )
        # Altitude and Position modes: the throttle stick climbs, centred it holds altitude
        pos, vel, acc = np.full(3, math.nan), np.full(3, math.nan), np.zeros(3)
        if climb:
            self._hold[2] = math.nan
            vel[2] = -climb * float(
                self._param("MPC_Z_VEL_MAX_UP" if climb > 0 else "MPC_Z_VEL_MAX_DN")
            )
        else:
            self._hold[2] = p[2] if math.isnan(self._hold[2]) else self._hold[2]
            pos[2] = self._hold[2]
        forward, right = self._deadzone(pitch_s), self._deadzone(roll_s)
        if self.mode == Px4Mode.ALTCTL:  # sticks tilt the vehicle, nothing holds it
            acc[:2] = _heading_to_ned(
                GRAVITY_MPS2 * math.tan(forward * tilt),
                GRAVITY_MPS2 * math.tan(right * tilt),
                self._yaw_sp,
            )
        elif forward or right:
            self._hold[:2] = math.nan
            vmax = float(self._param("MPC_VEL_MANUAL"))
            vel[:2] = _heading_to_ned(forward * vmax, right * vmax, self._yaw_sp)
        else:
            self._hold[:2] = np.where(np.isnan(self._hold[:2]), p[:2], self._hold[:2])
            pos[:2] = self._hold[:2]
        return Setpoint(pos, vel, acc, self._yaw_sp)

    def _offboard(self, _t: float) -> RotorCommand:
        sp = self._offboard_sp
        if isinstance(sp, AttitudeSetpoint):
            return RotorCommand(sp.roll, sp.pitch, sp.yaw, sp.thrust * self.max_thrust_n)
        if math.isfinite(self._offboard_yaw_rate):
            self._yaw_sp += self._offboard_yaw_rate * self.dt
        elif math.isfinite(sp.yaw):
            self._yaw_sp = sp.yaw
        return self._cascade(Setpoint(sp.position, sp.velocity, sp.acceleration, self._yaw_sp))

    def _cascade(self, sp: Setpoint) -> RotorCommand:
        """Position P -> velocity PI -> acceleration -> tilt and thrust (world NED)."""
        p, v = self.estimator.position, self.estimator.velocity
        kp = self._per_axis("MPC_XY_P", "MPC_Z_P")
        kv = self._per_axis("MPC_XY_VEL_P_ACC", "MPC_Z_VEL_P_ACC")
        ki = self._per_axis("MPC_XY_VEL_I_ACC", "MPC_Z_VEL_I_ACC")
        held = np.isfinite(sp.position)
        vel_sp = np.where(
            held,
            kp * (np.where(held, sp.position, 0) - p) + np.nan_to_num(sp.velocity),
            sp.velocity,
        )
        speed = math.hypot(np.nan_to_num(vel_sp[0]), np.nan_to_num(vel_sp[1]))
        vmax = float(self._param("MPC_XY_VEL_MAX"))
        if speed > vmax:
            vel_sp[:2] *= vmax / speed
        up = sp.max_up_mps if sp.max_up_mps is not None else float(self._param("MPC_Z_VEL_MAX_UP"))
        vel_sp[2] = min(max(vel_sp[2], -up), float(self._param("MPC_Z_VEL_MAX_DN")))
        active = np.isfinite(vel_sp)
        error = np.where(active, vel_sp - v, 0.0)
        self._vel_integral = np.where(
            active, np.clip(self._vel_integral + ki * error * self.dt, -3, 3), 0.0
        )
        accel = sp.acceleration + np.where(active, kv * error + self._vel_integral, 0.0)
        tilt = math.radians(float(self._param("MPC_TILTMAX_AIR")))
        return tilt_and_thrust(accel, sp.yaw, self.mass_kg, tilt, self.max_thrust_n)

    def _per_axis(self, horizontal: str, vertical: str) -> np.ndarray:
        """A gain per NED axis from its horizontal and vertical parameters."""
        xy, z = float(self._param(horizontal)), float(self._param(vertical))
        return np.array([xy, xy, z])

    # ------------------------------------------------------------------ sending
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


def for_vehicle(
    vehicle: VehicleSim,
    *,
    listen_port: int,
    companion_port: int | None = None,
    mock_class: type[MockPx4] = MockPx4,
    **kwargs,
) -> MockPx4:
    """A MockPx4 (or the flavour mock_class) flying a VehicleSim: mass, thruster count, dt and
    rest height from it."""
    return mock_class(
        vehicle_step=vehicle.step,
        listen_port=listen_port,
        companion_port=companion_port,
        mass_kg=vehicle.mass,
        n_thrusters=len(vehicle.vehicle.thrusters),
        dt=vehicle.dt,
        rest_height_m=vehicle.airframe.rest_height_m,
        **kwargs,
    )


def serve(argv: list[str] | None, *, prog: str, name: str, make=for_vehicle) -> int:
    """The command line of a mock autopilot: make(vehicle, listen_port=, companion_port=,
    seed=) flying the simulated vehicle in the paper's lab, in real time until Ctrl-C."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description=f"Run the mock {name} on loopback UDP, flying the simulated vehicle "
        "in the paper's lab (real time, Ctrl-C to stop).",
    )
    parser.add_argument("--port", type=int, default=14580, help="UDP port it listens on")
    parser.add_argument(
        "--companion-port", type=int, default=None, help="UDP port it also sends to"
    )
    parser.add_argument("--config", default=None, help="vehicle configuration (TOML)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        config = load_config(args.config)
    except ConfigError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    vehicle = VehicleSim(config.vehicle, paper_lab(), seed=args.seed)
    mock = make(vehicle, listen_port=args.port, companion_port=args.companion_port, seed=args.seed)
    print(f"mock {name} on udp 127.0.0.1:{mock.port}: connect with udpout://127.0.0.1:{mock.port}")
    try:
        mock.run_realtime(threading.Event())
    except KeyboardInterrupt:
        return 130
    finally:
        mock.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    return serve(argv, prog="python -m sim.mocks.px4", name="PX4 autopilot")


if __name__ == "__main__":
    sys.exit(main())
