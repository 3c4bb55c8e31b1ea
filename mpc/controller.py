"""ThrusterMpc: state and reference in, four thruster forces out, once per control tick.

Frames: the wall frame and relative yaw of sensors.geometry, as mpc.model uses them (d =
distance from the body origin to the wall along its normal, y = position along the wall,
(v_x, v_y) the velocity in the wall frame, v_x towards the wall; relative yaw psi = the
estimator's wall_yaw_rad).

Per tick: update the disturbance observer (offset-free tracking), clip the reference to what
is feasible, solve the QP (mpc.qp), and fall back to a saturated PD allocation (mpc.fallback)
if the solver fails or is late. The controller keeps only plain numbers between ticks (the
disturbance estimate, the previous command, the failed thrusters): no clock, no I/O.

The one exception to "no clock": the solve is timed with time.perf_counter, reported as
``solve_time_s`` and compared with ``deadline_s``. A late solution is discarded for the PD
command, because the shell sends whatever step() returns and a stale plan is worse than a
fresh simple one. Set a generous deadline to make runs reproducible bit for bit.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from mpc.fallback import allocate, allocation_inverse, pd_forces
from mpc.model import ThrusterModel, position_rates, rotation
from mpc.qp import QpProblem, QpSolution, ThrusterQp
from mpc.settings import MpcSettings
from sensors.config import Config
from sensors.geometry import Frame


class MpcMode(StrEnum):
    """What the MPC tracks (MpcReference)."""

    HOLD = "hold"  # a distance from the wall and a speed along it
    VELOCITY = "velocity"  # a velocity, in MpcReference.frame


@dataclass(frozen=True)
class MpcState:
    """The measured horizontal state (wall frame, SI) and the thrusters' current forces."""

    distance_m: float  # d, body origin to the wall along its normal
    along_m: float  # y, along the wall (right when facing it)
    vx_mps: float  # v_x, velocity along the wall normal (positive towards the wall)
    vy_mps: float  # v_y = dy/dt, velocity along the wall
    relative_yaw_rad: float  # psi as wall_yaw_rad: the normal's bearing, + right (0 = square)
    thruster_forces_n: tuple[float, ...]  # actual (or modelled) force of each, config order

    @property
    def distance_rate_mps(self) -> float:
        """dd/dt (m/s, negative when approaching): mpc.model.position_rates."""
        return float(position_rates(np.array([self.vx_mps, self.vy_mps]))[0])

    def finite(self) -> bool:
        values = (self.distance_m, self.along_m, self.vx_mps, self.vy_mps)
        return all(
            math.isfinite(v) for v in (*values, self.relative_yaw_rad, *self.thruster_forces_n)
        )


@dataclass(frozen=True)
class MpcReference:
    """What the flight mode asks for.

    mode HOLD: keep ``distance_m`` from the wall and move along it at ``along_speed_mps``.
    mode VELOCITY: follow ``velocity_mps`` (stick command) given in ``frame`` WALL (v_x
    towards the wall, v_y) or BODY (FRD x, y). ``contact`` selects the contact sub-mode: the
    tool may touch the wall at a bounded approach speed instead of keeping the clearance.
    A mode or frame given as its text is taken as the enum member.
    """

    mode: MpcMode = MpcMode.HOLD
    distance_m: float = 1.0
    along_speed_mps: float = 0.0
    velocity_mps: tuple[float, float] = (0.0, 0.0)
    frame: Frame = Frame.WALL
    contact: bool = False

    def __post_init__(self):
        for name, kind in (("mode", MpcMode), ("frame", Frame)):
            value = getattr(self, name)
            if value not in tuple(kind):
                expected = tuple(k.value for k in kind)
                raise ValueError(f"MpcReference.{name}: expected one of {expected}, got {value!r}")
            object.__setattr__(self, name, kind(value))
        numbers = (self.distance_m, self.along_speed_mps, *self.velocity_mps)
        if len(self.velocity_mps) != 2 or not all(math.isfinite(v) for v in numbers):
            raise ValueError(f"MpcReference: expected finite numbers, got {self!r}")


class MpcStatus(StrEnum):
    """How a tick's command was made: the QP's plan, or the PD fallback and why (its text is
    the log's mpc_status, with MpcCommand.status_detail)."""

    SOLVED = "solved"
    INVALID_STATE = "fallback: invalid state, thrusters off"
    SOLVER_RAISED = "fallback: solver raised"
    SOLVER_FAILED = "fallback: solver failed"
    DEADLINE_MISSED = "fallback: deadline missed"


@dataclass(frozen=True)
class MpcCommand:
    """One tick's output. Forces in N per thruster (config order, + along its axis).

    predicted_states: (N + 1, 4) d, y, v_x, v_y at 0, dt, 2 dt, ... (wall frame);
    predicted_forces: (N, m) the planned commands (empty when the fallback acted).
    """

    forces_n: tuple[float, ...]
    status: MpcStatus
    status_detail: str  # the solver's error or status, or how late it was; "" without one
    solve_time_s: float
    fallback_used: bool
    deadline_missed: bool  # solved, but later than deadline_s: the fallback acted instead
    failed_thrusters: tuple[int, ...]
    reference_clipped: bool
    disturbance_n: tuple[float, float]  # estimated input disturbance, wall frame
    predicted_dt_s: float
    predicted_states: np.ndarray = field(compare=False, repr=False)
    predicted_forces: np.ndarray = field(compare=False, repr=False)

    @property
    def status_text(self) -> str:
        """The status with its detail, as logged: e.g. "fallback: deadline missed (2.10 ms)"."""
        return f"{self.status} ({self.status_detail})" if self.status_detail else str(self.status)


class DisturbanceObserver:
    """Input-disturbance force (N, wall frame) from the velocity prediction error.

    Predicts the next tick's velocity with the full nonlinear model and the measured thruster
    forces; a fraction ``gain`` of the surprise, read as a force, is added to the estimate
    each tick (a Luenberger observer with time constant about tick / gain).
    """

    def __init__(self, model: ThrusterModel, tick_s: float, gain: float):
        self.model, self.tick_s, self.gain = model, tick_s, gain
        self.limit = float(np.sum(model.max_forward_n))  # no wind beats all thrusters
        self.estimate = np.zeros(2)
        self._last: tuple[np.ndarray, np.ndarray, float] | None = None

    def update(self, velocity_w: np.ndarray, forces: np.ndarray, psi: float) -> np.ndarray:
        if self._last is not None:
            last_velocity, last_forces, last_psi = self._last
            mean_forces = 0.5 * (last_forces + forces)
            accel = self.model.acceleration(last_velocity, mean_forces, last_psi, self.estimate)
            surprise = velocity_w - (last_velocity + self.tick_s * accel)
            self.estimate += self.gain * self.model.mass_kg * surprise / self.tick_s
            norm = float(np.hypot(*self.estimate))
            if norm > self.limit:
                self.estimate *= self.limit / norm
        self._last = (velocity_w, forces, psi)
        return self.estimate.copy()


class ThrusterMpc:
    """The horizontal controller. ``qp`` may be replaced by anything with the same ``solve``
    (the do-mpc baseline in bench/, a failing stub in tests)."""

    def __init__(self, model: ThrusterModel, settings: MpcSettings, qp=None):
        self.model, self.settings = model, settings
        self.qp = qp if qp is not None else ThrusterQp(model, settings)
        self.observer = DisturbanceObserver(model, settings.tick_s, settings.observer_gain)
        self.failed = np.zeros(model.n_thrusters, dtype=bool)
        self.inverse = allocation_inverse(model, self.failed)
        self.previous = np.zeros(model.n_thrusters)
        self.fallback_count = 0

    @classmethod
    def from_config(cls, config: Config, settings: MpcSettings) -> ThrusterMpc:
        """From the vehicle section of a configuration and the [mpc] settings."""
        return cls(ThrusterModel.from_vehicle(config.vehicle), settings)

    def set_thruster_failed(self, index: int, failed: bool = True) -> None:
        """Bound thruster ``index`` (config order) to zero force; the others take over."""
        if not 0 <= index < self.model.n_thrusters:
            raise ValueError(
                f"thruster index: expected 0..{self.model.n_thrusters - 1}, got {index}"
            )
        self.failed[index] = failed
        self.inverse = allocation_inverse(self.model, self.failed)

    def step(self, state: MpcState, reference: MpcReference) -> MpcCommand:
        m = self.model.n_thrusters
        if len(state.thruster_forces_n) != m:
            raise ValueError(
                f"MpcState.thruster_forces_n: expected {m} values, got {state.thruster_forces_n!r}"
            )
        if not state.finite():
            status = (MpcStatus.INVALID_STATE, "")
            return self._command(np.zeros(m), status, 0.0, None, False, np.zeros(2))
        psi = state.relative_yaw_rad
        velocity = np.array([state.vx_mps, state.vy_mps])
        forces = np.array(state.thruster_forces_n, dtype=float)
        disturbance = self.observer.update(velocity, forces, psi)
        problem, clipped = self._problem(state, reference, velocity, forces, disturbance)

        start = time.perf_counter()
        try:
            solution: QpSolution | None = self.qp.solve(problem)
        except RuntimeError as e:  # a CasADi plugin may raise instead of reporting
            solution, error = None, str(e).splitlines()[0]
        solve_time = time.perf_counter() - start

        if solution is not None and solution.success and solve_time <= self.settings.deadline_s:
            status = (MpcStatus.SOLVED, "")
            return self._command(solution.u[0], status, solve_time, solution, clipped, disturbance)
        if solution is None:
            status = (MpcStatus.SOLVER_RAISED, error)
        elif not solution.success:
            status = (MpcStatus.SOLVER_FAILED, solution.status)
        else:
            status = (MpcStatus.DEADLINE_MISSED, f"{solve_time * 1e3:.2f} ms")
        hold = reference.mode == MpcMode.HOLD
        pd = pd_forces(
            self.model,
            distance_error=problem.d_ref - state.distance_m if hold else None,
            velocity=velocity,
            velocity_ref=problem.velocity_ref,
            psi=psi,
            disturbance_w=disturbance,
            kp=self.settings.fallback_kp_per_s2,
            kd=self.settings.fallback_kd_per_s,
            previous=np.where(self.failed, 0.0, self.previous),
            max_step_n=self.model.max_rate_n_per_s * self.settings.tick_s,
            inverse=self.inverse,
        )
        late = solution is not None and solution.success
        return self._command(
            pd, status, solve_time, None, clipped, disturbance, deadline_missed=late
        )

    def _problem(self, state, reference, velocity, forces, disturbance) -> tuple[QpProblem, bool]:
        s, model, psi = self.settings, self.model, state.relative_yaw_rad
        reach = model.tool_reach(psi)
        boundary = reach if reference.contact else reach + s.clearance_m
        if reference.mode == MpcMode.HOLD:
            d_ref = max(reference.distance_m, boundary)
            wanted = np.array([0.0, reference.along_speed_mps])
            tracking = np.array([s.weight_distance, s.weight_velocity, s.weight_velocity])
        else:
            d_ref = boundary  # unused: the distance weight is zero
            wanted = np.array(reference.velocity_mps, dtype=float)
            if reference.frame == Frame.BODY:
                wanted = rotation(psi) @ wanted
            tracking = np.array([0.0, s.weight_velocity, s.weight_velocity])
        speed = float(np.hypot(*wanted))
        velocity_ref = wanted * min(1.0, s.max_speed_mps / speed) if speed > 0 else wanted
        clipped = (
            reference.mode == MpcMode.HOLD and d_ref != reference.distance_m
        ) or speed > s.max_speed_mps
        r = rotation(psi)
        hold_force_w = -(r @ model.drag_body(r.T @ velocity_ref)) - disturbance
        u_ss = np.clip(
            allocate(self.inverse, hold_force_w, psi),
            -model.max_reverse_n,
            model.max_forward_n,
        )
        problem = QpProblem(
            x0=np.concatenate([[state.distance_m, state.along_m], velocity, forces]),
            u_prev=np.where(self.failed, 0.0, self.previous),
            psi=psi,
            v_lin_body=r.T @ velocity,
            disturbance=disturbance,
            d_ref=d_ref,
            velocity_ref=velocity_ref,
            tracking=tracking,
            u_ss=u_ss,
            u_lower=np.where(self.failed, 0.0, -model.max_reverse_n),
            u_upper=np.where(self.failed, 0.0, model.max_forward_n),
            d_min=boundary,
            brake_boundary=boundary,
            brake_floor=s.contact_speed_mps if reference.contact else 0.0,
        )
        return problem, clipped

    def _command(
        self, forces, status, solve_time, solution, clipped, disturbance, deadline_missed=False
    ) -> MpcCommand:
        """The command of forces; status: (MpcStatus, its detail)."""
        forces = np.where(self.failed, 0.0, forces)
        fallback = solution is None
        self.fallback_count += fallback
        self.previous = forces
        if fallback:
            states, planned = np.empty((0, 4)), np.empty((0, self.model.n_thrusters))
        else:
            states, planned = solution.x[:, :4].copy(), solution.u.copy()
        return MpcCommand(
            forces_n=tuple(float(f) for f in forces),
            status=status[0],
            status_detail=status[1],
            solve_time_s=solve_time,
            fallback_used=fallback,
            deadline_missed=deadline_missed,
            failed_thrusters=tuple(int(i) for i in np.flatnonzero(self.failed)),
            reference_clipped=clipped,
            disturbance_n=(float(disturbance[0]), float(disturbance[1])),
            predicted_dt_s=self.settings.stage_dt_s,
            predicted_states=states,
            predicted_forces=planned,
        )
