"""From the MPC's thruster forces (N) to what a backend sends. Pure: builders, no sockets.

Static curve of a thruster (ESC + propeller), command u in -1..1:

    force(u) = 0                                              for |u| <= deadband
    force(u) = sign(u) * F_max * ((|u| - deadband) / (1 - deadband)) ** exponent  otherwise

with F_max = max_forward_n for u > 0 and max_reverse_n for u < 0 (a propeller pushes less in
reverse). `force_to_command` is its inverse, so a requested force comes out as that force;
requests below min_force_n give 0 (motor stopped) rather than a motor stuttering at the edge
of its deadband.

Backends ([thruster_output].backend):
- "px4_actuator": MAV_CMD_DO_SET_ACTUATOR in a COMMAND_LONG, all four values in one command,
  for outputs set to "Peripheral via Actuator Set N". Stream it at the control rate; do not
  wait for the ack (MAVSDK's set_actuator does, 2 s timeout).
- "ardupilot_lua": ArduPilot. The same MAV_CMD_DO_SET_ACTUATOR (params 1-4), taken by the Lua
  script sitl_configs/scripts/nwps_thrusters.lua, which drives SERVO9-12 (1500 us + 500 us x
  command) for 200 ms per command: the autopilot stops the thrusters when the stream stops.
  (RC_CHANNELS_OVERRIDE is not used: a real ArduCopter 4.7 held overrides of channels 9-12
  for 10 s and more, and overrides mask its radio failsafe.)
- "board": the serial thruster board, companion.thruster_board.encode_command frames.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sensors.config import MILLISECONDS, Section, Thruster, read_settings, setting

MAV_CMD_DO_SET_ACTUATOR = 187
BACKENDS = ("px4_actuator", "ardupilot_lua", "board")
# The autopilot each backend needs (the board needs none).
BACKEND_AUTOPILOT = {"px4_actuator": "px4", "ardupilot_lua": "ardupilot"}


@dataclass(frozen=True)
class ThrusterOutputConfig:
    backend: str = setting("px4_actuator", choices=BACKENDS, help="what the commands go to")
    exponent: float = setting(2.0, min=1.0, max=4.0, help="the static curve's exponent")
    deadband: float = setting(0.05, min=0.0, max=0.5, help="command units")
    min_force_n: float = setting(
        0.02, unit="N", min=0.0, help="a smaller request gives 0 (motor stopped)"
    )
    px4_first_actuator: int = setting(
        1, min=1, help="the four thrusters are Actuator Set N..N+3 (N in 1..3)"
    )
    board_port: str = setting("/dev/ttyS1", help="the serial thruster board's port")
    board_baudrate: int = setting(115200, min=1200)
    board_watchdog_s: float = setting(
        0.2,
        unit="ms",
        min=20.0,
        max=5000.0,
        key="board_watchdog_ms",
        conversion=MILLISECONDS,
        help="the board's setting; the simulated board uses it",
    )


def read_thruster_output(s: Section) -> ThrusterOutputConfig:
    """Validate a [thruster_output] table; problems go to the section's list (keys named).
    Its backend's autopilot against [link].autopilot: companion/config.py."""
    out = read_settings(s, ThrusterOutputConfig)
    if out.px4_first_actuator > 3:
        s.fail("px4_first_actuator", f"expected 1..3 (4 of 6 slots), got {out.px4_first_actuator}")
    s.finish()
    return out


def command_to_force(u: float, thruster: Thruster, config: ThrusterOutputConfig) -> float:
    """The static curve: steady force (N, along the thruster's axis) for a command in -1..1."""
    u = max(-1.0, min(1.0, u))
    if abs(u) <= config.deadband:
        return 0.0
    f_max = thruster.max_forward_n if u > 0 else thruster.max_reverse_n
    fraction = (abs(u) - config.deadband) / (1.0 - config.deadband)
    return math.copysign(f_max * fraction**config.exponent, u)


def force_to_command(force_n: float, thruster: Thruster, config: ThrusterOutputConfig) -> float:
    """The inverse curve: command in -1..1 for a force (N), saturating at the thruster's max.

    NaN (no valid request) gives 0: stop, never "keep the last value".
    """
    if not abs(force_n) >= config.min_force_n or force_n == 0.0:
        return 0.0
    f_max = thruster.max_forward_n if force_n > 0 else thruster.max_reverse_n
    fraction = min(1.0, abs(force_n) / f_max) ** (1.0 / config.exponent)
    return math.copysign(config.deadband + (1.0 - config.deadband) * fraction, force_n)


def forces_to_commands(
    forces_n: tuple[float, ...], thrusters: tuple[Thruster, ...], config: ThrusterOutputConfig
) -> tuple[float, ...]:
    """One command per thruster, in configuration order."""
    return tuple(force_to_command(f, t, config) for f, t in zip(forces_n, thrusters, strict=True))


def px4_actuator_command(
    values: tuple[float, ...],
    first_actuator: int = 1,
    target_system: int = 1,
    target_component: int = 1,
) -> dict:
    """COMMAND_LONG fields for MAV_CMD_DO_SET_ACTUATOR carrying the four commands (-1..1).

    params 1-6 are Actuator Set 1-6: the four values sit at first_actuator..+3, the other
    slots are NaN ("leave unchanged"); param 7 = 0 selects the first group of six. Values are
    clamped; a NaN value is sent as 0 (a NaN would keep that thruster at its last value).
    """
    if len(values) != 4 or not 1 <= first_actuator <= 3:
        raise ValueError(
            f"need 4 values and first_actuator in 1..3, got {values}, {first_actuator}"
        )
    params = [math.nan] * 6
    for k, v in enumerate(values):
        params[first_actuator - 1 + k] = 0.0 if math.isnan(v) else max(-1.0, min(1.0, v))
    fields = {
        "target_system": target_system,
        "target_component": target_component,
        "command": MAV_CMD_DO_SET_ACTUATOR,
        "confirmation": 0,
    }
    fields.update({f"param{k + 1}": p for k, p in enumerate(params)})
    fields["param7"] = 0.0
    return fields
