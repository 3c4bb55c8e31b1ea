"""A ground station for a real autopilot SITL (pymavlink): it watches what the autopilot
reports and does what a user does from QGroundControl or MAVProxy.

One thread reads the link and keeps, for every message type, the newest message and its
arrival time (``time.monotonic``); listeners get chosen types as they arrive (the truth
recorder, the log of STATUSTEXTs). It sends a GCS heartbeat every second, so that the
autopilot keeps talking to it. Commands wait for their COMMAND_ACK, parameters for their
PARAM_VALUE echo.

Integer parameters: PX4 sends and takes them as the raw bytes of the int in PARAM_VALUE's
float (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), ArduPilot as the value cast to float.
(An int whose bytes are a signalling NaN cannot pass through a Python float, pymavlink's
included: no parameter nwps sets has one.)
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections import defaultdict
from collections.abc import Callable

from pymavlink import mavutil

mav = mavutil.mavlink
INTEGER_TYPES = {1, 2, 3, 4, 5, 6, 7, 8}
HEARTBEAT_PERIOD_S = 1.0


class GcsError(Exception):
    """The autopilot did not answer or refused; the message says what was asked."""


def encode_param(value: float, mav_type: int, bytewise: bool) -> float:
    """PARAM_SET's float for a value: the int's bytes (PX4) or the value itself."""
    if bytewise and mav_type in INTEGER_TYPES:
        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param(raw: float, mav_type: int, bytewise: bool) -> float:
    if bytewise and mav_type in INTEGER_TYPES:
        return float(struct.unpack("<i", struct.pack("<f", raw))[0])
    return float(raw)


class Gcs:
    def __init__(
        self,
        url: str,
        *,
        bytewise_params: bool,
        target_system: int = 1,
        source_system: int = 255,
        source_component: int = 190,
        clock=time.monotonic,
    ):
        self.url = url
        self.clock = clock
        self.bytewise = bytewise_params
        self.target = target_system
        self.connection = mavutil.mavlink_connection(
            url, source_system=source_system, source_component=source_component,
            autoreconnect=True,
        )  # fmt: skip
        self.latest: dict[str, tuple[object, float]] = {}
        self.statustexts: list[tuple[float, int, str]] = []
        self._listeners: dict[str, list[Callable]] = defaultdict(list)
        self._acks: dict[int, tuple[int, float]] = {}
        self._params: dict[str, tuple[float, int, float]] = {}  # name -> value, type, t
        self._param_count = 0
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="gcs", daemon=True)
        self._thread.start()

    # --- reading --------------------------------------------------------------------------
    def _run(self) -> None:
        next_heartbeat = 0.0
        while not self._stop.is_set():
            now = self.clock()
            if now >= next_heartbeat:
                self.heartbeat()
                next_heartbeat = now + HEARTBEAT_PERIOD_S
            try:
                message = self.connection.recv_match(blocking=True, timeout=0.05)
            except (OSError, ValueError):  # the SITL went away: keep trying until closed
                time.sleep(0.05)
                continue
            if message is None or message.get_srcSystem() != self.target:
                continue
            self._on_message(message, self.clock())

    def _on_message(self, message, t: float) -> None:
        kind = message.get_type()
        if kind == "HEARTBEAT" and message.get_srcComponent() != 1:
            return  # cameras, gimbals, the companion: the autopilot is component 1
        self.latest[kind] = (message, t)
        if kind == "COMMAND_ACK":
            self._acks[message.command] = (message.result, t)
        elif kind == "PARAM_VALUE":
            name = message.param_id
            value = decode_param(message.param_value, message.param_type, self.bytewise)
            with self._lock:
                self._params[name] = (value, message.param_type, t)
                self._param_count = message.param_count
        elif kind == "STATUSTEXT":
            self.statustexts.append((t, message.severity, message.text))
        for listener in self._listeners.get(kind, ()):
            listener(message, t)

    def listen(self, kind: str, callback: Callable) -> None:
        """callback(message, t) for every message of kind, on the reader's thread."""
        self._listeners[kind].append(callback)

    def newest(self, kind: str, max_age_s: float = math.inf):
        entry = self.latest.get(kind)
        if entry is None or self.clock() - entry[1] > max_age_s:
            return None
        return entry[0]

    def wait_for(self, predicate: Callable[[], bool], timeout_s: float, what: str) -> None:
        deadline = self.clock() + timeout_s
        while not predicate():
            if self.clock() > deadline:
                raise GcsError(f"{what}: not within {timeout_s:.0f} s")
            time.sleep(0.05)

    # --- sending --------------------------------------------------------------------------
    def heartbeat(self) -> None:
        self.connection.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def command(self, command: int, *params: float, timeout_s: float = 3.0, retries: int = 3):
        """COMMAND_LONG, repeated until acknowledged; returns MAV_RESULT (GcsError: no ack)."""
        values = list(params) + [0.0] * (7 - len(params))
        for attempt in range(retries):
            sent = self.clock()
            self.connection.mav.command_long_send(self.target, 1, command, attempt, *values)
            deadline = sent + timeout_s / retries
            while self.clock() < deadline:
                ack = self._acks.get(command)
                if ack is not None and ack[1] >= sent and ack[0] != mav.MAV_RESULT_IN_PROGRESS:
                    return ack[0]
                time.sleep(0.01)
        raise GcsError(f"command {command}: no COMMAND_ACK within {timeout_s:.0f} s")

    def request_interval(self, message_id: int, rate_hz: float) -> int:
        return self.command(mav.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, 1e6 / rate_hz)

    def rc_override(self, channels_us) -> None:
        """RC_CHANNELS_OVERRIDE of channels 1-8 (us; 65535 leaves a channel alone)."""
        values = [int(c) for c in channels_us[:8]] + [65535] * (8 - len(channels_us[:8]))
        self.connection.mav.rc_channels_override_send(self.target, 1, *values)

    def statustext(self, text: str, severity: int = mav.MAV_SEVERITY_INFO) -> None:
        self.connection.mav.statustext_send(severity, text.encode()[:50])

    # --- parameters -----------------------------------------------------------------------
    def fetch_params(self, timeout_s: float = 30.0) -> dict[str, tuple[float, int]]:
        """Every parameter the autopilot has (name -> value, MAV_PARAM_TYPE): the list, then
        each one missing from it asked for by index until all have come."""
        with self._lock:
            self._params.clear()
            self._param_count = 0
        self.connection.mav.param_request_list_send(self.target, 1)
        deadline = self.clock() + timeout_s
        quiet_since = self.clock()
        seen = 0
        while self.clock() < deadline:
            with self._lock:
                count, have = self._param_count, len(self._params)
            if have != seen:
                seen, quiet_since = have, self.clock()
            if count and have >= count:
                break
            if self.clock() - quiet_since > 2.0:  # the list has ended short: start again
                self.connection.mav.param_request_list_send(self.target, 1)
                quiet_since = self.clock()
            time.sleep(0.05)
        with self._lock:
            if not self._param_count or len(self._params) < self._param_count:
                raise GcsError(
                    f"parameter list: {len(self._params)} of {self._param_count} in "
                    f"{timeout_s:.0f} s"
                )
            return {name: (v, kind) for name, (v, kind, _) in self._params.items()}

    def set_param(self, name: str, value: float, mav_type: int, timeout_s: float = 3.0) -> float:
        """PARAM_SET until its PARAM_VALUE echo comes back; returns the value the autopilot
        holds (GcsError if it never answers: an unknown name is never echoed)."""
        raw = encode_param(value, mav_type, self.bytewise)
        for _ in range(3):
            sent = self.clock()
            self.connection.mav.param_set_send(self.target, 1, name.encode(), raw, mav_type)
            deadline = sent + timeout_s / 3
            while self.clock() < deadline:
                with self._lock:
                    echo = self._params.get(name)
                if echo is not None and echo[2] >= sent:
                    return echo[0]
                time.sleep(0.01)
        raise GcsError(f"parameter {name}: no answer to PARAM_SET")

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=1.0)
        self.connection.close()
