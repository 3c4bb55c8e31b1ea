"""The virtual-world bridge of `nwps run --virtual-world SCENARIO`: the companion flies an
autopilot's own SITL (PX4 SIH, Gazebo, ArduPilot, or the mock PX4) beside a wall that exists
only in the simulator's world.

A thread in the companion's process feeds the companion's four TFMini ports and its Pozyx
port, which are pseudo-terminals (``sim.sensor_rig``), with frames synthesised from the
scenario's world (walls, anchors) and the vehicle pose that the autopilot itself reports:

- the simulator's ground truth when it arrives: HIL_STATE_QUATERNION (PX4 SIH publishes it,
  so does the mock) or, on ArduPilot, SIM_STATE (its SITL's physics: degE7 lat/lon, alt m,
  quaternion), which both stream from boot, before any EKF has a position, so the sensors
  start at once; its lat/lon/alt are placed in the world by the first sample, which is where
  the scenario starts the vehicle (``[initial]``): start the companion before take-off;
- from an autopilot that has not sent it within HIL_WAIT_S of the first request (Gazebo),
  LOCAL_POSITION_NED + ATTITUDE, taken as world NED (the autopilot's local origin is the
  world's). Never while the truth is only late (its first request may be lost: it is asked
  for every HIL_REQUEST_S until it streams), nor once it has come. This is a loop: the
  autopilot's local position is itself fed by the vision estimate that the companion makes
  from these very sensors, so an error in it is seen back as truth and never corrected; the
  ground truth has no such loop.

Faults (`nwps sitl --fault uwb_outage@T | sensors_lost@T`): whoever runs the bridge writes
the kinds to silence, one per line, to FAULTS_FILE in the companion's log directory:
``uwb_outage`` silences the Pozyx, ``lidar_dead`` every TFMini. The bridge reads it every
FAULTS_POLL_S.

Frames: world local NED (that of the scenario, ``sim/physics/world.py``), body FRD; SI units.
"""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from collections.abc import Callable
from pathlib import Path

from companion.link import AutopilotLink
from companion.logger import TickLog
from sensors.config import Config
from sim.scenario import Scenario
from sim.sensor_rig import LIDAR_PERIOD_S, SensorRig

EARTH_RADIUS_M = 6_371_000.0  # PX4's CONSTANTS_RADIUS_OF_EARTH
POSE_MAX_AGE_S = 0.2  # an older pose is not used: the sensors fall silent instead
HIL_STATE_QUATERNION_ID = 115
SIM_STATE_ID = 108
HIL_RATE_HZ = 50.0  # as SIH publishes it; asked for again every HIL_REQUEST_S while it is silent
HIL_REQUEST_S = 0.5  # a request sent before the link is up is lost: ask until it streams
HIL_WAIT_S = 5.0  # no ground truth this long from the first ask: an autopilot without it
LOG_EVERY = 2  # one row of virtual_world.csv per 2 LIDAR frames (50 Hz)
LOG_COLUMNS = ["t_mono", "source", "n", "e", "d", "roll", "pitch", "yaw", "wall_distance_m"]
FAULTS_FILE = "virtual_faults"  # in the log directory: the sensors to silence, one per line
FAULTS_POLL_S = 0.1
SENSOR_FAULTS = ("uwb_outage", "lidar_dead")


class VirtualWorldError(Exception):
    """The virtual world cannot be used with this configuration; the message says why."""


@dataclasses.dataclass(frozen=True)
class Pose:
    """A body pose: position world NED (m), roll, pitch, yaw (rad, FRD w.r.t. NED)."""

    position_ned: tuple[float, float, float]
    attitude_rpy: tuple[float, float, float]
    source: str  # "hil" (HIL_STATE_QUATERNION, SIM_STATE) | "local" (LOCAL_POSITION_NED + ATTITUDE)


def rpy_from_quaternion(q) -> tuple[float, float, float]:
    """Quaternion [w, x, y, z] (body FRD w.r.t. NED) -> ZYX Euler roll, pitch, yaw (rad)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


@dataclasses.dataclass(frozen=True)
class GeoAnchor:
    """Ties HIL_STATE_QUATERNION's lat/lon/alt to world NED: the geodetic point (degE7, degE7,
    mm, as the message carries them) that is at ``ned`` (m), on a flat Earth around it."""

    lat_e7: int
    lon_e7: int
    alt_mm: int
    ned: tuple[float, float, float]

    def to_ned(self, lat_e7: int, lon_e7: int, alt_mm: int) -> tuple[float, float, float]:
        to_rad = math.radians(1e-7)
        north = (lat_e7 - self.lat_e7) * to_rad * EARTH_RADIUS_M
        east = (lon_e7 - self.lon_e7) * to_rad * EARTH_RADIUS_M * math.cos(self.lat_e7 * to_rad)
        down = -(alt_mm - self.alt_mm) / 1000.0
        n0, e0, d0 = self.ned
        return n0 + north, e0 + east, d0 + down


def hil_fields(fields: dict) -> tuple[tuple[int, int, int], tuple[float, ...]]:
    """HIL_STATE_QUATERNION -> (lat degE7, lon degE7, alt mm), quaternion [w, x, y, z]."""
    geodetic = tuple(int(fields[k]) for k in ("lat", "lon", "alt"))
    return geodetic, tuple(float(v) for v in fields["attitude_quaternion"])


def sim_state_fields(fields: dict) -> tuple[tuple[int, int, int], tuple[float, ...]]:
    """ArduPilot's SIM_STATE -> the same: lat/lon degE7 (lat_int/lon_int, else the float
    degrees), alt m -> mm, q1..q4 = [w, x, y, z] (body FRD w.r.t. NED)."""
    lat = int(fields.get("lat_int") or round(float(fields["lat"]) * 1e7))
    lon = int(fields.get("lon_int") or round(float(fields["lon"]) * 1e7))
    alt = round(float(fields["alt"]) * 1000)
    return (lat, lon, alt), tuple(float(fields[f"q{i}"]) for i in range(1, 5))


@dataclasses.dataclass(frozen=True)
class TruthMessage:
    """The SITL's ground-truth message: its name and id, and its decoder."""

    name: str
    message_id: int
    decode: Callable[[dict], tuple[tuple[int, int, int], tuple[float, ...]]]


TRUTH_MESSAGES = {
    "px4": TruthMessage("HIL_STATE_QUATERNION", HIL_STATE_QUATERNION_ID, hil_fields),
    "ardupilot": TruthMessage("SIM_STATE", SIM_STATE_ID, sim_state_fields),
}


class PoseSource:
    """The newest pose the autopilot reports (see the module docstring for which, and why).

    The truth message comes through the link's raw subscription (its callback only stores
    the newest message), asked for while it does not come (PX4 streams it on request only);
    LOCAL_POSITION_NED and ATTITUDE are the link's own LinkState.
    """

    def __init__(self, link: AutopilotLink, start_ned, truth: TruthMessage = TRUTH_MESSAGES["px4"]):
        self.link = link
        self.truth = truth
        self.start_ned = tuple(float(v) for v in start_ned)
        self.anchor: GeoAnchor | None = None
        self.dropped = 0  # truth messages with missing or corrupt fields
        self._hil: tuple[tuple, float] | None = None
        self._next_request = -math.inf
        self._first_request = math.inf
        link.subscribe_raw(truth.name, self._on_hil)

    def _on_hil(self, fields: dict, t: float) -> None:
        """MAVSDK's thread: keep the newest sound sample (lat, lon, alt, quaternion)."""
        try:
            geodetic, q = self.truth.decode(fields)
        except (KeyError, TypeError, ValueError, OverflowError):
            self.dropped += 1
            return
        if len(q) != 4 or not all(map(math.isfinite, q)) or abs(math.hypot(*q) - 1.0) > 0.01:
            self.dropped += 1
            return
        self._hil = ((geodetic, q), t)

    def pose(self, now: float) -> Pose | None:
        hil = self._hil
        if hil is not None and now - hil[1] <= POSE_MAX_AGE_S:
            return self._from_hil(*hil[0])
        if now >= self._next_request:
            self.link.request_stream(self.truth.message_id, HIL_RATE_HZ)
            self._next_request = now + HIL_REQUEST_S
            self._first_request = min(self._first_request, now)
        if hil is not None or now - self._first_request < HIL_WAIT_S:
            return None  # the truth is late or has gone silent: the sensors fall silent too
        s = self.link.state
        fresh = now - s.local_t <= POSE_MAX_AGE_S and now - s.attitude_t <= POSE_MAX_AGE_S
        if fresh and s.local_ned is not None and s.attitude is not None:
            return Pose(tuple(s.local_ned[:3]), tuple(s.attitude), "local")
        return None

    def _from_hil(self, geodetic: tuple[int, int, int], q: tuple) -> Pose:
        if self.anchor is None:
            self.anchor = GeoAnchor(*geodetic, self.start_ned)
        return Pose(self.anchor.to_ned(*geodetic), rpy_from_quaternion(q), "hil")


def require_tilt(config: Config) -> None:
    """An autopilot SITL has no side thrusters: VirtualWorldError unless propulsion = "tilt"."""
    if config.vehicle.propulsion != "tilt":
        raise VirtualWorldError(
            f'--virtual-world needs [vehicle].propulsion = "tilt" (an autopilot SITL has no '
            f'side thrusters), {config.source} has "{config.vehicle.propulsion}"'
        )


def read_faults(path: Path | None) -> frozenset[str]:
    """The sensor faults FAULTS_FILE asks for (unknown lines ignored); none without it."""
    try:
        lines = path.read_text().split() if path is not None else []
    except OSError:
        return frozenset()
    return frozenset(line for line in lines if line in SENSOR_FAULTS)


def write_faults(log_dir: Path, kinds) -> None:
    """Ask the bridge of the companion logging to log_dir to silence these sensors."""
    unknown = set(kinds) - set(SENSOR_FAULTS)
    if unknown:
        raise ValueError(f"not a virtual sensor fault: {sorted(unknown)}")
    path = Path(log_dir) / FAULTS_FILE
    path.with_suffix(".tmp").write_text("\n".join(sorted(kinds)) + "\n")
    path.with_suffix(".tmp").replace(path)  # whole, never half written


class VirtualWorld:
    """The bridge: a SensorRig in the scenario's world, fed from a PoseSource by a thread."""

    def __init__(self, scenario: Scenario, config: Config, *, clock=time.monotonic):
        require_tilt(config)
        self.scenario = scenario
        self.clock = clock
        self.rig = SensorRig(config, scenario.world, scenario.seed)
        self.frames = {"hil": 0, "local": 0}  # LIDAR frame sets sent, by pose source
        self.source: PoseSource | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._log: TickLog | None = None
        self._faults_path: Path | None = None
        self.silenced: frozenset[str] = frozenset()  # of SENSOR_FAULTS

    def companion_config(self, config: Config) -> Config:
        """``config`` with the bridge's pseudo-terminals as the LIDAR and Pozyx ports."""
        lidars = tuple(
            dataclasses.replace(m, port=path)
            for m, path in zip(config.lidars, self.rig.lidar_paths, strict=True)
        )
        uwb = dataclasses.replace(config.uwb, port=self.rig.pozyx.path)
        return dataclasses.replace(config, lidars=lidars, uwb=uwb)

    def start(self, link: AutopilotLink, log_dir: Path) -> None:
        """Subscribe to the pose on ``link`` (before or after it connects) and start feeding
        the sensors; the pose used is logged to ``log_dir/virtual_world.csv``."""
        truth = TRUTH_MESSAGES[link.flavour.name]
        self.source = PoseSource(link, self.scenario.initial_position_ned, truth)
        self._log = TickLog(Path(log_dir) / "virtual_world.csv", LOG_COLUMNS)
        self._faults_path = Path(log_dir) / FAULTS_FILE
        self._thread = threading.Thread(target=self._run, name="virtual-world", daemon=True)
        self._thread.start()

    def _run(self) -> None:
        next_frame = next_uwb = next_poll = self.clock()
        frame = 0
        while not self._stop.is_set():
            now = self.clock()
            if now >= next_poll:
                self.silenced = read_faults(self._faults_path)
                next_poll = now + FAULTS_POLL_S
            pose = self.source.pose(now)
            if pose is not None:
                if "lidar_dead" not in self.silenced:
                    self.rig.emit_lidars(pose.position_ned, pose.attitude_rpy)
                    self.frames[pose.source] += 1
                if now >= next_uwb:
                    # An outage makes the tag's positioning fail; not emitting would leave
                    # the Pozyx answering its last solution, a frozen fix.
                    outage = "uwb_outage" in self.silenced
                    self.rig.emit_uwb(pose.position_ned, pose.attitude_rpy, now, outage=outage)
                    next_uwb = now + self.rig.uwb_period_s
                if frame % LOG_EVERY == 0:
                    self._write(now, pose)
                frame += 1
            next_frame += LIDAR_PERIOD_S
            self._stop.wait(max(0.0, next_frame - self.clock()))

    def _write(self, now: float, pose: Pose) -> None:
        n, e, d = pose.position_ned
        roll, pitch, yaw = pose.attitude_rpy
        wall = self.rig.wall.signed_distance(pose.position_ned)
        self._log.write({
            "t_mono": now, "source": pose.source, "n": n, "e": e, "d": d,
            "roll": roll, "pitch": pitch, "yaw": yaw, "wall_distance_m": wall,
        })  # fmt: skip

    def stop(self) -> str:
        """Stop feeding, close the ports; returns a one-line account of the poses used."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self.rig.close()
        if self._log is not None:
            self._log.close()
        dropped = 0 if self.source is None else self.source.dropped
        truth = "the truth" if self.source is None else self.source.truth.name
        return (
            f"virtual world {self.scenario.name}: {self.frames['hil']} LIDAR frames from "
            f"{truth}, {self.frames['local']} from LOCAL_POSITION_NED + ATTITUDE"
        ) + (f"; {dropped} corrupt {truth} dropped" if dropped else "")
