"""pyserial shells around the pure drivers: the only I/O in sensors/.

Each reader owns one port and survives it vanishing: any of PORT_ERRORS closes it,
sets ``state`` to "disconnected", counts it in ``disconnects``, and later polls try to reopen
it every ``reopen_interval_s`` (measured on the caller's clock, the ``now`` argument). Nothing
here raises to the caller's loop.

``TfminiReader.poll`` never blocks (timeout=0): call it from the event loop at >= the frame
rate. ``PozyxReader.poll`` blocks for one request/response sequence (a handful of round trips
plus the tag's positioning time, each reply bounded by the port timeout): run it in a thread or
executor (``asyncio.to_thread(reader.poll, now)``). Its readings carry the ``now`` of the
poll's start; the tag measures within the poll's duration.
It is blocking rather than a non-blocking state machine because every Pozyx call is a strict
sequence of round trips (clear flags, trigger, poll the interrupt register, read the result)
in which each request depends on the previous reply; a state machine would re-implement
pypozyx's sequencing step by step for no gain in latency, since the tag is busy anyway.
"""

from __future__ import annotations

import contextlib
import math
import termios

import serial

from sensors.config import Uwb
from sensors.pozyx import PozyxClient, anchors_ned, pozyx_to_ned
from sensors.readings import LidarSample, UwbFix, UwbRanges
from sensors.tfmini import TfminiParser

# What a port that vanished raises: pyserial wraps most OS errors, but tcflush (reset_input_buffer)
# raises termios.error, which is not an OSError.
PORT_ERRORS = (serial.SerialException, OSError, termios.error)


class _Port:
    """A pyserial port that may come and go; subclasses check the device in _accept."""

    reopen_interval_s = 0.5

    def __init__(self, port: str, baudrate: int, timeout: float):
        self.port = port
        self.baudrate = baudrate
        self.timeout = timeout
        self.serial: serial.Serial | None = None
        self.state = "disconnected"
        self.disconnects = 0
        self.open_failures = 0
        self._next_open = -math.inf

    def _ensure_open(self, now: float) -> bool:
        if self.serial is not None:
            return True
        if now < self._next_open:
            return False
        self._next_open = now + self.reopen_interval_s
        try:
            self.serial = serial.Serial(self.port, self.baudrate, timeout=self.timeout)
            accepted = self._accept(self.serial)
        except (*PORT_ERRORS, ValueError):
            accepted = False
        if not accepted:
            self.close()
            self.open_failures += 1
            return False
        self.state = "connected"
        return True

    def _accept(self, port: serial.Serial) -> bool:
        """Check the device just opened; False rejects it (closed, retried later)."""
        return True

    def _lost(self, now: float) -> None:
        self.close()
        self.disconnects += 1
        self._next_open = now + self.reopen_interval_s

    def close(self) -> None:
        if self.serial is not None:
            with contextlib.suppress(PORT_ERRORS):  # a vanished port may fail to close
                self.serial.close()
        self.serial = None
        self.state = "disconnected"


class TfminiReader(_Port):
    """One TFMini on one UART: non-blocking reads, samples stamped with the poll's ``now``."""

    def __init__(self, port: str, baudrate: int = 115200, model: str = "tfmini", index: int = 0):
        super().__init__(port, baudrate, timeout=0)
        self.parser = TfminiParser(model, index)

    def _accept(self, port: serial.Serial) -> bool:
        port.reset_input_buffer()  # bytes queued before we opened would be stamped wrongly
        return True

    def poll(self, now: float) -> list[LidarSample]:
        """Read what has arrived since the last poll and parse it; [] while disconnected."""
        if not self._ensure_open(now):
            return []
        try:
            data = self.serial.read(max(1, self.serial.in_waiting))
        except PORT_ERRORS:
            self._lost(now)
            return []
        return self.parser.feed(data, now)


class PozyxReader(_Port):
    """A Pozyx tag on USB serial. mode "position": the tag's own solution as a UwbFix in world
    NED; mode "ranges": two-way ranges to every surveyed anchor as UwbRanges (for
    sensors.multilateration). Blocking for one sequence; see the module docstring."""

    def __init__(self, port: str, baudrate: int, uwb_config: Uwb, mode: str, timeout: float = 0.1):
        if mode not in ("position", "ranges"):
            raise ValueError(f"Pozyx mode must be 'position' or 'ranges', got {mode!r}")
        super().__init__(port, baudrate, timeout=timeout)
        self.uwb = uwb_config
        self.mode = mode
        self.anchor_ids = tuple(anchors_ned(uwb_config))
        self.client = PozyxClient(stream=None)
        self.failed_polls = 0

    def _accept(self, port: serial.Serial) -> bool:
        self.client.stream = port
        return self.client.who_am_i_ok()

    def poll(self, now: float) -> list[UwbFix | UwbRanges]:
        """One positioning (or one round of ranging), stamped ``now``; [] on any failure."""
        if not self._ensure_open(now):
            return []
        try:
            reading = self._position(now) if self.mode == "position" else self._ranges(now)
        except PORT_ERRORS:
            self._lost(now)
            return []
        if reading is None:
            self.failed_polls += 1
            return []
        return [reading]

    def _position(self, now: float) -> UwbFix | None:
        p_mm = self.client.position_mm()
        if p_mm is None:
            return None
        return UwbFix(now, tuple(float(v) for v in pozyx_to_ned(p_mm, self.uwb)), "pozyx")

    def _ranges(self, now: float) -> UwbRanges | None:
        ids, ranges, rss = [], [], []
        for anchor_id in self.anchor_ids:
            r = self.client.range_to(anchor_id)
            if r is not None:
                ids.append(anchor_id)
                ranges.append(r.distance_mm / 1000.0)
                rss.append(float(r.rss_dbm))
        return UwbRanges(now, tuple(ids), tuple(ranges), tuple(rss)) if ids else None

    @property
    def errors(self) -> dict[str, int]:
        """Protocol faults counted by the client (timeout, malformed, device, not_ready)."""
        return dict(self.client.errors)
