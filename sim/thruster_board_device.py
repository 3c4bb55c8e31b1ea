"""A simulated thruster board on a pseudo-terminal: the companion cannot tell it from the real one.

The companion opens `board.path` with pyserial like any UART. A thread reads the frames,
applies valid COMMAND frames (companion.thruster_board.Board), answers each with a STATUS
frame and runs the board's watchdog, which zeroes the thrusters when frames stop. The current
commands are in `board.commands` (and passed to `on_commands`, on the board's thread,
whenever they change), for the simulated vehicle to turn into forces.

    with SimulatedThrusterBoard(watchdog_s=0.2) as board:
        port = serial.Serial(board.path, 115200)
"""

from __future__ import annotations

import contextlib
import os
import select
import threading
import time
import tty
from collections.abc import Callable

from companion.thruster_board import Board, CommandFrame, FrameParser

POLL_S = 0.01  # the watchdog's resolution


class SimulatedThrusterBoard:
    def __init__(
        self,
        watchdog_s: float = 0.2,
        clock: Callable[[], float] = time.monotonic,
        on_commands: Callable[[tuple[float, ...]], None] | None = None,
        current_a: float | None = None,
    ):
        self.clock = clock
        self.on_commands = on_commands
        self.current_a = current_a
        self.parser = FrameParser()
        self._board = Board(watchdog_s=watchdog_s)
        self._lock = threading.Lock()
        self._master, self._slave = os.openpty()
        tty.setraw(self._master)
        tty.setraw(self._slave)
        os.set_blocking(self._master, False)  # status replies nobody reads are dropped, not queued
        self.path = os.ttyname(self._slave)
        self._status_seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="thruster-board", daemon=True)

    @property
    def board(self) -> Board:
        with self._lock:
            return self._board

    @property
    def commands(self) -> tuple[float, ...]:
        return self.board.commands

    def start(self) -> SimulatedThrusterBoard:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=1.0)
        for fd in (self._master, self._slave):
            with contextlib.suppress(OSError):
                os.close(fd)

    def __enter__(self) -> SimulatedThrusterBoard:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            readable, _, _ = select.select([self._master], [], [], POLL_S)
            data = b""
            if readable:
                try:
                    data = os.read(self._master, 4096)
                except OSError:  # the far end closed: keep the watchdog running
                    time.sleep(POLL_S)
            self._step(self.clock(), self.parser.feed(data))

    def _step(self, t: float, frames: list) -> None:
        before = self._board.commands
        replies = []
        with self._lock:
            for frame in frames:
                if isinstance(frame, CommandFrame):
                    self._board = self._board.receive(t, frame)
                    replies.append(self._status())
            self._board = self._board.tick(t)
            after = self._board.commands
        for reply in replies:  # BlockingIOError when the companion does not read its replies
            with contextlib.suppress(OSError):
                os.write(self._master, reply)
        if after != before and self.on_commands is not None:
            self.on_commands(after)

    def _status(self) -> bytes:
        self._status_seq = (self._status_seq + 1) & 0xFFFF
        return self._board.status(self._status_seq, self.parser.counts["crc"], self.current_a)
