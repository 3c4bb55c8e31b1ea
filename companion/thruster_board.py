"""The serial thruster board protocol (docs/thruster_board.md is its datasheet). Pure.

Frame, all multi-byte fields little-endian:

    A5 5A | version | type | length N | seq (u16) | payload (N bytes) | CRC-16 (u16)

The CRC is CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection) over version..payload.
COMMAND (0x01, companion -> board): 4 x int16 thruster commands in -1000..1000 (= -1..1), then
a flags byte (bit 0: arm). STATUS (0x81, board -> companion): the sequence number of the last
command applied, the board state, the watchdog trip count, the board's CRC error count and the
measured current in mA (0xFFFF = not measured).

The board's half of the contract is here too (`Board`): commands apply only while armed, and
the watchdog zeroes them when no valid frame has arrived for `watchdog_s`.
"""

from __future__ import annotations

import math
import struct
from collections import Counter
from dataclasses import dataclass, replace
from enum import IntEnum

SYNC = b"\xa5\x5a"
VERSION = 1
HEADER_LEN = 7  # sync, version, type, length, seq
CRC_LEN = 2
MAX_PAYLOAD = 32
FULL_SCALE = 1000
NO_CURRENT = 0xFFFF
FLAG_ARM = 0x01


class FrameType(IntEnum):
    COMMAND = 0x01
    STATUS = 0x81


class BoardState(IntEnum):
    DISARMED = 0
    ARMED = 1
    WATCHDOG = 2  # armed, but frames stopped: thrusters at zero until the next valid frame


COMMAND_PAYLOAD = struct.Struct("<4hB")
STATUS_PAYLOAD = struct.Struct("<HBHHH")
PAYLOAD = {FrameType.COMMAND: COMMAND_PAYLOAD, FrameType.STATUS: STATUS_PAYLOAD}


@dataclass(frozen=True)
class CommandFrame:
    seq: int
    commands: tuple[float, ...]  # 4 values in -1..1, thruster order of the configuration
    armed: bool


@dataclass(frozen=True)
class StatusFrame:
    seq: int
    ack_seq: int
    state: BoardState
    watchdog_trips: int
    crc_errors: int
    current_a: float | None


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else crc << 1
        table.append(crc & 0xFFFF)
    return tuple(table)


CRC_TABLE = _crc_table()


def crc16_ccitt_false(data: bytes) -> int:
    crc = 0xFFFF
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ CRC_TABLE[(crc >> 8) ^ byte]
    return crc


def encode_frame(frame_type: FrameType, seq: int, payload: bytes) -> bytes:
    body = struct.pack("<BBBH", VERSION, frame_type, len(payload), seq & 0xFFFF) + payload
    return SYNC + body + struct.pack("<H", crc16_ccitt_false(body))


def to_counts(value: float) -> int:
    """-1..1 to the wire's -1000..1000; out of range clamped, NaN is 0 (stop)."""
    if not math.isfinite(value):
        return 0 if math.isnan(value) else int(math.copysign(FULL_SCALE, value))
    return round(max(-1.0, min(1.0, value)) * FULL_SCALE)


def encode_command(seq: int, commands: tuple[float, ...], armed: bool) -> bytes:
    """A COMMAND frame for four thruster commands in -1..1."""
    if len(commands) != 4:
        raise ValueError(f"the thruster board takes 4 commands, got {len(commands)}")
    payload = COMMAND_PAYLOAD.pack(*(to_counts(c) for c in commands), FLAG_ARM if armed else 0)
    return encode_frame(FrameType.COMMAND, seq, payload)


def encode_status(seq: int, status: StatusFrame) -> bytes:
    current = NO_CURRENT if status.current_a is None else round(status.current_a * 1000)
    payload = STATUS_PAYLOAD.pack(
        status.ack_seq & 0xFFFF,
        status.state,
        min(status.watchdog_trips, 0xFFFF),
        min(status.crc_errors, 0xFFFF),
        min(max(current, 0), NO_CURRENT),
    )
    return encode_frame(FrameType.STATUS, seq, payload)


def _decode(frame_type: FrameType, seq: int, payload: bytes) -> CommandFrame | StatusFrame | None:
    """The typed frame, or None if the payload breaks the protocol's value ranges."""
    if frame_type == FrameType.COMMAND:
        *counts, flags = COMMAND_PAYLOAD.unpack(payload)
        if any(abs(c) > FULL_SCALE for c in counts) or flags & ~FLAG_ARM:
            return None
        return CommandFrame(seq, tuple(c / FULL_SCALE for c in counts), bool(flags & FLAG_ARM))
    ack, state, trips, crc_errors, current = STATUS_PAYLOAD.unpack(payload)
    if state not in BoardState._value2member_map_:
        return None
    current_a = None if current == NO_CURRENT else current / 1000
    return StatusFrame(seq, ack, BoardState(state), trips, crc_errors, current_a)


class FrameParser:
    """Incremental parser for both directions, with resynchronisation and counters.

    counts: "frames" decoded, "crc" bad CRC, "header" bad version or length, "type" unknown
    type, "payload" wrong length or values out of range for its type, "discarded" bytes
    skipped while searching for a frame. After a bad frame the search resumes one byte after
    its sync, so a good frame hidden behind garbage is still found.
    """

    def __init__(self) -> None:
        self.buffer = bytearray()
        self.counts: Counter[str] = Counter()

    def feed(self, data: bytes) -> list[CommandFrame | StatusFrame]:
        self.buffer += data
        frames = []
        while True:
            start = self.buffer.find(SYNC)
            if start < 0:  # keep a trailing A5: it may be the first half of a sync
                keep = 1 if self.buffer.endswith(SYNC[:1]) else 0
                self._discard(len(self.buffer) - keep)
                return frames
            self._discard(start)
            if len(self.buffer) < HEADER_LEN:
                return frames
            version, frame_type, length = self.buffer[2], self.buffer[3], self.buffer[4]
            if version != VERSION or length > MAX_PAYLOAD:
                self._reject("header")
                continue
            end = HEADER_LEN + length + CRC_LEN
            if len(self.buffer) < end:
                return frames
            frame = self._check(bytes(self.buffer[:end]), frame_type, length)
            if frame is not None:
                frames.append(frame)
                del self.buffer[:end]

    def _check(self, raw: bytes, frame_type: int, length: int) -> CommandFrame | StatusFrame | None:
        (crc,) = struct.unpack_from("<H", raw, HEADER_LEN + length)
        if crc != crc16_ccitt_false(raw[2 : HEADER_LEN + length]):
            return self._reject("crc")
        if frame_type not in FrameType._value2member_map_:
            return self._reject("type")
        kind = FrameType(frame_type)
        if length != PAYLOAD[kind].size:
            return self._reject("payload")
        (seq,) = struct.unpack_from("<H", raw, 5)
        frame = _decode(kind, seq, raw[HEADER_LEN : HEADER_LEN + length])
        if frame is None:
            return self._reject("payload")
        self.counts["frames"] += 1
        return frame

    def _reject(self, reason: str) -> None:
        self.counts[reason] += 1
        self._discard(1)  # skip this sync's first byte and search again
        return None

    def _discard(self, n: int) -> None:
        if n:
            self.counts["discarded"] += n
            del self.buffer[:n]


# --- the board's side of the contract ----------------------------------------------------


@dataclass(frozen=True)
class Board:
    """What the board firmware does with valid COMMAND frames (t in s, the board's clock)."""

    watchdog_s: float = 0.2
    state: BoardState = BoardState.DISARMED
    commands: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)
    last_frame_t: float | None = None
    ack_seq: int = 0
    watchdog_trips: int = 0

    def receive(self, t: float, frame: CommandFrame) -> Board:
        """Apply a valid command: armed -> run the commands, disarmed -> zero."""
        commands = frame.commands if frame.armed else (0.0,) * 4
        state = BoardState.ARMED if frame.armed else BoardState.DISARMED
        return replace(self, state=state, commands=commands, last_frame_t=t, ack_seq=frame.seq)

    def tick(self, t: float) -> Board:
        """The watchdog: zero the thrusters when valid frames stopped for watchdog_s."""
        if self.state != BoardState.ARMED or t - self.last_frame_t <= self.watchdog_s:
            return self
        return replace(
            self,
            state=BoardState.WATCHDOG,
            commands=(0.0,) * 4,
            watchdog_trips=self.watchdog_trips + 1,
        )

    def status(self, seq: int, crc_errors: int, current_a: float | None = None) -> bytes:
        return encode_status(
            seq,
            StatusFrame(seq, self.ack_seq, self.state, self.watchdog_trips, crc_errors, current_a),
        )
