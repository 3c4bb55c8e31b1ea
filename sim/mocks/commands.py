"""The mock autopilot's commands: COMMAND_LONG / COMMAND_INT acknowledged, arming and disarming,
take-off, land, mode requests (DO_SET_MODE, SET_MODE) and the mode's encoding, and
DO_SET_ACTUATOR for the thrusters.
"""

from __future__ import annotations

import math

from pymavlink.dialects.v20 import common as mavlink

from sim.mocks.link import (
    ACCEPTED,
    DENIED,
    EARTH_RADIUS_M,
    REF_ALT_M,
    REF_LAT_DEG,
    REF_LON_DEG,
    REJECTED,
    SYSID,
    UNSUPPORTED,
    _whole,
)
from sim.mocks.px4_modes import MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, Px4Mode

FORCE_ARM_MAGIC = 21196  # ARM_DISARM param2 that skips the checks, as in PX4


class CommandsMixin:
    """MockPx4's command handlers (``_commands``, set up by MockPx4, maps a command to one):
    each returns the MAV_RESULT that ``_command`` acknowledges."""

    def _on_command_long(self, msg, now: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6)
        self._command(msg, params + (msg.param7,), now)

    def _on_command_int(self, msg, now: float) -> None:
        params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y))
        self._command(msg, params + (msg.z,), now)

    def _command(self, msg, params: tuple[float, ...], now: float) -> None:
        if not self._for_us(msg):
            return
        handler = self._commands.get(msg.command)
        result = handler(params, now) if handler else UNSUPPORTED
        self.acks.append((now, msg.command, result))
        self._mav.command_ack_send(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _cmd_arm_disarm(self, p: tuple[float, ...], now: float) -> int:
        force = _whole(p[1]) == FORCE_ARM_MAGIC
        if _whole(p[0]) not in (0, 1):
            return DENIED
        if _whole(p[0]) == 0:
            if not self.armed:
                return ACCEPTED
            if not (self.landed or force):
                self._statustext(now, "Disarming denied: not landed", mavlink.MAV_SEVERITY_WARNING)
                return DENIED
            self._arm(now, False, "by command")
            return ACCEPTED
        if self.armed:
            return ACCEPTED
        problem = self._arming_problem(now)
        if problem and not force:
            self._statustext(now, f"Arming denied: {problem}", mavlink.MAV_SEVERITY_CRITICAL)
            return DENIED
        self._arm(now, True, "by command")
        return ACCEPTED

    def _arming_problem(self, now: float) -> str:
        if self.mode.needs_position and not self.estimator.xy_valid:
            return "no position estimate"
        if self.mode == Px4Mode.OFFBOARD and not self.offboard_ready(now):
            return "no offboard signal"
        if self.mode == Px4Mode.AUTO_LAND:
            return "in Land mode"
        return ""

    def _cmd_takeoff(self, p: tuple[float, ...], now: float) -> int:
        if not self.armed or not self.estimator.xy_valid:
            return DENIED
        self._set_mode(now, Px4Mode.AUTO_TAKEOFF, "Takeoff")
        if math.isfinite(p[4]) and math.isfinite(p[5]):  # lat, lon: PX4 flies there (NaN: here)
            north = math.radians(p[4] - REF_LAT_DEG) * EARTH_RADIUS_M
            east = math.radians(p[5] - REF_LON_DEG) * EARTH_RADIUS_M
            self._takeoff_target[:2] = (north, east * math.cos(math.radians(REF_LAT_DEG)))
        if math.isfinite(p[6]):  # param7: altitude AMSL; local down 0 is REF_ALT_M
            self._takeoff_target[2] = REF_ALT_M - p[6]
        return ACCEPTED

    def _cmd_land(self, _p: tuple[float, ...], now: float) -> int:
        if not self.armed:
            return DENIED
        self._set_mode(now, Px4Mode.AUTO_LAND, "Land")
        return ACCEPTED

    def _cmd_set_mode(self, p: tuple[float, ...], now: float) -> int:
        if not _whole(p[0]) & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return DENIED
        return self._request_mode(self._decode_mode(_whole(p[1]), _whole(p[2])), now)

    def _on_set_mode(self, msg, now: float) -> None:
        if msg.target_system in (0, SYSID) and msg.base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            self._request_mode(self._decode_custom_mode(msg.custom_mode), now)

    def _decode_mode(self, param2: int, param3: int) -> Px4Mode | None:
        """Flavour hook: the mode DO_SET_MODE(param2, param3) asks for, None if not flown."""
        return Px4Mode.from_main_sub(param2, param3)

    def _decode_custom_mode(self, custom_mode: int) -> Px4Mode | None:
        """Flavour hook: the mode a SET_MODE.custom_mode asks for, None if not flown."""
        return Px4Mode.from_custom_mode(custom_mode)

    def _custom_mode(self) -> int:
        """Flavour hook: HEARTBEAT.custom_mode for the mode flown."""
        return self.mode.custom_mode

    def _request_mode(self, mode: Px4Mode | None, now: float) -> int:
        if mode is None:
            return DENIED
        if mode.needs_position and not self.estimator.xy_valid:
            self._statustext(now, f"{mode.name} denied: no position", mavlink.MAV_SEVERITY_WARNING)
            return DENIED
        if mode == Px4Mode.OFFBOARD and not self.offboard_ready(now):
            self._statustext(
                now, "OFFBOARD denied: no setpoint stream", mavlink.MAV_SEVERITY_WARNING
            )
            return REJECTED
        self._set_mode(now, mode, "Commanded")
        return ACCEPTED

    def _cmd_set_actuator(self, p: tuple[float, ...], _now: float) -> int:
        values = p[:4]
        if any(math.isfinite(v) and abs(v) > 1.0 for v in values):
            self.dropped["DO_SET_ACTUATOR out of -1..1"] += 1
            return DENIED
        self.actuator_commands = tuple(values)
        for i, v in enumerate(values[: len(self.thruster_commands)]):
            if math.isfinite(v):
                self.thruster_commands[i] = float(v)
        return ACCEPTED
