"""The horizontal model of the vehicle near a wall, shared by the MPC, its observer and fallback.

Frames and relative yaw as sensors.geometry (the wall frame W: x along the wall normal n,
towards the wall; y along the wall, right when facing it; relative yaw psi the bearing of n
from body x, clockwise seen from above, as the estimator's ``wall_yaw_rad``). Body vectors
map into W by ``rotation(psi)``.

The state is x = (d, y, v_x, v_y, f_1..f_m): d the distance from the body origin to the wall,
y the position along the wall, (v_x, v_y) the velocity in W, and the actual force of each
thruster (they lag their commands u with a first-order time constant). Approaching the wall
is v_x > 0, and d falls: d/dt (d, y) = ``position_rates(v_x, v_y)`` = (-v_x, v_y).

Drag acts per body axis: c v + q |v| v. The prediction linearises the quadratic part about the
current velocity (exact at the start of the horizon, where it matters most); the observer uses
the full nonlinear drag, so its disturbance estimate carries only what the model lacks.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from sensors.config import Vehicle

N_POS = 4  # d, y, v_x, v_y
_POSITION_SIGNS = np.array([-1.0, 1.0])  # d/dt (d, y) per wall-frame velocity component


def position_rates(velocity_w):
    """d/dt (d, y) (m/s) at the wall-frame velocity (v_x, v_y): (-v_x, v_y), the distance
    falling as the vehicle moves towards the wall. NumPy array or CasADi SX."""
    if isinstance(velocity_w, ca.SX | ca.MX):
        return velocity_w * ca.DM(_POSITION_SIGNS)
    return velocity_w * _POSITION_SIGNS


def rotation(psi):
    """2x2 rotation taking body-frame (x, y) vectors into the wall frame (psi the relative yaw,
    sensors.geometry); float or CasADi SX. Its first row is the wall normal in the body frame."""
    if isinstance(psi, ca.SX | ca.MX):
        c, s = ca.cos(psi), ca.sin(psi)
        return ca.vertcat(ca.horzcat(c, s), ca.horzcat(-s, c))
    c, s = np.cos(psi), np.sin(psi)
    return np.array([[c, s], [-s, c]])


@dataclass(frozen=True)
class ThrusterModel:
    """Plant numbers from the vehicle configuration, as arrays. Vectors in body FRD."""

    mass_kg: float
    drag_linear: np.ndarray  # (2,) N s/m, body x, y
    drag_quadratic: np.ndarray  # (2,) N s^2/m^2
    allocation: np.ndarray  # (2, m): body (Fx, Fy) per unit thruster force
    moment_arm: np.ndarray  # (m,): yaw moment (N m, about body z) per unit thruster force
    max_forward_n: np.ndarray  # (m,)
    max_reverse_n: np.ndarray  # (m,)
    time_constant_s: np.ndarray  # (m,)
    max_rate_n_per_s: np.ndarray  # (m,)
    tool_tip_m: np.ndarray  # (2,) body x, y of the tool tip

    @classmethod
    def from_vehicle(cls, vehicle: Vehicle) -> ThrusterModel:
        ts = vehicle.thrusters
        axes = np.array([t.axis[:2] for t in ts]).T
        positions = np.array([t.position_m[:2] for t in ts]).T
        return cls(
            mass_kg=vehicle.mass_kg,
            drag_linear=np.array(vehicle.drag_linear_n_s_per_m),
            drag_quadratic=np.array(vehicle.drag_quadratic_n_s2_per_m2),
            allocation=axes,
            moment_arm=positions[0] * axes[1] - positions[1] * axes[0],
            max_forward_n=np.array([t.max_forward_n for t in ts]),
            max_reverse_n=np.array([t.max_reverse_n for t in ts]),
            time_constant_s=np.array([t.time_constant_s for t in ts]),
            max_rate_n_per_s=np.array([t.max_rate_n_per_s for t in ts]),
            tool_tip_m=np.array(vehicle.tool_tip_m[:2]),
        )

    @property
    def n_thrusters(self) -> int:
        return self.allocation.shape[1]

    def tool_reach(self, psi: float) -> float:
        """How far ahead of the body origin, along the wall normal, the tool tip is (m)."""
        return float(rotation(psi)[0] @ self.tool_tip_m)

    def drag_body(self, v_body: np.ndarray) -> np.ndarray:
        """Drag force (N, body x, y) at body velocity v_body (m/s), opposing the motion."""
        return -(self.drag_linear * v_body + self.drag_quadratic * np.abs(v_body) * v_body)

    def acceleration(
        self, velocity_w: np.ndarray, forces: np.ndarray, psi: float, disturbance_w: np.ndarray
    ) -> np.ndarray:
        """d/dt (v_x, v_y) with full nonlinear drag; disturbance_w in N, wall frame."""
        r = rotation(psi)
        v_body = r.T @ velocity_w
        force_w = r @ (self.allocation @ forces + self.drag_body(v_body)) + disturbance_w
        return force_w / self.mass_kg

    def continuous(self, x, u, psi, v_lin_body, disturbance_w, h: float):
        """dx/dt of the linearised model (CasADi SX) about v_lin_body; h is the RK4 step."""
        r = rotation(psi)
        gain = self.drag_linear + 2 * self.drag_quadratic * ca.fabs(v_lin_body)
        offset = -self.drag_quadratic * ca.fabs(v_lin_body) * v_lin_body
        velocity_w, forces = x[2:4], x[N_POS:]
        v_body = r.T @ velocity_w
        drag_body = -(gain * v_body + offset)
        force_w = r @ (ca.DM(self.allocation) @ forces + drag_body) + disturbance_w
        # Faster thrusters than RK4 can integrate are treated as just integrable (h/2).
        tau = np.maximum(self.time_constant_s, h / 2)
        lag = (u - forces) / ca.DM(tau)
        return ca.vertcat(position_rates(velocity_w), force_w / self.mass_kg, lag)

    def discrete(self, dt: float, substeps: int = 2) -> ca.Function:
        """x+ = F(x, u, psi, v_lin_body, disturbance_w) over dt: RK4 on the linear ODE."""
        m = self.n_thrusters
        x, u = ca.SX.sym("x", N_POS + m), ca.SX.sym("u", m)
        psi, v_lin, dist = ca.SX.sym("psi"), ca.SX.sym("v_lin", 2), ca.SX.sym("dist", 2)
        h = dt / substeps
        xk = x
        for _ in range(substeps):
            k1 = self.continuous(xk, u, psi, v_lin, dist, h)
            k2 = self.continuous(xk + h / 2 * k1, u, psi, v_lin, dist, h)
            k3 = self.continuous(xk + h / 2 * k2, u, psi, v_lin, dist, h)
            k4 = self.continuous(xk + h * k3, u, psi, v_lin, dist, h)
            xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return ca.Function("step", [x, u, psi, v_lin, dist], [xk])
