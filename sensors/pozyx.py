"""Pozyx UWB tag: the USB-serial ASCII register protocol, and the Pozyx frame <-> world NED.

Protocol (pypozyx ``pozyx_serial.py``): one request per line ending in ``\\r``,
``R,<addr hex>,<len>`` reads registers, ``F,<addr hex>,<params hex>,<len+1>`` calls a register
function; the tag answers one line ``D,<hex>\\r\\n``. A function's first reply byte is its status
(1 success). Multi-byte values are little-endian. Register numbers are pypozyx's
``definitions/registers.py``; the call sequences follow its ``lib.py`` (doPositioning,
doRanging).

The encode/decode functions are pure. ``PozyxClient`` runs the sequences over a byte stream
given to it (a pyserial ``Serial`` with a read timeout, or anything with ``write``,
``readline`` and ``reset_input_buffer``); it owns no port and no clock. A malformed or missing
reply is counted and the call returns None. Only the port itself failing (pyserial's
SerialException, OSError, termios.error) propagates, so that the reader above can reconnect.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass

import numpy as np

from sensors.config import Uwb

# Registers (pypozyx definitions/registers.py)
WHO_AM_I = 0x00
INTERRUPT_STATUS = 0x05  # reading it clears it
POSITION_X = 0x30  # int32 mm x, y, z at 0x30, 0x34, 0x38
DO_RANGING = 0xB5  # param: uint16 destination id
DO_POSITIONING = 0xB6  # param: uint16 1 (pypozyx lib.doPositioning)
GET_DEVICE_RANGE_INFO = 0xC7  # param: uint16 device id -> uint32 ms, uint32 mm, int16 dBm

WHO_AM_I_VALUE = 0x43
STATUS_SUCCESS = 1
# Interrupt status bits (pypozyx definitions/bitmasks.py)
INT_ERR = 0x01
INT_POS = 0x02
INT_FUNC = 0x10

POSITION_FORMAT = "<iii"
RANGE_FORMAT = "<IIh"


@dataclass(frozen=True)
class Request:
    """A decoded request line: kind "R" (read) or "F" (function)."""

    kind: str
    address: int
    params: bytes  # function parameters (empty for a read)
    length: int  # bytes to read, or for a function the reply length including the status


@dataclass(frozen=True)
class DeviceRange:
    """One two-way-ranging result as the tag reports it: device clock ms, distance mm, RSS dBm."""

    timestamp_ms: int
    distance_mm: int
    rss_dbm: int


# --- pure encode / decode ----------------------------------------------------------------


def encode_read(address: int, length: int) -> bytes:
    return b"R,%02x,%d\r" % (address, length)


def encode_function(address: int, params: bytes, reply_length: int) -> bytes:
    """reply_length counts the data bytes after the status byte (pypozyx sends it + 1)."""
    return b"F,%02x,%s,%d\r" % (address, params.hex().encode(), reply_length + 1)


def decode_request(line: bytes) -> Request | None:
    """Parse one request line (without its ``\\r``); None when it is not a valid request."""
    parts = line.strip().split(b",")
    try:
        if parts[0] == b"R" and len(parts) == 3:
            return Request("R", int(parts[1], 16), b"", int(parts[2]))
        if parts[0] == b"F" and len(parts) == 4:
            return Request("F", int(parts[1], 16), bytes.fromhex(parts[2].decode()), int(parts[3]))
    except (ValueError, UnicodeDecodeError):
        return None
    return None


def encode_reply(data: bytes) -> bytes:
    return b"D," + data.hex().encode() + b"\r\n"


def decode_reply(line: bytes, length: int) -> bytes | None:
    """The data of a ``D,<hex>`` reply of exactly ``length`` bytes; None if malformed."""
    line = line.rstrip(b"\r\n")
    if not line.startswith(b"D,"):
        return None
    try:
        data = bytes.fromhex(line[2:].decode("ascii"))
    except (ValueError, UnicodeDecodeError):
        return None
    return data if len(data) == length else None


def encode_position(p_mm: tuple[int, int, int]) -> bytes:
    return struct.pack(POSITION_FORMAT, *p_mm)


def decode_position(data: bytes) -> tuple[int, int, int]:
    """x, y, z (mm, Pozyx frame) from the 12 bytes of registers 0x30..0x3B."""
    return struct.unpack(POSITION_FORMAT, data)


def encode_device_range(r: DeviceRange) -> bytes:
    return struct.pack(RANGE_FORMAT, r.timestamp_ms, r.distance_mm, r.rss_dbm)


def decode_device_range(data: bytes) -> DeviceRange:
    return DeviceRange(*struct.unpack(RANGE_FORMAT, data))


def encode_id(device_id: int) -> bytes:
    return struct.pack("<H", device_id)


# --- Pozyx frame <-> world NED -----------------------------------------------------------


def _heading_matrix(uwb: Uwb) -> np.ndarray:
    """Maps Pozyx (x, y, z) in m to NED offsets. x points at the heading (clockwise from
    north), y 90 degrees anticlockwise of x, z up: a reflection, so it is its own inverse."""
    h = math.radians(uwb.frame_heading_deg)
    c, s = math.cos(h), math.sin(h)
    return np.array([[c, s, 0.0], [s, -c, 0.0], [0.0, 0.0, -1.0]])


def pozyx_to_ned(p_mm, uwb: Uwb) -> np.ndarray:
    """A point in the Pozyx frame (mm) -> world NED (m), by the anchor survey in ``uwb``."""
    return np.asarray(uwb.frame_origin_ned_m) + _heading_matrix(uwb) @ (
        np.asarray(p_mm, dtype=float) / 1000.0
    )


def ned_to_pozyx_mm(p_ned, uwb: Uwb) -> np.ndarray:
    """A point in world NED (m) -> the Pozyx frame (mm, float): the inverse of pozyx_to_ned."""
    offset = np.asarray(p_ned, dtype=float) - np.asarray(uwb.frame_origin_ned_m)
    return 1000.0 * (_heading_matrix(uwb) @ offset)


def anchors_ned(uwb: Uwb) -> dict[int, np.ndarray]:
    """The surveyed anchors in world NED (m), by anchor id."""
    return {a.id: pozyx_to_ned(a.position_mm, uwb) for a in uwb.anchors}


# --- the protocol client -----------------------------------------------------------------


class PozyxClient:
    """Runs pypozyx's request/response sequences over a byte stream.

    The stream's read timeout bounds every exchange (pypozyx uses 0.1 s). Waiting for the
    positioning or ranging to finish polls the interrupt register at most ``max_polls`` times,
    each poll one round trip, so the whole call is bounded without a clock here.

    Counters in ``errors``: "timeout" (no complete reply line), "malformed" (not a ``D,`` line
    of the expected length), "device" (the tag reported failure or its error flag),
    "not_ready" (the flag did not come within max_polls).
    """

    def __init__(self, stream, max_polls: int = 100):
        self.stream = stream
        self.max_polls = max_polls
        self.errors: Counter[str] = Counter()

    def _exchange(self, request: bytes, length: int) -> bytes | None:
        self.stream.reset_input_buffer()  # a late reply to an earlier request must not pass
        self.stream.write(request)
        line = self.stream.readline()
        if not line.endswith(b"\n"):
            self.errors["timeout"] += 1
            return None
        data = decode_reply(line, length)
        if data is None:
            self.errors["malformed"] += 1
        return data

    def read_register(self, address: int, length: int) -> bytes | None:
        return self._exchange(encode_read(address, length), length)

    def call_function(self, address: int, params: bytes, reply_length: int) -> bytes | None:
        """The function's reply data (after its status byte), or None on any failure."""
        reply = self._exchange(encode_function(address, params, reply_length), reply_length + 1)
        if reply is None:
            return None
        if reply[0] != STATUS_SUCCESS:
            self.errors["device"] += 1
            return None
        return reply[1:]

    def who_am_i_ok(self) -> bool:
        reply = self.read_register(WHO_AM_I, 1)
        return reply is not None and reply[0] == WHO_AM_I_VALUE

    def _wait_for(self, flag: int) -> bool:
        for _ in range(self.max_polls):
            status = self.read_register(INTERRUPT_STATUS, 1)
            if status is None:
                return False
            if status[0] & INT_ERR:
                self.errors["device"] += 1
                return False
            if status[0] & flag:
                return True
        self.errors["not_ready"] += 1
        return False

    def position_mm(self) -> tuple[int, int, int] | None:
        """Trigger one positioning and read x, y, z (mm, Pozyx frame); None on failure."""
        if self.read_register(INTERRUPT_STATUS, 1) is None:  # clear stale flags
            return None
        if self.call_function(DO_POSITIONING, encode_id(1), 0) is None:
            return None
        if not self._wait_for(INT_POS):
            return None
        data = self.read_register(POSITION_X, 12)
        return None if data is None else decode_position(data)

    def range_to(self, anchor_id: int) -> DeviceRange | None:
        """Two-way ranging to one anchor; None on failure."""
        if self.read_register(INTERRUPT_STATUS, 1) is None:
            return None
        if self.call_function(DO_RANGING, encode_id(anchor_id), 0) is None:
            return None
        if not self._wait_for(INT_FUNC):
            return None
        data = self.call_function(GET_DEVICE_RANGE_INFO, encode_id(anchor_id), 10)
        return None if data is None else decode_device_range(data)
