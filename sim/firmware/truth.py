"""The simulator's ground truth of a real autopilot SITL, as ``truth.csv`` (the columns of
``sim.sitl.TRUTH_COLUMNS``, so that ``sim.summary`` and ``sim.plots`` read it as a run of
`nwps sim`).

The truth is the SITL's own physics state: PX4 SIH's HIL_STATE_QUATERNION (streamed only once
asked for: asked again until it streams), ArduPilot's SIM_STATE. Its geodetic position is put
in the scenario's world as the companion's virtual world puts it (``sim.virtual_world``): the
first sample is the scenario's initial position, so both must start with the vehicle on the
ground. What the firmware's physics does not have is left empty: wall contact, thruster
forces (SIH flies by tilting), the simulator's UWB.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable

import numpy as np

from companion.logger import TickLog
from sensors.config import Config
from sim.firmware.gcs import Gcs, GcsError
from sim.scenario import Scenario
from sim.sitl import TRUTH_COLUMNS
from sim.virtual_world import GeoAnchor, rpy_from_quaternion

TRUTH_PERIOD_S = 0.02
REQUEST_EVERY_S = 1.0


def rotation_frd_to_ned(roll: float, pitch: float, yaw: float) -> np.ndarray:
    cr, sr, cp, sp, cy, sy = (f(a) for a in (roll, pitch, yaw) for f in (math.cos, math.sin))
    return np.array([
        [cp * cy, sr * sp * cy - cr * sy, cr * sp * cy + sr * sy],
        [cp * sy, sr * sp * sy + cr * cy, cr * sp * sy - sr * cy],
        [-sp, sr * cp, cr * cp],
    ])  # fmt: skip


def hil_state(message) -> tuple[tuple[int, int, int], tuple[float, ...], tuple[float, ...]]:
    """HIL_STATE_QUATERNION -> (lat degE7, lon degE7, alt mm), (roll, pitch, yaw),
    velocity NED (m/s)."""
    rpy = rpy_from_quaternion(message.attitude_quaternion)
    velocity = (message.vx / 100, message.vy / 100, message.vz / 100)
    return (message.lat, message.lon, message.alt), rpy, velocity


def sim_state(message) -> tuple[tuple[int, int, int], tuple[float, ...], tuple[float, ...]]:
    """ArduPilot's SIM_STATE -> the same (its lat/lon in degE7 when the int fields exist)."""
    lat = getattr(message, "lat_int", 0) or round(message.lat * 1e7)
    lon = getattr(message, "lon_int", 0) or round(message.lon * 1e7)
    geodetic = (lat, lon, round(message.alt * 1000))
    velocity = (message.vn, message.ve, message.vd)
    return geodetic, (message.roll, message.pitch, message.yaw), velocity


TRUTH_MESSAGES = {"HIL_STATE_QUATERNION": hil_state, "SIM_STATE": sim_state}
TRUTH_MESSAGE_IDS = {"HIL_STATE_QUATERNION": 115, "SIM_STATE": 108}


class TruthRecorder:
    """Writes truth.csv from the SITL's physics message as the ground station receives it.

    ``scenario_time()`` gives the scenario's clock (negative before it starts), ``mode()`` the
    autopilot's mode name, ``faults()`` the active faults' kinds.
    """

    def __init__(
        self,
        gcs: Gcs,
        message: str,
        scenario: Scenario,
        config: Config,
        path,
        *,
        scenario_time: Callable[[], float],
        mode: Callable[[], str],
        faults: Callable[[], str] = lambda: "",
    ):
        self.gcs, self.message = gcs, message
        self.decode = TRUTH_MESSAGES[message]
        self.start_ned = tuple(scenario.initial_position_ned)
        self.wall = scenario.world.wall()
        self.tool_tip = np.array(config.vehicle.tool_tip_m)
        self.scenario_time, self.mode, self.faults = scenario_time, mode, faults
        self.anchor: GeoAnchor | None = None
        self.samples = 0
        self._log: TickLog | None = TickLog(path, TRUTH_COLUMNS)
        self._next_row = -math.inf
        self._lock = threading.Lock()
        gcs.listen(message, self._on_message)

    def keep_streaming(self, rate_hz: float = 50.0, timeout_s: float = 20.0) -> None:
        """PX4 streams HIL_STATE_QUATERNION only once asked, ArduPilot SIM_STATE on its ground
        station's link at its stream rates (none here): ask until it comes (a request sent
        before the link is up is lost). Returns once it streams (GcsError if never)."""
        deadline = self.gcs.clock() + timeout_s
        while self.gcs.newest(self.message, 0.5) is None:
            if self.gcs.clock() > deadline:
                raise GcsError(f"no {self.message} within {timeout_s:.0f} s of asking")
            with contextlib.suppress(GcsError):  # unacknowledged: ask again
                self.gcs.request_interval(TRUTH_MESSAGE_IDS[self.message], rate_hz)
            time.sleep(REQUEST_EVERY_S)

    def _on_message(self, message, t: float) -> None:
        if t < self._next_row:
            return
        self._next_row = t + TRUTH_PERIOD_S
        geodetic, rpy, velocity = self.decode(message)
        if self.anchor is None:
            self.anchor = GeoAnchor(*geodetic, self.start_ned)
        p = np.array(self.anchor.to_ned(*geodetic))
        tool = p + rotation_frd_to_ned(*rpy) @ self.tool_tip
        with self._lock:
            if self._log is None:
                return
            self._log.write({
                "t_mono": t, "t": self.scenario_time(),
                "n": p[0], "e": p[1], "d": p[2],
                "vn": velocity[0], "ve": velocity[1], "vd": velocity[2],
                "roll": rpy[0], "pitch": rpy[1], "yaw": rpy[2],
                "wall_distance_m": self.wall.signed_distance(p),
                "tool_clearance_m": self.wall.signed_distance(tool),
                "mode": self.mode(), "faults": self.faults(),
            })  # fmt: skip
            self.samples += 1

    def close(self) -> None:
        with self._lock:
            self._log.close()
            self._log = None
