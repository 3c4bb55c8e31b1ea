"""Actuators that act late, and the MPC's state seen from when its command will act.

propulsion = "tilt": the MPC's "thrusters" are the autopilot's attitude loop. Identified on
the real PX4 v1.16 SIH (docs/px4_sih.md), a setpoint acts after a dead time (45 ms in PX4,
plus the link and the sensors' latency) and then through about a first-order lag (2 zeta /
wn = 0.1 s). The MPC's model has the lag but no dead time: fed the state as measured, it plans
a first command that acts only a dead time later, and at the hold's 1.3 Hz that phase lag
made a limit cycle on the real PX4. So the MPC is given the state predicted over the dead
time with the commands already sent (a Smith predictor): its first command then acts at the
start of its own horizon.

``LaggedForces`` keeps the commands in flight; ``predict`` carries an MpcState over them.
Frames and units as mpc.model (wall frame, N, m, s).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

import numpy as np

from mpc.controller import MpcState
from mpc.model import ThrusterModel, position_rates

PREDICTION_STEPS = 4  # integration steps over the dead time


class LaggedForces:
    """Per-actuator force (N): each command acts dead_time_s after it was given, through a
    first-order lag of time_constant_s."""

    def __init__(self, time_constant_s: float, dead_time_s: float, n: int):
        self.tau, self.dead_time_s, self.n = time_constant_s, dead_time_s, n
        self.reset()

    def reset(self) -> None:
        self.forces: tuple[float, ...] = (0.0,) * self.n
        self._acting = self.forces  # the command acting now
        self._pending: deque[tuple[float, tuple[float, ...]]] = deque()  # (acts at, command)
        self._t: float | None = None

    def command(self, t: float, forces) -> None:
        """A command given at t (s): it acts from t + dead_time_s."""
        self._pending.append((t + self.dead_time_s, tuple(float(f) for f in forces)))

    def advance(self, t: float) -> tuple[float, ...]:
        """The forces at t (s); time never runs back."""
        if self._t is None:
            self._t = t
        if t > self._t:
            self.forces, self._acting = self._run(self._t, t, self.forces, self._acting, True)
            self._t = t
        return self.forces

    def path(self, steps: int) -> list[tuple[float, ...]]:
        """The forces at the ends of ``steps`` equal steps over the next dead time, from the
        commands already given (nothing changes)."""
        if self._t is None or self.dead_time_s <= 0.0:
            return [self.forces] * steps
        t0, h = self._t, self.dead_time_s / steps
        out, forces, acting = [], self.forces, self._acting
        for k in range(steps):
            forces, acting = self._run(t0 + k * h, t0 + (k + 1) * h, forces, acting, False)
            out.append(forces)
        return out

    def _run(self, t0, t1, forces, acting, consume: bool):
        """Forces from t0 to t1 through the commands that start acting in between."""
        pending = self._pending
        k = 0
        while k < len(pending) and pending[k][0] <= t1:
            at, command = pending[k]
            if at > t0:
                forces = self._lag(forces, acting, at - t0)
                t0 = at
            acting = command
            if consume:
                pending.popleft()
            else:
                k += 1
        return self._lag(forces, acting, t1 - t0), acting

    def _lag(self, forces, command, dt: float) -> tuple[float, ...]:
        gain = 1.0 - math.exp(-dt / self.tau) if dt > 0.0 else 0.0
        return tuple(f + gain * (c - f) for f, c in zip(forces, command, strict=True))


def predict(
    model: ThrusterModel,
    state: MpcState,
    forces_path: list[tuple[float, ...]],
    duration_s: float,
    disturbance_w: np.ndarray,
) -> MpcState:
    """The state after duration_s under forces_path (the forces at the ends of equal steps
    over it), the disturbance (N, wall frame) held; relative yaw held."""
    if duration_s <= 0.0 or not forces_path:
        return state
    h = duration_s / len(forces_path)
    position = np.array([state.distance_m, state.along_m])
    velocity = np.array([state.vx_mps, state.vy_mps])
    forces = np.array(state.thruster_forces_n, float)
    psi = state.relative_yaw_rad
    for step_forces in forces_path:
        after = np.array(step_forces, float)
        accel = model.acceleration(velocity, 0.5 * (forces + after), psi, disturbance_w)
        position = position + h * position_rates(velocity) + 0.5 * h * h * position_rates(accel)
        velocity = velocity + h * accel
        forces = after
    return replace(
        state,
        distance_m=float(position[0]),
        along_m=float(position[1]),
        vx_mps=float(velocity[0]),
        vy_mps=float(velocity[1]),
        thruster_forces_n=tuple(float(f) for f in forces),
    )
