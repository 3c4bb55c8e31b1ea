"""Simulated serial devices on pseudo-terminals: the drivers open ``device.path`` with pyserial
exactly as they open a real /dev/ttyUSB* or /dev/ttyACM*.

The device holds the pty master; the driver opens the slave. ``close()`` closes the master, so
the driver's next read fails as when a USB device is unplugged. Passing ``link`` makes the
device also appear under a stable path (a symlink to the slave, like socat's ``link=``); a
new device created with the same link is the same port "plugged back in".

Writes never block: when nobody reads, the pty buffer fills and the extra bytes are dropped
and counted (``bytes_dropped``), as a UART with no listener loses them.
"""

from __future__ import annotations

import math
import os
import select
import threading
import time
import tty
from pathlib import Path

import numpy as np

from sensors import pozyx
from sensors.config import Uwb
from sensors.tfmini import MODELS, encode_frame


class _PtyDevice:
    def __init__(self, link: str | os.PathLike | None = None):
        self._master, self._slave = os.openpty()
        tty.setraw(self._slave)  # no echo, no line editing: bytes pass unchanged
        os.set_blocking(self._master, False)
        self.slave_path = os.ttyname(self._slave)
        self.bytes_dropped = 0
        self.closed = False
        self.link = Path(link) if link is not None else None
        if self.link is not None:
            if self.link.exists() and not self.link.is_symlink():
                _PtyDevice.close(self)  # only what this class opened so far
                raise FileExistsError(f"{self.link} exists and is not a device link")
            self.link.unlink(missing_ok=True)  # a stale link of an unplugged device
            self.link.symlink_to(self.slave_path)
        self.path = str(self.link) if self.link is not None else self.slave_path

    def send_raw(self, data: bytes) -> None:
        """Write bytes as they are (corrupt or truncated frames, garbage, ...)."""
        if self.closed:
            return
        try:
            written = os.write(self._master, data)
        except BlockingIOError:
            written = 0
        self.bytes_dropped += len(data) - written

    def close(self) -> None:
        """Unplug: the driver's next read on this port fails."""
        if self.closed:
            return
        self.closed = True
        if self.link is not None and self.link.is_symlink():
            self.link.unlink()
        os.close(self._master)
        os.close(self._slave)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class TfminiDevice(_PtyDevice):
    """A TFMini of the given model sending standard 9-byte frames (distance in cm)."""

    def __init__(self, model: str = "tfmini", link: str | os.PathLike | None = None):
        if model not in MODELS:
            raise ValueError(f"unknown TFMini model {model!r}, expected one of {', '.join(MODELS)}")
        super().__init__(link)
        self.model = model

    def send(self, distance_cm: int, strength: int, temperature_c: float = 25.0) -> None:
        """One frame. Bytes 6-7: the original TFMini's distance mode (0x02 short, 0x07 long);
        on the S and Plus the temperature, raw = (degC + 256) * 8."""
        if self.model == "tfmini":
            b6, b7 = (0x02 if distance_cm < 600 else 0x07), 0x00
        else:
            raw = round((temperature_c + 256.0) * 8.0) & 0xFFFF
            b6, b7 = raw & 0xFF, raw >> 8
        self.send_raw(encode_frame(distance_cm & 0xFFFF, strength & 0xFFFF, b6, b7))


class PozyxDevice(_PtyDevice):
    """A Pozyx tag answering the USB-serial register protocol from a thread.

    Serves the latest ``set_position_ned`` (converted to the Pozyx frame, mm) and the latest
    ``set_ranges`` (m, per anchor id, reported in mm). Positioning or ranging without data sets
    the error flag, as the tag does when it fails. The interrupt flag of a positioning appears
    after ``polls_until_ready`` reads of the interrupt register (the tag needs time).

    Faults on demand: ``corrupt_replies(n)`` garbles the next n replies, ``drop_replies(n)``
    leaves the next n requests unanswered, ``send_raw`` writes arbitrary bytes.
    """

    def __init__(
        self, uwb_config: Uwb, link: str | os.PathLike | None = None, polls_until_ready: int = 1
    ):
        super().__init__(link)
        self.uwb = uwb_config
        self.polls_until_ready = polls_until_ready
        self.requests = 0
        self._lock = threading.Lock()
        self._position_mm: tuple[int, int, int] | None = None
        self._ranges_mm: dict[int, int] = {}
        self._last_range: dict[int, pozyx.DeviceRange] = {}
        self._flags = 0
        self._pos_countdown: int | None = None
        self._corrupt = 0
        self._drop = 0
        self._t0 = time.monotonic()
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._serve, name="pozyx-device", daemon=True)
        self._thread.start()

    # --- what the simulator sets ---

    def set_position_ned(self, p_ned) -> None:
        """The tag's current solution, world NED (m); None makes positioning fail."""
        p_mm = None
        if p_ned is not None:
            p_mm = tuple(int(round(v)) for v in pozyx.ned_to_pozyx_mm(p_ned, self.uwb))
        with self._lock:
            self._position_mm = p_mm

    def set_ranges(self, ranges_m: dict[int, float]) -> None:
        """Current two-way ranges (m) by anchor id; anchors left out fail to range."""
        with self._lock:
            self._ranges_mm = {i: max(0, int(round(r * 1000.0))) for i, r in ranges_m.items()}

    def corrupt_replies(self, n: int) -> None:
        with self._lock:
            self._corrupt += n

    def drop_replies(self, n: int) -> None:
        with self._lock:
            self._drop += n

    # --- the serving thread ---

    def _serve(self) -> None:
        pending = b""
        while True:
            try:
                ready, _, _ = select.select([self._master, self._wake_r], [], [])
                if self._wake_r in ready:
                    return
                pending += os.read(self._master, 4096)
            except BlockingIOError:
                continue
            *lines, pending = pending.split(b"\r")
            for line in lines:
                self._answer(line)

    def _answer(self, line: bytes) -> None:
        request = pozyx.decode_request(line)
        if request is None:
            return
        with self._lock:
            self.requests += 1
            reply = self._reply(request)
            if self._drop:
                self._drop -= 1
                return
            if self._corrupt:
                self._corrupt -= 1
                reply = b"D," + b"zz" * len(reply)
        self.send_raw(b"" if reply is None else pozyx.encode_reply(reply))

    def _reply(self, r: pozyx.Request) -> bytes:
        if r.kind == "R":
            return self._read(r.address, r.length)
        status, data = self._function(r.address, r.params)
        return bytes((status,)) + data

    def _read(self, address: int, length: int) -> bytes:
        if address == pozyx.WHO_AM_I:
            return bytes((pozyx.WHO_AM_I_VALUE,)).ljust(length, b"\0")
        if address == pozyx.INTERRUPT_STATUS:
            return bytes((self._take_flags(),)).ljust(length, b"\0")
        if address == pozyx.POSITION_X and length == 12 and self._position_mm is not None:
            return pozyx.encode_position(self._position_mm)
        return bytes(length)

    def _take_flags(self) -> int:
        if self._pos_countdown is not None:
            self._pos_countdown -= 1
            if self._pos_countdown <= 0:
                self._flags |= pozyx.INT_POS
                self._pos_countdown = None
        flags, self._flags = self._flags, 0
        return flags

    def _function(self, address: int, params: bytes) -> tuple[int, bytes]:
        if address == pozyx.DO_POSITIONING:
            if self._position_mm is None:
                self._flags |= pozyx.INT_ERR
            else:
                self._pos_countdown = self.polls_until_ready
            return pozyx.STATUS_SUCCESS, b""
        if len(params) != 2:
            return 0, b""
        device_id = int.from_bytes(params, "little")
        if address == pozyx.DO_RANGING:
            if device_id not in self._ranges_mm:
                self._flags |= pozyx.INT_ERR
                return pozyx.STATUS_SUCCESS, b""
            distance_mm = self._ranges_mm[device_id]
            self._last_range[device_id] = pozyx.DeviceRange(
                timestamp_ms=int((time.monotonic() - self._t0) * 1000) & 0xFFFFFFFF,
                distance_mm=distance_mm,
                rss_dbm=_rss_dbm(distance_mm / 1000.0),
            )
            self._flags |= pozyx.INT_FUNC
            return pozyx.STATUS_SUCCESS, b""
        if address == pozyx.GET_DEVICE_RANGE_INFO and device_id in self._last_range:
            return pozyx.STATUS_SUCCESS, pozyx.encode_device_range(self._last_range[device_id])
        return 0, b""

    def close(self) -> None:
        if self.closed:
            return
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=1.0)
        os.close(self._wake_r)
        os.close(self._wake_w)
        super().close()


def _rss_dbm(distance_m: float) -> int:
    """A free-space-like signal strength: about -80 dBm at 1 m, -20 dB per decade."""
    return int(round(-80.0 - 20.0 * math.log10(max(distance_m, 0.1))))


def ranges_from_truth(tag_ned, anchors: dict[int, np.ndarray]) -> dict[int, float]:
    """Exact tag-anchor distances (m) in world NED: the noiseless input to set_ranges."""
    p = np.asarray(tag_ned, dtype=float)
    return {i: float(np.linalg.norm(a - p)) for i, a in anchors.items()}
