"""The mock autopilot's MAVLink link: its identity and conventions on the wire (system and
component ids, the local origin's place on Earth, command results, quaternions), the loopback
UDP socket and its peers, and receiving: each datagram parsed and its messages dispatched to
the handlers (``_handlers``, set up by MockPx4).
"""

from __future__ import annotations

import math
import select
import socket
from collections.abc import Sequence
from typing import Self

from pymavlink.dialects.v20 import common as mavlink

SYSID, COMPID = 1, 1
REF_LAT_DEG, REF_LON_DEG, REF_ALT_M = 43.3336, -8.4115, 0.0  # A Coruna: local origin on Earth
EARTH_RADIUS_M = 6_371_000.0
PEER_TIMEOUT_S = 5.0  # keep talking to a peer this long after it last sent something
ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
DENIED = mavlink.MAV_RESULT_DENIED
REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED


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


def _whole(value: float) -> int:
    """A MAVLink float parameter that carries an integer; NaN (MAVSDK's "unset") -> 0."""
    return round(value) if math.isfinite(value) else 0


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


class LinkMixin:
    """MockPx4's link: the socket, what arrives on it, and the messages for the link itself
    (TIMESYNC). The state it uses is set up in MockPx4.__init__."""

    def _open_link(self, listen_port: int, companion_port: int | None) -> None:
        """The socket on udpin:127.0.0.1:listen_port (0: a free port, ``.port``), a writer to
        every live peer and to 127.0.0.1:companion_port if given, and the MAVLink encoder."""
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._sock.bind(("127.0.0.1", listen_port))
        self._sock.setblocking(False)
        self.port: int = self._sock.getsockname()[1]
        fixed = ("127.0.0.1", companion_port) if companion_port else None
        self._writer = _PeerWriter(self._sock, fixed)
        self._mav = mavlink.MAVLink(self._writer, srcSystem=SYSID, srcComponent=COMPID)

    def wait(self, timeout_s: float) -> None:
        """Block until a message arrives or timeout_s (wall time) passes."""
        select.select([self._sock], [], [], max(0.0, timeout_s))

    def set_link_muted(self, muted: bool) -> None:
        """Fault injection: while muted the autopilot sends nothing (its radio or cable died);
        it still hears the companion."""
        self._writer.muted = muted

    def close(self) -> None:
        self._sock.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *_exc) -> None:
        self.close()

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

    def _on_timesync(self, msg, now: float) -> None:
        if msg.tc1 == 0:
            self._mav.timesync_send(int(now * 1e9), msg.ts1)
