"""Thruster output backends (I/O): where the commands of each tick go.

- "px4_actuator": MAV_CMD_DO_SET_ACTUATOR through the autopilot link, all four values in one
  COMMAND_LONG per tick, never waiting for the ack.
- "ardupilot_lua": ArduPilot, the same command through the autopilot link, for the Lua script
  that drives the thruster outputs (sitl_configs/scripts/nwps_thrusters.lua) and stops them
  200 ms after the last one.
- "board": the serial thruster board (companion/thruster_board.py, docs/thruster_board.md);
  its watchdog stops the thrusters on its own when frames stop (a killed companion).
A failing port is counted and retried, never raised into the control loop.
"""

from __future__ import annotations

import contextlib

import serial

from companion.config import CompanionConfig
from companion.thruster_board import FrameParser, encode_command
from companion.thruster_output import px4_actuator_command


class LinkOutput:
    """A backend through the autopilot link: each tick's commands as one message, built by
    ``encode`` and sent by ``send_message``. Nothing to do at close: on PX4 the zeros sent last
    hold; on ArduPilot the script returns the outputs to 1500 us 200 ms after the last one."""

    def __init__(self, send_message, encode):
        self.send_message, self.encode = send_message, encode
        self.sent = 0

    def send(self, commands) -> None:
        self.send_message(self.encode(tuple(commands)))
        self.sent += 1

    def close(self) -> None:
        pass


class BoardOutput:
    """COMMAND frames on a UART; STATUS replies parsed for the log (watchdog trips, errors)."""

    def __init__(self, port: str, baudrate: int):
        self.port, self.baudrate = port, baudrate
        self.serial: serial.Serial | None = None
        self.parser = FrameParser()
        self.seq = 0
        self.sent = 0
        self.port_errors = 0
        self.last_status = None

    def send(self, commands, *, armed: bool = True) -> None:
        try:
            if self.serial is None:
                self.serial = serial.Serial(self.port, self.baudrate, timeout=0, write_timeout=0)
            self.serial.write(encode_command(self.seq, tuple(commands), armed))
            self.seq = (self.seq + 1) & 0xFFFF
            self.sent += 1
            waiting = self.serial.in_waiting
            if waiting:
                statuses = self.parser.feed(self.serial.read(waiting))
                self.last_status = statuses[-1] if statuses else self.last_status
        except (serial.SerialException, OSError):
            self.port_errors += 1
            self._drop_port()

    def _drop_port(self) -> None:
        if self.serial is not None:
            with contextlib.suppress(serial.SerialException, OSError):
                self.serial.close()
        self.serial = None

    def close(self) -> None:
        self.send((0.0, 0.0, 0.0, 0.0), armed=False)
        self._drop_port()


def make_thruster_output(config: CompanionConfig, link):
    settings = config.thruster_output
    if settings.backend == "board":
        return BoardOutput(settings.board_port, settings.board_baudrate)
    # ardupilot_lua: the script reads params 1-4
    first = settings.px4_first_actuator if settings.backend == "px4_actuator" else 1
    return LinkOutput(link.send_actuators, lambda c: px4_actuator_command(c, first))
