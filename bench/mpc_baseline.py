"""The baseline a typical user would write: the same MPC problem in do-mpc, solved by IPOPT.

Same model (mpc.model's linearised discrete step, called symbolically), same cost, same
constraints and move blocking as mpc.qp, so that the two closed loops should agree; do-mpc's
settings are its defaults apart from silencing IPOPT. Differences a do-mpc user meets and how
they are bridged, so that both solve one problem:
- do-mpc constrains (x_k, u_k) for k = 0..N-1; the state constraints are written on
  F(x_k, u_k) = x_{k+1}, as mpc.qp puts them on x_1..x_N.
- rate limits need the previous command: the model carries it as extra states, and the
  per-stage limit (zero inside a move block) is a time-varying parameter.
- the state constraints are do-mpc soft constraints (its own slacks, linear penalty
  weight_slack), inactive on the benchmark's run.

``DoMpcQp.solve`` has the signature of mpc.qp.ThrusterQp.solve, so ThrusterMpc (observer,
reference clipping, fallback) runs unchanged around either.
"""

from __future__ import annotations

import warnings

import casadi as ca
import numpy as np

from mpc.model import N_POS, ThrusterModel
from mpc.qp import SPEED_DIRECTIONS, QpProblem, QpSolution
from mpc.settings import MpcSettings


class DoMpcQp:
    def __init__(self, model: ThrusterModel, settings: MpcSettings):
        with warnings.catch_warnings():  # do-mpc's notes on optional features it lacks
            warnings.simplefilter("ignore")
            import do_mpc  # imported here: optional dependency (the [bench] extra)

        self.model, self.settings = model, settings
        m, nx, s = model.n_thrusters, N_POS + model.n_thrusters, settings
        self.m, self.nx, self.horizon = m, nx, settings.horizon_stages
        step = model.discrete(s.stage_dt_s)

        dm = do_mpc.model.Model("discrete", "SX")
        x = dm.set_variable("_x", "x", shape=(nx, 1))
        u_last = dm.set_variable("_x", "u_last", shape=(m, 1))
        u = dm.set_variable("_u", "u", shape=(m, 1))
        tvp = {
            name: dm.set_variable("_tvp", name, shape=(size, 1))
            for name, size in [
                ("psi", 1), ("v_lin", 2), ("dist", 2), ("d_ref", 1), ("velocity_ref", 2),
                ("tracking", 3), ("u_ss", m), ("d_min", 1), ("brake_bound", 1),
                ("rate_limit", m),
            ]
        }  # fmt: skip
        dm.set_rhs("x", step(x, u, tvp["psi"], tvp["v_lin"], tvp["dist"]))
        dm.set_rhs("u_last", u)
        dm.setup()
        # After setup the model's variables are new symbols: build every expression on them.
        x, u_last, u = dm.x["x"], dm.x["u_last"], dm.u["u"]
        tvp = {name: dm.tvp[name] for name in tvp}
        x_next = step(x, u, tvp["psi"], tvp["v_lin"], tvp["dist"])

        def tracking(state):
            error = ca.vertcat(state[0] - tvp["d_ref"], state[2:4] - tvp["velocity_ref"])
            return ca.dot(tvp["tracking"], error**2)

        mpc = do_mpc.controller.MPC(dm)
        mpc.settings.n_horizon = self.horizon
        mpc.settings.t_step = s.stage_dt_s
        mpc.settings.supress_ipopt_output()
        effort = s.weight_force * ca.sumsqr(u - tvp["u_ss"])
        lterm = tracking(x) + effort + s.weight_force_rate * ca.sumsqr(u - u_last)
        mpc.set_objective(lterm=lterm, mterm=s.weight_terminal * tracking(x))
        mpc.set_rterm(u=0.0)  # the change penalty is in lterm, against the u_last states
        mpc.bounds["lower", "_u", "u"] = -model.max_reverse_n
        mpc.bounds["upper", "_u", "u"] = model.max_forward_n
        moment = ca.DM(model.moment_arm).T @ u
        mpc.set_nl_cons("moment_pos", moment, ub=0.0)
        mpc.set_nl_cons("moment_neg", -moment, ub=0.0)
        mpc.set_nl_cons("rate_pos", u - u_last - tvp["rate_limit"], ub=0.0)
        mpc.set_nl_cons("rate_neg", u_last - u - tvp["rate_limit"], ub=0.0)
        d_next, velocity_next = x_next[0], x_next[2:4]
        soft = {"soft_constraint": True, "penalty_term_cons": s.weight_slack}
        mpc.set_nl_cons("clearance", tvp["d_min"] - d_next, ub=0.0, **soft)
        brake = tvp["brake_bound"] + velocity_next[0] - s.approach_gain_per_s * d_next
        mpc.set_nl_cons("brake", brake, ub=0.0, **soft)
        speed = ca.DM(SPEED_DIRECTIONS) @ velocity_next
        mpc.set_nl_cons("speed_pos", speed, ub=s.max_speed_mps, **soft)
        mpc.set_nl_cons("speed_neg", -speed, ub=s.max_speed_mps, **soft)

        self._template = mpc.get_tvp_template()
        mpc.set_tvp_fun(lambda t_now: self._template)
        with warnings.catch_warnings():  # do-mpc's own use of NumPy on CasADi values
            warnings.simplefilter("ignore", FutureWarning)
            mpc.setup()
        self.mpc = mpc
        self._started = False
        limits = [self.settings.tick_s] + [
            s.stage_dt_s if b != prev else 0.0
            for prev, b in zip(_block_ids(s)[:-1], _block_ids(s)[1:], strict=True)
        ]
        self._rate_limits = [model.max_rate_n_per_s * t for t in limits]

    def solve(self, q: QpProblem) -> QpSolution:
        brake = self.settings.approach_gain_per_s * q.brake_boundary - q.brake_floor
        values = {
            "psi": q.psi, "v_lin": q.v_lin_body, "dist": q.disturbance, "d_ref": q.d_ref,
            "velocity_ref": q.velocity_ref, "tracking": q.tracking, "u_ss": q.u_ss,
            "d_min": q.d_min, "brake_bound": brake,
        }  # fmt: skip
        for k in range(self.horizon + 1):
            for name, value in values.items():
                self._template["_tvp", k, name] = value
            self._template["_tvp", k, "rate_limit"] = self._rate_limits[min(k, self.horizon - 1)]
        x0 = np.concatenate([q.x0, q.u_prev])
        if not self._started:
            self.mpc.x0 = x0
            self.mpc.u0 = q.u_prev
            self.mpc.set_initial_guess()
            self._started = True
        self.mpc.make_step(x0)
        opt = self.mpc.opt_x_num
        u = np.array([np.asarray(opt["_u", k, 0]).ravel() for k in range(self.horizon)])
        x = np.array(
            [np.asarray(opt["_x", k, 0, -1]).ravel()[: self.nx] for k in range(self.horizon + 1)]
        )
        success = bool(self.mpc.solver_stats["success"])
        return QpSolution(success, str(self.mpc.solver_stats["return_status"]), u, x)


def _block_ids(settings: MpcSettings) -> list[int]:
    """The move block each stage belongs to."""
    return [j for j, length in enumerate(settings.input_blocks) for _ in range(length)]
