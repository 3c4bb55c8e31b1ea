"""Be ArduCopter's physics: the project's simulated vehicle behind ArduPilot SITL's JSON
interface (``--model JSON:127.0.0.1``; ArduPilot's libraries/SITL/SIM_JSON.cpp and
libraries/SITL/examples/JSON/readme.md).

SITL sends, every physics frame, one UDP datagram to 127.0.0.1:9002+10*INSTANCE from its own
port: little-endian ``uint16 magic`` (18458 with 16 channels, 29569 with 32 when
SERVO_32_ENABLE = 1), ``uint16 frame_rate`` (Hz, SIM_RATE_HZ), ``uint32 frame_count`` (+1 a
frame, back to 0 when SITL restarts; the same count again is SITL's resend after 1 s without
an answer), ``uint16 pwm[16|32]`` (us). ``ArduPilotJsonPhysics`` answers each frame with one
JSON line to the sender, which SITL waits for (lockstep):
``{"timestamp": s, "imu": {"gyro": [p, q, r], "accel_body": [x, y, z]}, "position": [n, e,
d], "velocity": [vn, ve, vd], "quaternion": [w, x, y, z]}``, body FRD, world NED from SITL's
home (--home). SITL's own parser is a strstr/sscanf one: the keys are found by name and each
value must follow ``"key":`` at once, so the line is compact JSON (no spaces).

One frame, one vehicle step (``sim.physics.vehicle.VehicleSim.step_motors``) of 1/SIM_RATE_HZ
(2.5 ms at the 400 Hz of sitl_configs/ardupilot_nwps_physics.parm, two frames a 200 Hz
main loop): SERVO1-4 are the rotors,
ArduCopter's quad X (FRAME_TYPE 1: 1 front right CCW, 2 rear left CCW, 3 front left CW, 4
rear right CW, the order of ``x930_quad``), 1000-2000 us as 0..1 of each rotor's thrust;
SERVO9-12 are the thrusters (the companion's Lua script sitl_configs/scripts/nwps_thrusters.lua,
1500 us +- 500 us x command) in [[vehicle.thrusters]] order. The accelerometer and gyroscope
sent are ``sim.physics.sensor_models.ImuModel``'s (the datasheets' noise on the truth); SITL
makes its barometer, magnetometer (and GNSS, off here) from the position and attitude itself.
SITL paces itself to the wall clock (``--speedup 1``), so this side only measures its lag.

A datagram that is not a servo frame (another magic, or a size other than its magic's) is
dropped and counted (``stats.dropped``), never answered.

Frames: body FRD, world local NED with its origin at SITL's home (the wall's world).
"""

from __future__ import annotations

import contextlib
import json
import socket
import struct
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from sim.firmware.physics import LockstepPhysics
from sim.interfaces import TruthState
from sim.mocks.link import euler_to_quaternion
from sim.physics.sensor_models import ImuModel
from sim.physics.vehicle import RotorLayout, VehicleSim, rng_for
from sim.sensor_rig import SensorRig

JSON_PORT = 9002  # + 10 * INSTANCE
MAGIC_16, MAGIC_32 = 18458, 29569
CHANNELS = {MAGIC_16: 16, MAGIC_32: 32}
HEADER = struct.Struct("<HHI")  # magic, frame_rate, frame_count
JSON_PHYSICS_DT_S = 0.0025  # one step a frame at SIM_RATE_HZ 400 (2 a 200 Hz main loop)
MOTOR_CHANNELS = (0, 1, 2, 3)  # SERVO1-4, 0-based
THRUSTER_CHANNELS = (8, 9, 10, 11)  # SERVO9-12 (ardupilot_nwps.parm, nwps_thrusters.lua)
PWM_MIN_US, PWM_MAX_US = 1000, 2000  # motors (MOT_PWM_MIN/MAX 0: RC3's 1000-2000 us)
THRUSTER_TRIM_US, THRUSTER_RANGE_US = 1500, 500  # nwps_thrusters.lua


@dataclass(frozen=True)
class ServoFrame:
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]


def parse_servo_frame(data: bytes) -> ServoFrame | str:
    """One SITL servo datagram -> ServoFrame, or why it is not one (a short string)."""
    if len(data) < HEADER.size:
        return "short"
    magic, frame_rate, frame_count = HEADER.unpack_from(data)
    channels = CHANNELS.get(magic)
    if channels is None:
        return "bad magic"
    if len(data) != HEADER.size + 2 * channels:
        return "short" if len(data) < HEADER.size + 2 * channels else "long"
    pwm = struct.unpack_from(f"<{channels}H", data, HEADER.size)
    return ServoFrame(frame_rate, frame_count, pwm)


def servo_frame_bytes(pwm_us: Sequence[int], frame_count: int, frame_rate_hz: int = 400) -> bytes:
    """What SITL sends (16 or 32 channels): for tests and tools."""
    magic = {16: MAGIC_16, 32: MAGIC_32}[len(pwm_us)]
    return HEADER.pack(magic, frame_rate_hz, frame_count) + struct.pack(f"<{len(pwm_us)}H", *pwm_us)


def split_pwm(
    pwm_us: Sequence[int],
    motor_channels: Sequence[int] = MOTOR_CHANNELS,
    thruster_channels: Sequence[int] = THRUSTER_CHANNELS,
) -> tuple[list[float], list[float]]:
    """PWM (us) -> (rotor outputs 0..1, thruster commands -1..1). No pulse (0 us: an output
    without a function, or SITL before its outputs start) is no thrust and no push."""

    def rotor(us: int) -> float:
        return min(max((us - PWM_MIN_US) / (PWM_MAX_US - PWM_MIN_US), 0.0), 1.0) if us else 0.0

    def thruster(us: int) -> float:
        if not us:
            return 0.0
        return min(max((us - THRUSTER_TRIM_US) / THRUSTER_RANGE_US, -1.0), 1.0)

    motors = [rotor(pwm_us[i]) for i in motor_channels]
    return motors, [thruster(pwm_us[i]) for i in thruster_channels]


def state_line(
    timestamp_s: float, gyro, accel_body, position_ned, velocity_ned, quaternion_wxyz
) -> bytes:
    """The JSON answer SITL parses (compact: its parser wants each value right after its
    key's colon), between newlines as SIM_JSON.cpp splits its input."""

    def floats(values) -> list[float]:
        return [float(x) for x in values]

    message = {
        "timestamp": float(timestamp_s),
        "imu": {"gyro": floats(gyro), "accel_body": floats(accel_body)},
        "position": floats(position_ned),
        "velocity": floats(velocity_ned),
        "quaternion": floats(quaternion_wxyz),
    }
    return b"\n" + json.dumps(message, separators=(",", ":"), allow_nan=False).encode() + b"\n"


class ArduPilotJsonPhysics(LockstepPhysics):
    """The simulated vehicle as ArduPilot SITL's JSON physics on UDP 9002+10*instance
    (bound from __init__, so before SITL starts). ``start()`` serves on a thread;
    ``state`` is the newest truth; ``stop()`` ends it."""

    name = "ardupilot-json-physics"
    pace = False  # SITL sleeps to its frame time itself (--speedup 1)

    def __init__(
        self,
        vehicle: VehicleSim,
        layout: RotorLayout,
        *,
        instance: int,
        seed: int,
        thruster_channels: Sequence[int] = THRUSTER_CHANNELS,
        sensors: SensorRig | None = None,
        on_step: Callable[[TruthState], None] | None = None,
    ):
        super().__init__(vehicle, layout, sensors=sensors, on_step=on_step)
        if len(thruster_channels) != len(self.thrusters):
            raise ValueError(
                f"{len(thruster_channels)} thruster channels for {len(self.thrusters)} thrusters"
            )
        self.thruster_channels = tuple(thruster_channels)
        self.imu = ImuModel(rng_for(seed, "ardupilot-imu"))
        self.port = JSON_PORT + 10 * instance
        self.frame_rate_hz = 0  # the newest frame's (SIM_RATE_HZ)
        self.pwm_us: tuple[int, ...] = ()  # the newest frame's
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", self.port))
        self._sock.settimeout(0.2)
        self._last_count: int | None = None
        self._t0 = 0.0  # the vehicle's time when this SITL connected: its timestamps from 0
        self._answer = b""

    @property
    def thruster_pwm_us(self) -> list[int]:
        """The thruster channels' PWM (us) in the newest frame (none before the first)."""
        return [self.pwm_us[c] for c in self.thruster_channels] if self.pwm_us else []

    def firmware_env(self, _mass_kg: float) -> dict[str, str]:
        return {}

    @staticmethod
    def firmware_args() -> tuple[str, ...]:
        """arducopter-sitl RUNDIR INSTANCE "" --model JSON:127.0.0.1: no EXTRA.parm, and a
        second --model after the script's own ``--model quad`` (SITL's getopt loop keeps the
        last)."""
        return ("", "--model", "JSON:127.0.0.1")

    def _close(self) -> None:
        self._sock.close()

    def _serve(self) -> None:
        while not self._stop.is_set():
            try:
                data, sender = self._sock.recvfrom(1024)
            except TimeoutError:
                continue
            answer = self.on_datagram(data)
            if answer is not None:
                with contextlib.suppress(OSError):  # SITL gone between its frame and this
                    self._sock.sendto(answer, sender)

    def on_datagram(self, data: bytes) -> bytes | None:
        """One datagram from SITL -> the answer to send back, or None (dropped)."""
        frame = parse_servo_frame(data)
        if isinstance(frame, str):
            self.stats.drop(frame)
            return None
        needed = max((*self.thruster_channels, *range(len(self.layout.rotors))), default=0)
        if needed >= len(frame.pwm_us):
            self.stats.drop("too few channels")
            return None
        if self._last_count is not None and frame.frame_count == self._last_count:
            self.stats.resent += 1  # SITL's resend: the same answer, no step
            return self._answer
        if self._last_count is None or frame.frame_count < self._last_count:
            self._connect()
        self._last_count = frame.frame_count
        self.frame_rate_hz, self.pwm_us = frame.frame_rate_hz, frame.pwm_us
        self.stats.controls += 1
        self.motors, self.thrusters = split_pwm(
            frame.pwm_us, range(len(self.layout.rotors)), self.thruster_channels
        )
        self.stats.armed = any(m > 0 for m in self.motors)
        self.vehicle.step_motors(self.layout, self.motors, self.thrusters)
        self.stats.steps += 1
        self._answer = self._state_line()
        self._after_step()
        return self._answer

    def _connect(self) -> None:
        """A (re)started SITL: its clock starts at the first timestamp it is sent."""
        self.stats.connections += 1
        self._t0 = self.vehicle.t
        self._reset_outputs()
        self._begin_pacing()

    def _state_line(self) -> bytes:
        v = self.vehicle
        accel, gyro, _, _ = self.imu.sample(v.specific_force_frd, v.w, np.zeros(3), 0.0)
        q = euler_to_quaternion(*v.state.attitude_rpy)
        return state_line(v.t - self._t0, gyro, accel, v.p, v.v, q)
