"""The MPC's quadratic programme: condensed, move-blocked, solved by a CasADi QP plugin.

The decision variables are the commanded thruster forces, held over ``input_blocks`` (move
blocking: fine steps first, coarse later), plus three slacks softening the state constraints
(tool clearance, approach speed, horizontal speed) so that the QP stays feasible when a
disturbance has already pushed the vehicle past one of them. The predicted states are
eliminated (condensing): x_k = free_k + G_k U, where (A, B, c) of the linearised model
change every tick with the relative yaw, the drag linearisation point and the disturbance.

Condensing is written with CasADi MX matrix operations (a few hundred instructions per tick)
rather than scalar SX expressions (they expand to ~10^6 instructions) or NumPy (handing a
300 x 43 NumPy matrix to CasADi costs more than solving). The QP is a CasADi ``conic`` created
ONCE with a fixed dense sparsity; per tick only numbers change. DAQP (dual active set, dense)
and qpOASES are the fastest plugins in the installed CasADi wheel for this size; the others in
SOLVERS solve the same problem more slowly (bench/mpc.py --solvers).

Rows of the constraint matrix, all softened except the first two groups:
  moment  (one per block)  zero yaw moment from the thrusters (the autopilot holds yaw),
  rate    (m per block)    |u_j - u_{j-1}| <= rate limit x the time between the two moves,
  clearance (per stage)    d_k + s_0 >= d_min,
  brake   (per stage)      -v_x,k + gain d_k + s_1 >= gain boundary - floor, i.e. the
                           approach speed v_x <= floor + gain (d_k - boundary),
  speed   (8 per stage)    the octagon |v . e| <= max_speed (+ s_2) for 4 directions e.

States and vectors in the wall frame of sensors.geometry, as mpc.model: (d, y, v_x, v_y).
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np

from mpc.model import N_POS, ThrusterModel
from mpc.settings import MpcSettings

N_SLACK = 3
# The speed octagon's four directions e in (v_x, v_y) (each bounds |v . e| both ways).
SPEED_DIRECTIONS = np.array([[-1.0, 0.0], [0.0, 1.0], [-1.0, 1.0], [-1.0, -1.0]]) / np.sqrt(
    [[1.0], [1.0], [2.0], [2.0]]
)
OUTPUTS = [0, 2, 3]  # tracked: d, v_x, v_y
FEASIBILITY_TOL = 1e-6  # N or m/s: a solution violating a bound by more is a failure


@dataclass(frozen=True)
class QpProblem:
    """One tick's numbers. Vectors in the wall frame (see mpc.model) unless noted."""

    x0: np.ndarray  # (4 + m,) d, y, v_x, v_y, thruster forces
    u_prev: np.ndarray  # (m,) the previous command
    psi: float  # relative yaw (rad)
    v_lin_body: np.ndarray  # (2,) drag linearisation velocity, body x, y (m/s)
    disturbance: np.ndarray  # (2,) N
    d_ref: float
    velocity_ref: np.ndarray  # (2,) v_x, v_y (m/s)
    tracking: np.ndarray  # (3,) weights on the d, v_x, v_y errors
    u_ss: np.ndarray  # (m,) steady-state forces (N)
    u_lower: np.ndarray  # (m,) N
    u_upper: np.ndarray  # (m,) N
    d_min: float  # clearance: d >= d_min (m)
    brake_boundary: float  # approach speed <= brake_floor + gain (d - brake_boundary)
    brake_floor: float


@dataclass(frozen=True)
class QpSolution:
    success: bool
    status: str
    u: np.ndarray  # (N, m) commands per stage
    x: np.ndarray  # (N + 1, 4 + m) predicted states, x[0] = x0


# The per-tick numbers, packed in this order into the QP function's parameter vector.
def _parameter_layout(m: int, nx: int) -> dict[str, int]:
    return {
        "psi": 1, "v_lin_body": 2, "disturbance": 2, "x0": nx, "u_prev": m, "d_ref": 1,
        "velocity_ref": 2, "tracking": 3, "u_ss": m, "u_lower": m, "u_upper": m, "d_min": 1,
        "brake_bound": 1,
    }  # fmt: skip


class ThrusterQp:
    """The parametric QP as one CasADi function (condensing + conic), built once.

    ``solve`` packs the tick's numbers, calls it and unpacks the solution.
    """

    def __init__(self, model: ThrusterModel, settings: MpcSettings):
        self.model, self.settings = model, settings
        self.m, self.nx = model.n_thrusters, N_POS + model.n_thrusters
        self.blocks = np.array(settings.input_blocks)
        self.horizon = int(self.blocks.sum())
        self.block_of_stage = np.repeat(np.arange(len(self.blocks)), self.blocks)
        self.n_u = len(self.blocks) * self.m
        self.n_var = self.n_u + N_SLACK
        self.layout = _parameter_layout(self.m, self.nx)
        p = ca.MX.sym("p", sum(self.layout.values()))
        q = dict(
            zip(
                self.layout,
                ca.vertsplit(p, np.cumsum([0, *self.layout.values()]).tolist()),
                strict=True,
            )
        )
        free, gains = self._predict(q)  # stacked over the stages: (N nx,), (N nx, n_u)
        h, g = self._cost(q, free, gains)
        rows, lower, upper = self._constraints(q, free, gains)
        sparsity = {"h": h.sparsity(), "a": rows.sparsity()}
        options = _SOLVER_OPTIONS.get(settings.solver, {"error_on_fail": False})
        self.conic = ca.conic("mpc_qp", settings.solver, sparsity, options)
        n_blocks = len(self.blocks)
        lbx = ca.vertcat(ca.repmat(q["u_lower"], n_blocks, 1), ca.DM.zeros(N_SLACK))
        ubx = ca.vertcat(ca.repmat(q["u_upper"], n_blocks, 1), ca.DM.inf(N_SLACK))
        # Three calls per tick, DM in and out (converting the big matrices to NumPy would cost
        # more than solving): the matrices, the conic (called directly, so that its status is
        # available), and the predicted states with the worst bound violation.
        self.matrices = ca.Function(
            "mpc_matrices", [p], [h, g, rows, lower, upper, lbx, ubx, free, gains]
        )
        w_sym = ca.MX.sym("w", self.n_var)
        a_s, lo_s, up_s, lbx_s, ubx_s, free_s, gains_s = (
            ca.MX.sym(f"in{i}", x.sparsity()) for i, x in enumerate(self.matrices.mx_out()[2:])
        )
        g_w = a_s @ w_sym
        violation = ca.mmax(ca.vertcat(lo_s - g_w, g_w - up_s, lbx_s - w_sym, w_sym - ubx_s))
        self.predicted = ca.Function(
            "mpc_predicted", [w_sym, a_s, lo_s, up_s, lbx_s, ubx_s, free_s, gains_s],
            [free_s + gains_s @ w_sym[: self.n_u], violation],
        )  # fmt: skip

    def solve(self, q: QpProblem) -> QpSolution:
        brake = self.settings.approach_gain_per_s * q.brake_boundary - q.brake_floor
        values = {**{k: getattr(q, k) for k in self.layout if hasattr(q, k)}, "brake_bound": brake}
        p = np.concatenate([np.atleast_1d(values[k]) for k in self.layout])
        h, g, rows, lower, upper, lbx, ubx, free, gains = self.matrices(p)
        sol = self.conic(h=h, g=g, a=rows, lba=lower, uba=upper, lbx=lbx, ubx=ubx)
        reported, status = self._solver_report()
        states, violation = self.predicted(sol["x"], rows, lower, upper, lbx, ubx, free, gains)
        w = np.asarray(sol["x"]).ravel()
        # Trust no plugin's word alone: the answer must also satisfy the hard bounds.
        success = reported and float(violation) < FEASIBILITY_TOL
        status = status or ("solved" if success else "failed")
        u = w[: self.n_u].reshape(-1, self.m)[self.block_of_stage]
        x = np.vstack([q.x0, np.asarray(states).reshape(self.horizon, self.nx)])
        return QpSolution(success, status, u, x)

    def _solver_report(self) -> tuple[bool, str]:
        """The plugin's own verdict on the last solve: success and its status text."""
        stats = self.conic.stats()
        return bool(stats.get("success", False)), str(stats.get("return_status", ""))

    def _predict(self, q):
        """x_k = free_k + gain_k U for k = 1..N (the condensed prediction, CasADi MX)."""
        a, b, c = _linearised_step(self.model, self.settings.stage_dt_s)(
            q["psi"], q["v_lin_body"], q["disturbance"]
        )
        m, n_u = self.m, self.n_u
        placements = [ca.DM(np.eye(m, n_u, k=j * m)) for j in range(len(self.blocks))]
        free, gains = [], []
        x, gk = q["x0"], ca.MX(self.nx, n_u)
        for j in self.block_of_stage:
            x = a @ x + c
            gk = a @ gk + b @ placements[j]
            free.append(x)
            gains.append(gk)
        return ca.vertcat(*free), ca.vertcat(*gains)

    def _select(self, per_stage: np.ndarray) -> ca.DM:
        """A constant matrix applying per_stage (rows x nx) to every stage of a stack."""
        return ca.DM(ca.sparsify(ca.DM(np.kron(np.eye(self.horizon), per_stage))))

    def _cost(self, q, free, gains):
        s, m, nb, horizon = self.settings, self.m, len(self.blocks), self.horizon
        outputs = np.eye(self.nx)[OUTPUTS]
        scale = np.ones(horizon)
        scale[-1] = s.weight_terminal
        weight = ca.sqrt(ca.kron(ca.DM(scale), q["tracking"]))  # (3N,)
        select = self._select(outputs)
        reference = ca.repmat(ca.vertcat(q["d_ref"], q["velocity_ref"]), horizon, 1)
        out_gain = ca.diag(weight) @ (select @ gains)
        residual = weight * (select @ free - reference)
        # Effort about the steady-state forces per stage (a long block weighs more), and the
        # change between consecutive moves, the first from the previous command.
        effort = 2 * s.weight_force * np.repeat(self.blocks, m)
        difference = np.kron(np.eye(nb) - np.eye(nb, k=-1), np.eye(m))
        constant = np.diag(effort) + 2 * s.weight_force_rate * difference.T @ difference
        h_u = 2 * out_gain.T @ out_gain + ca.DM(constant)
        g_u = 2 * out_gain.T @ residual - effort * ca.repmat(q["u_ss"], nb, 1)
        g_u -= 2 * s.weight_force_rate * ca.vertcat(q["u_prev"], ca.DM.zeros(self.n_u - m))
        h = ca.diagcat(h_u, 2 * s.weight_slack * ca.DM.eye(N_SLACK))
        g = ca.vertcat(g_u, ca.DM.ones(N_SLACK) * s.weight_slack)
        return ca.densify(h), g

    def _constraints(self, q, free, gains):
        s, m, nb, horizon, inf = self.settings, self.m, len(self.blocks), self.horizon, np.inf
        moment = np.kron(np.eye(nb), self.model.moment_arm[None, :])
        rate = np.kron(np.eye(nb) - np.eye(nb, k=-1), np.eye(m))
        # Rate limits: the first move is one control tick after the previous command, the
        # later ones one stage after the move before.
        limit = np.tile(self.model.max_rate_n_per_s * s.stage_dt_s, nb)
        limit[:m] = self.model.max_rate_n_per_s * s.tick_s
        offset = ca.vertcat(q["u_prev"], ca.DM.zeros(self.n_u - m))
        fixed = np.pad(np.vstack([moment, rate]), ((0, 0), (0, N_SLACK)))
        # Per stage, of x: d; -v_x + gain d; the speed octagon twice (lower, upper side).
        per_stage = np.zeros((10, self.nx))
        per_stage[0, 0] = 1.0
        per_stage[1, [0, 2]] = s.approach_gain_per_s, -1.0
        per_stage[2:6, 2:4] = per_stage[6:10, 2:4] = SPEED_DIRECTIONS
        slack = np.zeros((10, N_SLACK))
        slack[0, 0], slack[1, 1], slack[2:6, 2], slack[6:10, 2] = 1.0, 1.0, 1.0, -1.0
        select = self._select(per_stage)
        rows = ca.vertcat(
            ca.DM(fixed), ca.horzcat(select @ gains, ca.DM(np.tile(slack, (horizon, 1))))
        )
        v_max = s.max_speed_mps
        low = np.tile(np.r_[0.0, 0.0, np.full(4, -v_max), np.full(4, -inf)], horizon)
        high = np.tile(np.r_[inf, inf, np.full(4, inf), np.full(4, v_max)], horizon)
        is_d = np.tile(np.eye(10)[0], horizon)
        is_brake = np.tile(np.eye(10)[1], horizon)
        low_param = ca.DM(is_d) * q["d_min"] + ca.DM(is_brake) * q["brake_bound"]
        state_part = select @ free
        lower = ca.vertcat(ca.DM.zeros(nb), offset - limit, low + low_param - state_part)
        upper = ca.vertcat(ca.DM.zeros(nb), offset + limit, high - state_part)
        return ca.densify(rows), lower, upper


def _linearised_step(model: ThrusterModel, dt: float) -> ca.Function:
    """(psi, v_lin_body, disturbance) -> (A, B, c) with x+ = A x + B u + c over dt."""
    step = model.discrete(dt)
    m = model.n_thrusters
    x, u = ca.SX.sym("x", N_POS + m), ca.SX.sym("u", m)
    psi, v_lin, dist = ca.SX.sym("psi"), ca.SX.sym("v_lin", 2), ca.SX.sym("dist", 2)
    xn = step(x, u, psi, v_lin, dist)
    a, b = ca.jacobian(xn, x), ca.jacobian(xn, u)
    c = ca.substitute(xn, ca.vertcat(x, u), ca.DM.zeros(N_POS + 2 * m))
    return ca.Function("linearised", [psi, v_lin, dist], [a, b, c])


_SOLVER_OPTIONS = {
    "osqp": {
        "error_on_fail": False,
        "osqp": {"verbose": False, "eps_abs": 1e-6, "eps_rel": 1e-6, "max_iter": 10000},
    },
    "qpoases": {"printLevel": "none", "error_on_fail": False},
    "highs": {"error_on_fail": False, "highs": {"output_flag": False}},
    "qrqp": {"print_iter": False, "print_header": False, "error_on_fail": False},
}
