"""Altitude hold for the offboard attitude setpoint: normalised thrust from the fused height.

The horizontal modes command the vehicle level (roll = pitch = 0), yaw from the mode and this
thrust, so the main rotors keep height while the thrusters move the vehicle. The throttle stick
keeps its usual meaning: centred holds the height, deflected moves the height target at up to
max_climb_mps. A PID on height gives an acceleration demand (gains in SI: 1/s^2, 1/s^3, 1/s),
which becomes thrust around the hover value; the integral absorbs a wrong hover value and
battery sag. Heights are "up" (m above the NED origin, = -down). Pure: state in, state out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sensors.config import setting
from sensors.geometry import GRAVITY_MPS2


@dataclass(frozen=True)
class AltitudeConfig:
    hover_thrust: float = setting(
        0.5, min=0.0, max=1.0, help="normalised thrust that carries the weight (0..1)"
    )
    kp_per_s2: float = setting(4.0, unit="1/s^2", min=0.0, help="m/s^2 per m of height error")
    ki_per_s3: float = setting(
        1.0, unit="1/s^3", min=0.0, help="m/s^2 per m*s of accumulated error"
    )
    kd_per_s: float = setting(3.5, unit="1/s", min=0.0, help="m/s^2 per m/s of climb-rate error")
    max_climb_mps: float = setting(0.5, unit="m/s", min=0.0, help="full throttle stick")
    max_error_m: float = setting(
        1.0, unit="m", min=0.0, help="the target never runs further than this from the vehicle"
    )
    max_accel_mps2: float = setting(4.0, unit="m/s^2", min=0.0, help="the demand's limit")
    max_integral_mps2: float = setting(3.0, unit="m/s^2", min=0.0, help="the I term's limit")
    min_thrust: float = setting(0.1, min=0.0, max=1.0, help="normalised, < hover_thrust")
    max_thrust: float = setting(0.9, min=0.0, max=1.0, help="normalised, > hover_thrust")
    max_dt_s: float = 0.1  # not a setting: longer gaps integrate as this


@dataclass(frozen=True)
class AltitudeState:
    t: float  # s, time of the last step
    target_m: float  # height target, up
    integral_mps2: float = 0.0  # the I term, already in m/s^2


def start_altitude(t: float, height_m: float) -> AltitudeState:
    """Hold the current height (call when setpoints start to flow)."""
    return AltitudeState(t, height_m)


def step_altitude(
    config: AltitudeConfig,
    state: AltitudeState,
    t: float,
    height_m: float,
    climb_mps: float,
    throttle: float | None,
) -> tuple[AltitudeState, float]:
    """One step: (next state, thrust 0..1) from the fused height and climb rate (up, m, m/s).

    throttle is the shaped stick in -1..1 (None, an invalid channel, holds the height).
    """
    if not (math.isfinite(height_m) and math.isfinite(climb_mps)):  # hover, never a NaN thrust
        return AltitudeState(t, state.target_m, state.integral_mps2), config.hover_thrust
    dt = min(max(t - state.t, 0.0), config.max_dt_s)
    rate = (throttle or 0.0) * config.max_climb_mps
    target = state.target_m + rate * dt
    target = min(max(target, height_m - config.max_error_m), height_m + config.max_error_m)
    error = target - height_m
    demand = config.kp_per_s2 * error + config.kd_per_s * (rate - climb_mps)
    accel = _clamp(demand + state.integral_mps2, config.max_accel_mps2)
    thrust = config.hover_thrust * (1.0 + accel / GRAVITY_MPS2)
    clipped = min(max(thrust, config.min_thrust), config.max_thrust)
    integral = state.integral_mps2
    # Conditional integration: no wind-up while the output is saturated in the error's direction.
    if clipped == thrust or (thrust > clipped) != (error > 0):
        integral = _clamp(integral + config.ki_per_s3 * error * dt, config.max_integral_mps2)
    return AltitudeState(t, target, integral), clipped


def _clamp(x: float, limit: float) -> float:
    return min(max(x, -limit), limit)
