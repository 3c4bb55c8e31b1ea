"""The mock autopilot's flight control: the pilot's sticks (RC), each mode's setpoint, the
OFFBOARD setpoints (SET_ATTITUDE_TARGET, SET_POSITION_TARGET_LOCAL_NED) and their stream
rules, and the cascade position P -> velocity PI -> acceleration -> tilt and collective thrust
(a RotorCommand). World NED, body FRD, SI units.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sensors.geometry import GRAVITY_MPS2
from sim.interfaces import RotorCommand
from sim.mocks.link import _quat_to_euler
from sim.mocks.px4_modes import Px4Mode

RC_LOSS_S = 0.5  # PX4 COM_RC_LOSS_T
SETPOINT_GAP_S = 0.5  # a gap longer than this breaks the stream (the 2 Hz minimum)
OFFBOARD_WARMUP_S = 1.0  # PX4 docs: setpoints must stream for > 1 s before OFFBOARD
STICK_DEADZONE = 0.1  # PX4 MPC_HOLD_DZ
# MAVLink frames and type_mask bits used by the setpoint messages.
FRAME_LOCAL_NED, FRAME_BODY_NED = mavlink.MAV_FRAME_LOCAL_NED, mavlink.MAV_FRAME_BODY_NED


def _heading_to_ned(forward: float, right: float, yaw: float) -> tuple[float, float]:
    """A horizontal vector in the heading frame (forward, right) -> (north, east)."""
    return (
        forward * math.cos(yaw) - right * math.sin(yaw),
        forward * math.sin(yaw) + right * math.cos(yaw),
    )


def tilt_and_thrust(
    accel_ned: np.ndarray, yaw: float, mass_kg: float, max_tilt_rad: float, max_thrust_n: float
) -> RotorCommand:
    """The attitude and collective thrust that give the vehicle the acceleration accel_ned.

    accel_ned (m/s^2, world NED) excludes gravity. Vertical acceleration has priority: the
    horizontal part is cut down to max_tilt_rad; thrust is kept between 10 % of the weight and
    max_thrust_n. yaw (rad) is passed through.
    """
    thrust = mass_kg * (accel_ned - np.array([0.0, 0.0, GRAVITY_MPS2]))  # NED, points up (z < 0)
    thrust[2] = min(thrust[2], -0.1 * mass_kg * GRAVITY_MPS2)
    horizontal = math.hypot(thrust[0], thrust[1])
    limit = -thrust[2] * math.tan(max_tilt_rad)
    if horizontal > limit:
        thrust[:2] *= limit / horizontal
    magnitude = float(np.linalg.norm(thrust))
    z_body = -thrust / magnitude  # body z axis (down) in NED
    cy, sy = math.cos(yaw), math.sin(yaw)
    zx, zy = cy * z_body[0] + sy * z_body[1], -sy * z_body[0] + cy * z_body[1]
    roll = math.asin(max(-1.0, min(1.0, -zy)))
    pitch = math.atan2(zx, z_body[2])
    return RotorCommand(roll, pitch, yaw, min(magnitude, max_thrust_n))


@dataclass
class Setpoint:
    """What a flight mode asks of the cascade, per NED axis: NaN means "not controlled".

    An axis with a position is held there (velocity as feed-forward); with only a velocity it
    tracks it; with neither it takes the acceleration directly. World NED, m, m/s, m/s^2, rad.
    """

    position: np.ndarray
    velocity: np.ndarray
    acceleration: np.ndarray
    yaw: float
    max_up_mps: float | None = None


def _setpoint(
    pos: Sequence[float] = (math.nan,) * 3,
    vel: Sequence[float] = (math.nan,) * 3,
    *,
    yaw: float,
    up: float | None = None,
) -> Setpoint:
    """A position and/or velocity setpoint with no acceleration feed-forward (world NED)."""
    return Setpoint(np.array(pos, float), np.array(vel, float), np.zeros(3), yaw, up)


@dataclass(frozen=True)
class AttitudeSetpoint:
    """An OFFBOARD SET_ATTITUDE_TARGET: attitude (rad, FRD w.r.t. NED), thrust 0..1."""

    roll: float
    pitch: float
    yaw: float
    thrust: float


class ControlMixin:
    """MockPx4's control: ``_control(t)``, the RotorCommand of the mode flown, from the
    sticks, the mode's setpoint or the offboard setpoint, through the cascade."""

    def offboard_ready(self, t: float) -> bool:
        """PX4's rule: setpoints arriving at > 2 Hz for more than a second."""
        return t - self._sp_t <= SETPOINT_GAP_S and t - self._sp_stream_start > OFFBOARD_WARMUP_S

    def _on_set_attitude_target(self, msg, now: float) -> None:
        if not self._for_us(msg):
            return
        needed = (
            mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
            | mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
        )
        if msg.type_mask & needed:
            self.dropped["SET_ATTITUDE_TARGET without attitude and thrust"] += 1
            return
        if not all(math.isfinite(v) for v in (*msg.q, msg.thrust)):
            self.dropped["SET_ATTITUDE_TARGET not finite"] += 1
            return
        roll, pitch, yaw = _quat_to_euler(msg.q)
        self._accept_setpoint(
            AttitudeSetpoint(roll, pitch, yaw, min(1.0, max(0.0, msg.thrust))), now
        )

    def _on_set_position_target_local_ned(self, msg, now: float) -> None:
        if not self._for_us(msg):
            return
        if msg.coordinate_frame not in (FRAME_LOCAL_NED, FRAME_BODY_NED):
            self.dropped["SET_POSITION_TARGET_LOCAL_NED frame"] += 1
            return
        mask = msg.type_mask
        fields = ((msg.x, msg.y, msg.z), (msg.vx, msg.vy, msg.vz), (msg.afx, msg.afy, msg.afz))
        vectors = [
            np.array([v if not mask & (1 << (3 * k + i)) else math.nan for i, v in enumerate(f)])
            for k, f in enumerate(fields)
        ]
        if all(np.isnan(v).all() for v in vectors):
            self.dropped["SET_POSITION_TARGET_LOCAL_NED ignores everything"] += 1
            return
        pos, vel, acc = vectors
        if msg.coordinate_frame == FRAME_BODY_NED:  # relative to the vehicle, heading-aligned
            yaw = self.attitude_estimate[2]
            pos[:2] = _heading_to_ned(pos[0], pos[1], yaw)
            pos = pos + self.estimator.position
            vel[:2] = _heading_to_ned(vel[0], vel[1], yaw)
            acc[:2] = _heading_to_ned(acc[0], acc[1], yaw)
        yaw_sp = math.nan if mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE else msg.yaw
        self._offboard_yaw_rate = (
            math.nan if mask & mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE else msg.yaw_rate
        )
        self._accept_setpoint(Setpoint(pos, vel, np.nan_to_num(acc), yaw_sp), now)

    def _accept_setpoint(self, sp: Setpoint | AttitudeSetpoint, now: float) -> None:
        if now - self._sp_t > SETPOINT_GAP_S:
            self._sp_stream_start = now
        self._sp_t = now
        self._offboard_sp = sp

    def _on_rc_channels_override(self, msg, now: float) -> None:
        if not self._for_us(msg):
            return
        old = list(self._rc) + [0] * (18 - len(self._rc))
        values = [getattr(msg, f"chan{i}_raw") for i in range(1, 19)]
        # 0 releases a channel, UINT16_MAX leaves it as it was
        merged = [old[i] if v == 65535 else v for i, v in enumerate(values)]
        self.set_rc_channels(now, merged)

    def _sticks(self, t: float) -> tuple[float, float, float, float]:
        """(roll, pitch, yaw) in -1..1 and throttle in 0..1; centred without a live RC."""
        rc = self._rc_input(t)
        if not rc:
            return 0.0, 0.0, 0.0, 0.5

        def channel(param: str) -> float:
            i = int(self._param(param)) - 1
            value = rc[i] if 0 <= i < len(rc) else 0
            return value if 0 < value < 65535 else 1500  # 0 / UINT16_MAX: no value

        def centred(value: float) -> float:
            return max(-1.0, min(1.0, (value - 1500) / 500))

        throttle = max(0.0, min(1.0, (channel("RC_MAP_THROTTLE") - 1000) / 1000))
        return (
            centred(channel("RC_MAP_ROLL")),
            centred(channel("RC_MAP_PITCH")),
            centred(channel("RC_MAP_YAW")),
            throttle,
        )

    def _rc_input(self, t: float) -> tuple[int, ...]:
        """Flavour hook: the RC channels the autopilot flies on (us), () while RC is lost."""
        return self._rc if t - self._rc_t <= RC_LOSS_S else ()

    @staticmethod
    def _deadzone(stick: float) -> float:
        if abs(stick) <= STICK_DEADZONE:
            return 0.0
        return math.copysign((abs(stick) - STICK_DEADZONE) / (1 - STICK_DEADZONE), stick)

    def _control(self, t: float) -> RotorCommand:
        if not self.armed:
            return RotorCommand(0.0, 0.0, self.attitude_estimate[2], 0.0)
        if self.mode == Px4Mode.OFFBOARD:
            return self._offboard(t)
        roll_s, pitch_s, yaw_s, throttle = self._sticks(t)
        if not self.mode.is_auto:  # the pilot has the sticks
            self._yaw_sp += math.radians(float(self._param("MPC_MAN_Y_MAX"))) * yaw_s * self.dt
        tilt = math.radians(float(self._param("MPC_TILTMAX_AIR")))
        if self.mode.is_manual:
            hover = float(self._param("MPC_THR_HOVER"))  # mid stick hovers (PX4's thrust curve)
            frac = (
                2 * throttle * hover if throttle < 0.5 else hover + (2 * throttle - 1) * (1 - hover)
            )
            return RotorCommand(
                roll_s * tilt, -pitch_s * tilt, self._yaw_sp, frac * self.max_thrust_n
            )
        climb = self._deadzone(2 * throttle - 1)
        if self.landed and climb <= 0 and self.mode in (Px4Mode.ALTCTL, Px4Mode.POSCTL):
            return self._idle()
        if self.mode == Px4Mode.AUTO_LAND and self.landed:
            return self._idle()
        return self._cascade(self._mode_setpoint(roll_s, pitch_s, climb, tilt))

    def _idle(self) -> RotorCommand:
        """On the ground and not asked to climb: spin at idle, forget the holds."""
        self._vel_integral[:] = 0.0
        self._hold[:] = math.nan
        return RotorCommand(0.0, 0.0, self._yaw_sp, 0.1 * self.mass_kg * GRAVITY_MPS2)

    def _mode_setpoint(self, roll_s: float, pitch_s: float, climb: float, tilt: float) -> Setpoint:
        p = self.estimator.position
        if self.mode == Px4Mode.AUTO_TAKEOFF:
            up = float(self._param("MPC_TKO_SPEED"))
            return _setpoint(self._takeoff_target, yaw=self._yaw_sp, up=up)
        if self.mode == Px4Mode.AUTO_LOITER:
            self._hold = np.where(np.isnan(self._hold), p, self._hold)
            return _setpoint(self._hold, yaw=self._yaw_sp)
        if self.mode == Px4Mode.AUTO_LAND:
            if self.estimator.xy_valid:
                self._hold[:2] = np.where(np.isnan(self._hold[:2]), p[:2], self._hold[:2])
            land = float(self._param("MPC_LAND_SPEED"))
            return _setpoint(
                (self._hold[0], self._hold[1], math.nan), (0, 0, land), yaw=self._yaw_sp
            )
        # Altitude and Position modes: the throttle stick climbs, centred it holds altitude
        pos, vel, acc = np.full(3, math.nan), np.full(3, math.nan), np.zeros(3)
        if climb:
            self._hold[2] = math.nan
            vel[2] = -climb * float(
                self._param("MPC_Z_VEL_MAX_UP" if climb > 0 else "MPC_Z_VEL_MAX_DN")
            )
        else:
            self._hold[2] = p[2] if math.isnan(self._hold[2]) else self._hold[2]
            pos[2] = self._hold[2]
        forward, right = self._deadzone(pitch_s), self._deadzone(roll_s)
        if self.mode == Px4Mode.ALTCTL:  # sticks tilt the vehicle, nothing holds it
            acc[:2] = _heading_to_ned(
                GRAVITY_MPS2 * math.tan(forward * tilt),
                GRAVITY_MPS2 * math.tan(right * tilt),
                self._yaw_sp,
            )
        elif forward or right:
            self._hold[:2] = math.nan
            vmax = float(self._param("MPC_VEL_MANUAL"))
            vel[:2] = _heading_to_ned(forward * vmax, right * vmax, self._yaw_sp)
        else:
            self._hold[:2] = np.where(np.isnan(self._hold[:2]), p[:2], self._hold[:2])
            pos[:2] = self._hold[:2]
        return Setpoint(pos, vel, acc, self._yaw_sp)

    def _offboard(self, _t: float) -> RotorCommand:
        sp = self._offboard_sp
        if isinstance(sp, AttitudeSetpoint):
            return RotorCommand(sp.roll, sp.pitch, sp.yaw, sp.thrust * self.max_thrust_n)
        if math.isfinite(self._offboard_yaw_rate):
            self._yaw_sp += self._offboard_yaw_rate * self.dt
        elif math.isfinite(sp.yaw):
            self._yaw_sp = sp.yaw
        return self._cascade(Setpoint(sp.position, sp.velocity, sp.acceleration, self._yaw_sp))

    def _cascade(self, sp: Setpoint) -> RotorCommand:
        """Position P -> velocity PI -> acceleration -> tilt and thrust (world NED)."""
        p, v = self.estimator.position, self.estimator.velocity
        kp = self._per_axis("MPC_XY_P", "MPC_Z_P")
        kv = self._per_axis("MPC_XY_VEL_P_ACC", "MPC_Z_VEL_P_ACC")
        ki = self._per_axis("MPC_XY_VEL_I_ACC", "MPC_Z_VEL_I_ACC")
        held = np.isfinite(sp.position)
        vel_sp = np.where(
            held,
            kp * (np.where(held, sp.position, 0) - p) + np.nan_to_num(sp.velocity),
            sp.velocity,
        )
        speed = math.hypot(np.nan_to_num(vel_sp[0]), np.nan_to_num(vel_sp[1]))
        vmax = float(self._param("MPC_XY_VEL_MAX"))
        if speed > vmax:
            vel_sp[:2] *= vmax / speed
        up = sp.max_up_mps if sp.max_up_mps is not None else float(self._param("MPC_Z_VEL_MAX_UP"))
        vel_sp[2] = min(max(vel_sp[2], -up), float(self._param("MPC_Z_VEL_MAX_DN")))
        active = np.isfinite(vel_sp)
        error = np.where(active, vel_sp - v, 0.0)
        self._vel_integral = np.where(
            active, np.clip(self._vel_integral + ki * error * self.dt, -3, 3), 0.0
        )
        accel = sp.acceleration + np.where(active, kv * error + self._vel_integral, 0.0)
        tilt = math.radians(float(self._param("MPC_TILTMAX_AIR")))
        return tilt_and_thrust(accel, sp.yaw, self.mass_kg, tilt, self.max_thrust_n)

    def _per_axis(self, horizontal: str, vertical: str) -> np.ndarray:
        """A gain per NED axis from its horizontal and vertical parameters."""
        xy, z = float(self._param(horizontal)), float(self._param(vertical))
        return np.array([xy, xy, z])
