"""The mock PX4's parameters: the table (PX4's names) and the PARAM_* service that reads and
sets them, integers encoded as PX4 does (their raw bytes in PARAM_VALUE's float).
"""

from __future__ import annotations

import math
import struct

from pymavlink.dialects.v20 import common as mavlink

PARAM_INT32, PARAM_REAL32 = mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32
# PX4 parameter names; ints travel as raw bytes in PARAM_VALUE's float like PX4 does.
DEFAULT_PARAMS: dict[str, int | float] = {
    "COM_OF_LOSS_T": 0.5,  # s without setpoints before OFFBOARD falls back (px4_nwps.params)
    "COM_OBL_RC_ACT": 1,  # 0: Position (Altitude without a position), 1: Altitude
    "COM_DISARM_LAND": 2.0,  # s landed after a flight before auto-disarm
    "EKF2_EV_CTRL": 3,  # vision: bit 0 horizontal, bit 1 vertical
    "EKF2_HGT_REF": 3,  # 0 baro, 2 rangefinder, 3 vision (falls back to baro)
    "EKF2_GPS_CTRL": 0,  # no GNSS indoors
    "EKF2_EV_DELAY": 0.0,  # ms; accepted, not modelled
    "EKF2_EVP_NOISE": 0.1,  # m, vision position noise assumed when no covariance comes
    "EKF2_NOAID_TOUT": 1_000_000,  # us of dead reckoning, then no horizontal position
    "MPC_THR_HOVER": 0.5,  # normalised thrust that hovers: thrust 1.0 = weight / this
    "MPC_TILTMAX_AIR": 20.0,  # deg
    "MPC_XY_P": 0.95,
    "MPC_XY_VEL_P_ACC": 1.8,
    "MPC_XY_VEL_I_ACC": 0.4,
    "MPC_XY_VEL_MAX": 3.0,
    "MPC_VEL_MANUAL": 2.0,  # m/s at full stick in Position mode
    "MPC_Z_P": 1.0,
    "MPC_Z_VEL_P_ACC": 4.0,
    "MPC_Z_VEL_I_ACC": 2.0,
    "MPC_Z_VEL_MAX_UP": 1.5,
    "MPC_Z_VEL_MAX_DN": 1.0,
    "MPC_MAN_Y_MAX": 90.0,  # deg/s at full yaw stick
    "MPC_TKO_SPEED": 1.0,
    "MPC_LAND_SPEED": 0.7,
    "MIS_TAKEOFF_ALT": 2.5,
    "RC_MAP_ROLL": 1,
    "RC_MAP_PITCH": 2,
    "RC_MAP_THROTTLE": 3,
    "RC_MAP_YAW": 4,
}


def int_to_param_float(value: int) -> float:
    """PX4's PARAM_VALUE encoding of an INT32 parameter: its raw bytes read as a float."""
    return struct.unpack("<f", struct.pack("<i", value))[0]


def param_float_to_int(value: float) -> int:
    """Inverse of int_to_param_float."""
    return struct.unpack("<i", struct.pack("<f", value))[0]


class ParametersMixin:
    """MockPx4's parameters: ``_param`` (a behaviour setting by its PX4 name) and
    PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET answered with PARAM_VALUE."""

    def _param(self, name: str) -> int | float:
        """Flavour hook: a behaviour setting by its PX4 name (here: the parameter itself)."""
        return self.params[name]

    def _on_param_request_list(self, msg, _now: float) -> None:
        if self._for_us(msg):
            for index, name in enumerate(self.params):
                self._send_param(name, index)

    def _on_param_request_read(self, msg, _now: float) -> None:
        if not self._for_us(msg):
            return
        names = list(self.params)
        if msg.param_index >= 0:
            name = names[msg.param_index] if msg.param_index < len(names) else None
        else:
            name = msg.param_id if msg.param_id in self.params else None
        if name is None:
            self.dropped["unknown parameter"] += 1
            return
        self._send_param(name, names.index(name))

    def _on_param_set(self, msg, _now: float) -> None:
        if not self._for_us(msg):
            return
        name = msg.param_id
        if name not in self.params:
            self.dropped["unknown parameter"] += 1
            return
        if msg.param_type == PARAM_REAL32:
            value: float = msg.param_value
        else:
            value = self._decode_int_param(msg.param_value)
        if not math.isfinite(value):
            self.dropped["parameter not finite"] += 1
            return
        self.params[name] = round(value) if isinstance(self.params[name], int) else float(value)
        self._send_param(name, list(self.params).index(name))

    def _send_param(self, name: str, index: int) -> None:
        value = self.params[name]
        if isinstance(value, int):
            encoded, kind = self._encode_int_param(value), PARAM_INT32
        else:
            encoded, kind = value, PARAM_REAL32
        self._mav.param_value_send(name.encode(), encoded, kind, len(self.params), index)

    @staticmethod
    def _encode_int_param(value: int) -> float:
        """Flavour hook: PX4 sends an integer parameter's raw bytes (PARAM_ENCODE_BYTEWISE)."""
        return int_to_param_float(value)

    @staticmethod
    def _decode_int_param(value: float) -> int:
        """Flavour hook: the inverse of _encode_int_param."""
        return param_float_to_int(value)
