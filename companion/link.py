"""The autopilot link: MAVSDK 4.x (native binding) for connection, telemetry, offboard and mocap;
its raw-message plugin (MavlinkDirect) for RC_CHANNELS, HEARTBEAT (times, mode, armed), the
accelerometer (HIGHRES_IMU or SCALED_IMU), DISTANCE_SENSOR, NAMED_VALUE_FLOAT, STATUSTEXT,
EXTENDED_SYS_STATE, DO_SET_MODE, the streamed DO_SET_ACTUATOR (PX4's actuators, or ArduPilot's
thruster script), and SET_GPS_GLOBAL_ORIGIN.

PX4 or ArduPilot ([link].autopilot, companion.settings.Flavour); where they differ:
- entering the horizontal modes: PX4 OFFBOARD through MAVSDK's offboard.start(); ArduCopter
  GUIDED_NOGPS by DO_SET_MODE (MAVSDK's offboard plugin does not know it). Both fly the same
  SET_ATTITUDE_TARGET stream, which MAVSDK repeats at 20 Hz.
- vision: ArduPilot builds an attitude from VISION_POSITION_ESTIMATE's roll, pitch and yaw
  (GCS_MAVLINK::handle_vision_position_estimate), so NaN angles would poison it: it gets the
  autopilot's own roll and pitch. PX4 gets NaN ("unknown").
- ArduPilot has no local position without GNSS until its EKF origin is set
  (SET_GPS_GLOBAL_ORIGIN, repeated until GPS_GLOBAL_ORIGIN comes back).
- identity: PX4, MAVSDK's companion default; ArduPilot, the vehicle's own system id
  ([link].autopilot_system_id = SYSID_THISMAV) and component MAV_COMP_ID_ONBOARD_COMPUTER
  (191), so that the companion is never taken for the ground station (MAV_GCS_SYSID, 4.7;
  SYSID_MYGCS before):
  ArduPilot's GCS failsafe keeps watching the real one. MavlinkDirect sends every message with
  this MAVSDK instance's id (a system_id in the message is ignored), so that is set at connect.

Two rules from ../shared/notes/autopilot-facts.md shape it:
- MAVSDK's asyncio subscriptions queue without bound, so a busy loop would read stale bursts.
  Telemetry is therefore taken with the synchronous plugins' callbacks, which only store the
  newest value and its arrival time (``LinkState``); the control loop reads the newest.
- Per-tick sends (vision, attitude setpoint, actuators, distance sensors) go through the
  synchronous plugins too: they only queue a message, and an executor hop per message would
  cost more than the send. Calls that wait for an ack (offboard start/stop, set mode) use the
  asyncio plugins.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import threading
import time
from dataclasses import dataclass, field

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.logging import LogLevel, log_subscribe
from mavsdk.plugins.mavlink_direct import MavlinkDirect, MavlinkDirectError, MavlinkMessage
from mavsdk.plugins.mocap import (
    AngleBody,
    Covariance,
    Mocap,
    PositionBody,
    VisionPositionEstimate,
)
from mavsdk.plugins.offboard import Attitude, Offboard
from mavsdk.plugins.telemetry import Telemetry

from companion.settings import LinkSettings
from sensors.readings import ACCEL_WINDOW_S, AccelMean

MAV_CMD_DO_SET_MODE = 176
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_MODE_FLAG_SAFETY_ARMED = 128
PX4_DEFAULT = LinkSettings()
MAV_COMP_ID_ONBOARD_COMPUTER = 191  # the companion's component id on ArduPilot
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_LANDING = 4
ORIGIN_RETRY_S = 1.0
# rad^2: roll/pitch are the autopilot's own, yaw its heading plus the LIDAR offset; ArduPilot
# floors the angle error at VISO_YAW_M_NSE (0.2 rad) anyway and, with the compass as its yaw
# source, does not fuse it.
ARDUPILOT_ANGLE_VARIANCE = 0.1**2
# What the tick reads, at PX4's default rates: ATTITUDE, LOCAL_POSITION_NED, RC_CHANNELS,
# EXTENDED_SYS_STATE (landed or flying).
# SYS_STATUS (the RC receiver's health: ArduPilot's RC_CHANNELS go on at 20 Hz with the last
# values when the receiver is lost, measured on 4.7; this bit drops within 1-2 s).
ARDUPILOT_STREAMS = {30: 50.0, 32: 30.0, 65: 20.0, 245: 2.0, 1: 5.0}
MAV_SYS_STATUS_SENSOR_RC_RECEIVER = 0x10000
# The accelerometer for the estimator's prediction, asked of both flavours at the flavour's
# imu_rate_hz (PX4 streams it unasked at 50 Hz in onboard mode only; ArduPilot only when asked)
# and averaged over sensors.readings.ACCEL_WINDOW_S: the estimator integrates one mean per window.
IMU_RETRY_S = 2.0  # the accelerometer silent this long: ask for its stream again
MAV_SENSOR_ROTATION_NONE = 0  # forward-facing
MAV_DISTANCE_SENSOR_LASER = 0
ACK_WAIT_S = 3.0  # MAVSDK retries a command for about 1.5 s before it reports TIMEOUT


class LinkError(Exception):
    """The autopilot cannot be reached or refused a request; the message says which."""


@dataclass
class LinkState:
    """Newest values from the autopilot, each with its arrival time (monotonic s).

    Written by MAVSDK's callback thread, read by the control loop: every field is replaced
    whole (a tuple or a float), which is atomic in CPython.
    """

    heartbeat_t: float = -math.inf
    attitude: tuple[float, float, float] | None = None  # roll, pitch, yaw (rad), FRD/NED
    attitude_t: float = -math.inf
    flight_mode: str = "UNKNOWN"  # the autopilot's mode name (companion.settings.Flavour)
    armed: bool = False
    in_air: bool = False  # EXTENDED_SYS_STATE: in the air or landing; not known: False
    rc_channels: tuple[int, ...] = ()
    rc_t: float = -math.inf
    # SYS_STATUS: the RC receiver present and enabled, and whether healthy (None: not reported)
    rc_receiver_ok: bool | None = None
    # The autopilot's own local position and velocity (LOCAL_POSITION_NED: its EKF, which
    # fuses our vision with its IMU and baro/rangefinder), world NED, m and m/s.
    local_ned: tuple[float, float, float, float, float, float] | None = None
    local_t: float = -math.inf
    origin_set: bool = False  # the autopilot has confirmed its EKF origin (GPS_GLOBAL_ORIGIN)
    # The accelerometer: specific force (m/s^2, body FRD), about (0, 0, -9.81) level at rest;
    # None while the autopilot sends none (older firmware: the estimator does without).
    accel_frd: tuple[float, float, float] | None = None
    accel_t: float = -math.inf
    counters: dict = field(
        default_factory=lambda: {
            "rc": 0,
            "heartbeat": 0,
            "attitude": 0,
            "accel": 0,
            "accel_dropped": 0,
        }
    )
    send_errors: dict = field(default_factory=dict)  # per-tick sends MAVSDK refused, by kind
    last_send_error: str = ""


class AutopilotLink:
    """One MAVLink connection to the autopilot (system [link].autopilot_system_id, component
    1). ``settings`` gives the autopilot flavour, the EKF origin, the ground station's id."""

    def __init__(self, url: str, *, clock=time.monotonic, settings: LinkSettings = PX4_DEFAULT):
        self.url = url
        self.clock = clock
        self.settings = settings
        self.flavour = settings.flavour
        self.ardupilot = self.flavour.name == "ardupilot"
        self.target = settings.autopilot_system_id  # its MAV_SYS_ID; component 1
        self.state = LinkState()
        self._next_origin_t = -math.inf
        self._next_imu_request_t = -math.inf
        self._rc_health_before: bool | None = None  # the previous SYS_STATUS's RC bit
        self._mavsdk: Mavsdk | None = None
        self._system = None
        self._direct_sync: MavlinkDirect | None = None  # set once connected
        self._raw_subscriptions: list[tuple[str, object]] = []

    async def connect(self, timeout_s: float = 10.0) -> None:
        log_subscribe(_quiet_mavsdk_log)
        if self.ardupilot:
            config = Configuration.create_manual(self.target, MAV_COMP_ID_ONBOARD_COMPUTER, True)
        else:
            config = Configuration.create_with_component_type(ComponentType.COMPANION_COMPUTER)
        self._mavsdk = Mavsdk(config)
        try:
            await self._mavsdk.add_any_connection(self.url)
        except Exception as e:
            raise LinkError(f"cannot open {self.url}: {e}") from None
        self._system = await self._mavsdk.first_autopilot(timeout_s=timeout_s)
        if self._system is None:
            raise LinkError(f"no autopilot on {self.url} within {timeout_s:.0f} s")
        raw = self._system._system
        self._telemetry = Telemetry(raw)
        self._offboard_sync = Offboard(raw)
        self._mocap = Mocap(raw)
        self._direct_sync = MavlinkDirect(raw)
        self._subscribe()
        self.state.heartbeat_t = self.clock()  # first_autopilot has just heard one
        streams = {self.flavour.imu_message_id: self.flavour.imu_rate_hz}
        if self.ardupilot:  # ArduPilot streams what its SRn_ parameters say: ask for ours
            streams |= ARDUPILOT_STREAMS
        for message_id, rate_hz in streams.items():
            self.request_stream(message_id, rate_hz)
        self._next_imu_request_t = self.clock() + IMU_RETRY_S

    def _subscribe(self) -> None:
        s = self.state

        def on_attitude(euler, _):
            s.attitude = tuple(
                math.radians(a) for a in (euler.roll_deg, euler.pitch_deg, euler.yaw_deg)
            )
            s.attitude_t = self.clock()
            s.counters["attitude"] += 1

        def on_local(pv, _):
            p, v = pv.position, pv.velocity
            s.local_ned = (p.north_m, p.east_m, p.down_m, v.north_m_s, v.east_m_s, v.down_m_s)
            s.local_t = self.clock()

        def on_heartbeat(message, _):
            if message.system_id == self.target and message.component_id == 1:
                fields = json.loads(message.fields_json)
                s.flight_mode = self.flavour.mode_name(int(fields.get("custom_mode", -1)))
                s.armed = bool(int(fields.get("base_mode", 0)) & MAV_MODE_FLAG_SAFETY_ARMED)
                s.heartbeat_t = self.clock()
                s.counters["heartbeat"] += 1

        def on_extended_state(message, _):
            if message.system_id == self.target and message.component_id == 1:
                landed = int(json.loads(message.fields_json).get("landed_state", 0))
                s.in_air = landed in (MAV_LANDED_STATE_IN_AIR, MAV_LANDED_STATE_LANDING)

        def on_sys_status(message, _):
            if message.system_id == self.target and message.component_id == 1:
                health = rc_receiver_health(json.loads(message.fields_json))
                s.rc_receiver_ok = receiver_verdict(health, self._rc_health_before)
                self._rc_health_before = health

        def on_origin(message, _):
            if message.system_id == self.target and message.component_id == 1:
                s.origin_set = True

        def on_rc(message, _):
            fields = json.loads(message.fields_json)
            count = int(fields.get("chancount", 18))
            s.rc_channels = tuple(int(fields.get(f"chan{i}_raw", 65535)) for i in range(1, 19))
            if count == 0:
                s.rc_channels = ()
            s.rc_t = self.clock()
            s.counters["rc"] += 1

        mean = AccelMean(ACCEL_WINDOW_S, self.flavour.imu_rate_hz)

        def on_imu(fields, t):
            accel = accel_frd(fields, self.flavour.accel_to_mps2)
            if accel is None:
                s.counters["accel_dropped"] += 1
                return
            s.counters["accel"] += 1
            if mean.add(t, accel):  # the value first: a fresh time has a fresh value
                s.accel_frd, s.accel_t = mean.value, t

        self._telemetry.subscribe_attitude_euler(on_attitude)
        self._telemetry.subscribe_position_velocity_ned(on_local)
        self._direct_sync.subscribe_message("HEARTBEAT", on_heartbeat)
        self._direct_sync.subscribe_message("EXTENDED_SYS_STATE", on_extended_state)
        self._direct_sync.subscribe_message("SYS_STATUS", on_sys_status)
        if self.settings.ekf_origin is not None:
            self._direct_sync.subscribe_message("GPS_GLOBAL_ORIGIN", on_origin)
        self._direct_sync.subscribe_message("RC_CHANNELS", on_rc)
        self._subscribe_raw_now(self.flavour.imu_message, on_imu)
        for name, callback in self._raw_subscriptions:
            self._subscribe_raw_now(name, callback)

    def subscribe_raw(self, name: str, callback) -> None:
        """Every MAVLink message ``name`` from the autopilot to ``callback(fields, t)``: its
        fields as a dict and its arrival time (this link's clock), on MAVSDK's callback thread,
        which must not be held up (store the newest value, as LinkState does). May be called
        before ``connect``: the subscription then starts with the connection."""
        if self._direct_sync is None:
            self._raw_subscriptions.append((name, callback))
        else:
            self._subscribe_raw_now(name, callback)

    def _subscribe_raw_now(self, name: str, callback) -> None:
        def on_message(message, _):
            if message.system_id == self.target and message.component_id == 1:
                callback(json.loads(message.fields_json), self.clock())

        self._direct_sync.subscribe_message(name, on_message)

    # --- per-tick sends (non-blocking) ----------------------------------------------------

    def send_vision(
        self, time_usec: int, position_ned, yaw_rad: float, cov_ned, reset_counter: int
    ):
        """VISION_POSITION_ESTIMATE: position (world NED, m), yaw (rad) and the pose covariance
        (upper triangle of the 6x6 x,y,z,roll,pitch,yaw matrix: 21 values). Roll and pitch:
        NaN for PX4; the autopilot's own for ArduPilot, which must not get NaN, nor in the angle
        variances: it reduces them to an angle error and its constrain_float() flags a NaN as
        an internal error (AP_VisualOdom_MAV.cpp), which blocks arming."""
        roll = pitch = math.nan
        upper = _pose_covariance_upper(cov_ned)
        if self.ardupilot:
            roll, pitch = self.state.attitude[:2] if self.state.attitude else (0.0, 0.0)
            upper = _pose_covariance_upper(cov_ned, ARDUPILOT_ANGLE_VARIANCE)
        estimate = VisionPositionEstimate(
            time_usec=time_usec,
            position_body=PositionBody(*map(float, position_ned)),
            angle_body=AngleBody(float(roll), float(pitch), float(yaw_rad)),
            pose_covariance=Covariance(upper),
            reset_counter=reset_counter % 256,
        )
        self._guarded("vision", self._mocap.set_vision_position_estimate, estimate)

    def send_attitude_setpoint(
        self, roll_rad: float, pitch_rad: float, yaw_rad: float, thrust: float
    ):
        """SET_ATTITUDE_TARGET (FRD w.r.t. NED), thrust 0..1; MAVSDK re-sends it at 20 Hz."""
        degrees = (math.degrees(roll_rad), math.degrees(pitch_rad), math.degrees(yaw_rad))
        self._guarded(
            "attitude", self._offboard_sync.set_attitude, Attitude(*degrees, float(thrust))
        )

    def send_actuators(self, fields: dict) -> None:
        """A COMMAND_LONG (MAV_CMD_DO_SET_ACTUATOR, built by companion.thruster_output) streamed
        without waiting for the ack: MAVSDK's set_actuator waits, 2 s when the ack is lost.

        JSON cannot carry NaN ("leave unchanged"), so unused slots are left out, which the
        message then carries as 0: Actuator Set slots beside the thrusters must stay unassigned.
        """
        finite = {k: v for k, v in fields.items() if not (isinstance(v, float) and math.isnan(v))}
        self._send("COMMAND_LONG", finite)

    def keep_ekf_origin(self, now: float) -> None:
        """SET_GPS_GLOBAL_ORIGIN from [link].ekf_origin (when given), once a second until the
        autopilot reports its origin (GPS_GLOBAL_ORIGIN). Call it every tick."""
        if self.settings.ekf_origin is None or self.state.origin_set:
            return
        if now < self._next_origin_t:
            return
        self._next_origin_t = now + ORIGIN_RETRY_S
        lat, lon, alt = self.settings.ekf_origin
        fields = {
            "target_system": self.target,
            "latitude": round(lat * 1e7),
            "longitude": round(lon * 1e7),
            "altitude": round(alt * 1000),  # mm AMSL
            "time_usec": 0,
        }
        self._send("SET_GPS_GLOBAL_ORIGIN", fields, targeted=False)

    def keep_imu_stream(self, now: float) -> None:
        """Ask for the accelerometer stream again every IMU_RETRY_S while it is silent (the
        request at connect lost on a serial link, the autopilot rebooted): without it the
        estimator runs unaided. Call it every tick."""
        if now - self.state.accel_t < IMU_RETRY_S or now < self._next_imu_request_t:
            return
        self._next_imu_request_t = now + IMU_RETRY_S
        self.request_stream(self.flavour.imu_message_id, self.flavour.imu_rate_hz)

    def send_distance_sensor(self, sensor_id: int, range_m: float, time_boot_ms: int) -> None:
        """DISTANCE_SENSOR for one forward LIDAR (cm), so PX4 collision prevention sees the wall."""
        distance_cm = 0 if not math.isfinite(range_m) else int(round(range_m * 100))
        self._send(
            "DISTANCE_SENSOR",
            {
                "time_boot_ms": time_boot_ms,
                "min_distance": 30,
                "max_distance": 1200,
                "current_distance": distance_cm if distance_cm else 65535,
                "type": MAV_DISTANCE_SENSOR_LASER,
                "id": sensor_id,
                "orientation": MAV_SENSOR_ROTATION_NONE,
                "covariance": 4,  # cm^2: the TFMini's +-6 cm taken as 3 sigma
                "horizontal_fov": math.radians(2.3),
                "vertical_fov": math.radians(2.3),
                "signal_quality": 100 if distance_cm else 0,
            },
            targeted=False,
        )

    def send_named_float(self, name: str, value: float, time_boot_ms: int) -> None:
        self._send(
            "NAMED_VALUE_FLOAT",
            {"time_boot_ms": time_boot_ms, "name": name[:10], "value": float(value)},
            targeted=False,
        )

    def send_statustext(self, severity: int, text: str) -> None:
        self._send("STATUSTEXT", {"severity": int(severity), "text": text[:50]}, targeted=False)

    def request_stream(self, message_id: int, rate_hz: float) -> None:
        """Ask the autopilot to stream a message at rate_hz (MAV_CMD_SET_MESSAGE_INTERVAL),
        without waiting for the ack: the caller asks again while the message does not come.
        Nothing is sent before ``connect``; safe from any thread."""
        if self._direct_sync is None:
            return
        fields = {"command": MAV_CMD_SET_MESSAGE_INTERVAL, "confirmation": 0}
        params = (float(message_id), 1e6 / rate_hz, 0.0, 0.0, 0.0, 0.0, 0.0)
        self._send("COMMAND_LONG", fields | {f"param{i}": v for i, v in enumerate(params, 1)})

    def _send(self, name: str, fields: dict, *, targeted: bool = True) -> None:
        if targeted:
            fields = {"target_component": 1} | fields | {"target_system": self.target}
        message = MavlinkMessage(
            message_name=name,
            system_id=0,
            component_id=0,
            target_system_id=self.target if targeted else 0,
            target_component_id=1 if targeted else 0,
            fields_json=json.dumps(fields, allow_nan=True),
        )
        self._guarded(name, self._direct_sync.send_message, message)

    def _guarded(self, what: str, send, *args) -> None:
        """A per-tick send: MAVSDK raises when it has no system (the link is down). That is
        the heartbeat watchdog's business, not the control loop's: count it and go on."""
        try:
            send(*args)
        except Exception as e:  # MocapError, OffboardError, MavlinkDirectError, ...
            errors = self.state.send_errors
            errors[what] = errors.get(what, 0) + 1
            self.state.last_send_error = f"{what}: {type(e).__name__}: {_reason(e)}"

    # --- requests that wait for an ack ----------------------------------------------------

    async def start_offboard(self) -> None:
        """Into the mode the horizontal modes fly in (PX4 OFFBOARD, ArduCopter GUIDED_NOGPS);
        the attitude setpoint stream must already be running."""
        if self.ardupilot:
            await self.set_mode(self.flavour.offboard_mode)
            return
        try:
            await _on_own_thread(self._offboard_sync.start)  # the instance holding the setpoint
        except Exception as e:
            raise LinkError(f"offboard refused: {e}") from None
        self.state.flight_mode = "OFFBOARD"  # acked; the next HEARTBEAT (1 Hz) confirms it

    async def set_mode(self, mode: str) -> None:
        """DO_SET_MODE to a mode of the flavour by name (e.g. the pilot's previous "POSCTL")."""
        main, sub = self.flavour.modes[mode]
        fields = {
            "target_system": self.target,
            "target_component": 1,
            "command": MAV_CMD_DO_SET_MODE,
            "confirmation": 0,
            "param1": 1.0,  # MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            "param2": float(main),
            "param3": float(sub),
            **{f"param{i}": 0.0 for i in range(4, 8)},
        }
        command = MavlinkMessage("COMMAND_LONG", 0, 0, 1, 1, json.dumps(fields))
        try:
            ack = await _on_own_thread(self._direct_sync.send_command, command)
        except (MavlinkDirectError, LinkError) as e:  # no ack (TIMEOUT), no system, ...
            raise LinkError(f"mode {mode} not acknowledged: {_reason(e)}") from None
        result = json.loads(ack.fields_json or "{}").get("result") if ack is not None else None
        if result != 0:
            raise LinkError(f"mode {mode} refused (MAV_RESULT {result})")
        self.state.flight_mode = mode  # acked; the next HEARTBEAT (1 Hz) confirms it

    async def close(self) -> None:
        if self._mavsdk is not None:
            self._mavsdk.destroy() if hasattr(self._mavsdk, "destroy") else None
            self._mavsdk = None


async def _on_own_thread(call, *args, timeout_s: float = ACK_WAIT_S):
    """A MAVSDK call that waits for an ack, on a daemon thread of its own, for at most
    timeout_s. MAVSDK's own retries normally end it within a second or two, but a command sent
    while the link is down has been seen to wait for ever (mavsdk 4.1); on asyncio's executor
    that thread would keep the process from exiting after its safe stop."""
    loop = asyncio.get_running_loop()
    answer = loop.create_future()

    def settle(result, error) -> None:
        if answer.done():  # given up on already
            return
        answer.set_exception(error) if error is not None else answer.set_result(result)

    def work() -> None:
        try:
            result, error = call(*args), None
        except Exception as e:
            result, error = None, e
        with contextlib.suppress(RuntimeError):  # the loop has closed: nobody is waiting
            loop.call_soon_threadsafe(settle, result, error)

    threading.Thread(target=work, name=f"mavsdk-{call.__name__}", daemon=True).start()
    try:
        return await asyncio.wait_for(answer, timeout_s)
    except TimeoutError:
        raise LinkError(f"no answer within {timeout_s:.0f} s") from None


def _reason(error: Exception) -> str:
    """MAVSDK's error text without its "; origin: ...(<object at 0x...>)" tail, so that one
    kind of failure reads the same each time (the log records each new kind once)."""
    return str(error).splitlines()[0].split(";")[0]


def rc_receiver_health(fields: dict) -> bool | None:
    """SYS_STATUS's RC receiver bit: its health if the autopilot has one enabled, else None."""
    bit = MAV_SYS_STATUS_SENSOR_RC_RECEIVER
    present = int(fields.get("onboard_control_sensors_present", 0))
    enabled = int(fields.get("onboard_control_sensors_enabled", 0))
    if not present & enabled & bit:
        return None
    return bool(int(fields.get("onboard_control_sensors_health", 0)) & bit)


def receiver_verdict(health: bool | None, before: bool | None) -> bool | None:
    """Lost (False) only on two unhealthy SYS_STATUS in a row (0.2 s at 5 Hz): ArduCopter 4.7
    reported one as the ground station's overrides took over from SITL's receiver, with no
    radio failsafe (measured); a real loss stays unhealthy. One alone: not known (None)."""
    if health is False:
        return False if before is False else None
    return health


def accel_frd(fields: dict, to_mps2: float) -> tuple[float, float, float] | None:
    """The specific force (m/s^2, body FRD) of an IMU message's xacc, yacc, zacc fields in
    units of to_mps2 m/s^2; None if one is missing or not a finite number."""
    try:
        accel = tuple(float(fields[axis]) * to_mps2 for axis in ("xacc", "yacc", "zacc"))
    except (KeyError, TypeError, ValueError, OverflowError):
        return None
    return accel if all(math.isfinite(a) for a in accel) else None


def _quiet_mavsdk_log(level, _message, _file, _line) -> bool:
    """MAVSDK's own debug and info lines are noise on a vehicle; warnings and errors print."""
    return level in (LogLevel.DEBUG, LogLevel.INFO)


def _pose_covariance_upper(cov_ned, angle_variance: float = math.nan) -> list[float]:
    """Upper triangle (row-major, 21 values) of the 6x6 pose covariance; position block from the
    estimator (m^2), angles angle_variance (rad^2; NaN = unknown, which PX4 reads from the first
    angular term)."""
    full = [[0.0] * 6 for _ in range(6)]
    for i in range(3):
        for j in range(3):
            full[i][j] = float(cov_ned[i][j])
    full[3][3] = full[4][4] = full[5][5] = angle_variance
    return [full[i][j] for i in range(6) for j in range(i, 6)]
