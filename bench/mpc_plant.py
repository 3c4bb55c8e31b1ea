"""A small horizontal plant near a wall for the MPC benchmark and tests.

Deliberately not the MPC's model: its mass and drag may be scaled, it has an unmodelled wall
attraction growing near the wall, a step gust, thrusters that are rate-limited then lag, may
be stuck at zero, and a stiff wall the tool can touch. Frames as in mpc.model (the wall frame
and relative yaw of sensors.geometry, the yaw held constant by the autopilot), explicit Euler
in 1 ms substeps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mpc.controller import MpcState
from mpc.model import ThrusterModel, position_rates, rotation


@dataclass(frozen=True)
class PlantVariation:
    """How the plant differs from the model. Forces in N, wall frame."""

    mass_scale: float = 1.0
    drag_scale: float = 1.0
    wall_attraction_n: float = 0.0  # towards the wall at tool contact, e-folding 0.3 m
    gust_n: tuple[float, float] = (0.0, 0.0)
    gust_start_s: float = math.inf
    stuck_thrusters: tuple[int, ...] = ()  # always produce zero force
    wall_stiffness_n_per_m: float = 2000.0


@dataclass
class WallPlant:
    model: ThrusterModel
    variation: PlantVariation = field(default_factory=PlantVariation)
    distance_m: float = 2.5
    along_m: float = 0.0
    relative_yaw_rad: float = 0.0
    t: float = 0.0

    def __post_init__(self):
        self.velocity = np.zeros(2)  # v_x (towards the wall), v_y; wall frame
        self.forces = np.zeros(self.model.n_thrusters)

    def tool_gap_m(self) -> float:
        """Tool tip to wall along the normal (negative: pressed into it)."""
        return self.distance_m - self.model.tool_reach(self.relative_yaw_rad)

    def state(self) -> MpcState:
        return MpcState(
            distance_m=self.distance_m,
            along_m=self.along_m,
            vx_mps=float(self.velocity[0]),
            vy_mps=float(self.velocity[1]),
            relative_yaw_rad=self.relative_yaw_rad,
            thruster_forces_n=tuple(float(f) for f in self.forces),
        )

    def advance(self, commands, duration_s: float, substep_s: float = 0.001) -> None:
        """Apply the thruster commands (N) for duration_s."""
        model, v = self.model, self.variation
        commands = np.array(commands, dtype=float)
        commands[list(v.stuck_thrusters)] = 0.0
        tau = np.maximum(model.time_constant_s, substep_s)
        r = rotation(self.relative_yaw_rad)
        for _ in range(max(1, round(duration_s / substep_s))):
            target = self.forces + (commands - self.forces) * substep_s / tau
            limit = model.max_rate_n_per_s * substep_s
            self.forces += np.clip(target - self.forces, -limit, limit)
            v_body = r.T @ self.velocity
            drag = v.drag_scale * model.drag_body(v_body)
            force_w = r @ (model.allocation @ self.forces + drag) + self._external()
            self.velocity = self.velocity + substep_s * force_w / (v.mass_scale * model.mass_kg)
            d_rate, y_rate = position_rates(self.velocity)
            self.distance_m += substep_s * d_rate
            self.along_m += substep_s * y_rate
            self.t += substep_s

    def _external(self) -> np.ndarray:
        """Wall-frame forces the model does not know: attraction, gust, wall reaction."""
        v, gap = self.variation, self.tool_gap_m()
        force = np.array([v.wall_attraction_n * math.exp(-max(gap, 0.0) / 0.3), 0.0])
        if self.t >= v.gust_start_s:
            force += np.array(v.gust_n)
        if gap < 0:  # the wall pushes back on the tool, with some damping
            force[0] -= v.wall_stiffness_n_per_m * -gap + 20.0 * max(self.velocity[0], 0.0)
        return force
