"""Identify an autopilot's closed-loop response from setpoints and the attitude that followed.

Pure functions (numpy only): data in, figures out. A response is modelled as a dead time
``delay_s`` then a linear system driven by the setpoint, which is piecewise constant between
its sends (a zero-order hold). Two models:

- ``second_order``: gain K, natural frequency wn (rad/s), damping zeta: K wn^2 / (s^2 + 2 zeta
  wn s + wn^2) e^(-delay s). An attitude loop (angle in, angle out).
- ``integrating``: gain K, lag T (s): K / (s (T s + 1)) e^(-delay s). Thrust in, climb rate
  out: the thrust (above hover) gives an acceleration after the motors' lag.

The output is the sum of each setpoint change's step response, so any setpoint series is
fitted, not only clean steps. The gain and an offset (a trim, an initial rate) are linear and
solved by least squares for every candidate; the nonlinear parameters by Nelder-Mead.
Units: SI (rad, s); the caller chooses the signal's unit (the gain is output per input).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass

import numpy as np

MIN_CHANGE = 1e-9  # setpoint changes smaller than this are not steps


@dataclass(frozen=True)
class ResponseFit:
    """A fitted response. second_order: wn_rad_s, zeta; integrating: lag_s (wn, zeta NaN)."""

    model: str
    delay_s: float
    gain: float
    wn_rad_s: float = math.nan
    zeta: float = math.nan
    lag_s: float = math.nan
    offset: float = 0.0
    rms_residual: float = math.nan
    samples: int = 0

    def figures(self) -> dict:
        """The fit and, for an attitude loop, what a step of it looks like (from the model)."""
        out = {k: v for k, v in asdict(self).items() if not _is_nan(v)}
        if self.model == "second_order":
            out |= step_figures(self.delay_s, self.wn_rad_s, self.zeta)
        return out


def _is_nan(v) -> bool:
    return isinstance(v, float) and math.isnan(v)


def second_order_step(tau: np.ndarray, wn: float, zeta: float) -> np.ndarray:
    """Unit step response of wn^2 / (s^2 + 2 zeta wn s + wn^2) at times tau (0 before 0)."""
    t = np.maximum(tau, 0.0)
    if zeta < 1.0 - 1e-6:
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        y = 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    elif zeta <= 1.0 + 1e-6:
        y = 1.0 - np.exp(-wn * t) * (1.0 + wn * t)
    else:
        root = math.sqrt(zeta * zeta - 1.0)
        p1, p2 = wn * (zeta - root), wn * (zeta + root)  # the two real poles, p1 the slower
        y = 1.0 - (p2 * np.exp(-p1 * t) - p1 * np.exp(-p2 * t)) / (p2 - p1)
    return np.where(tau > 0, y, 0.0)


def integrating_step(tau: np.ndarray, lag_s: float) -> np.ndarray:
    """Unit step response of 1 / (s (T s + 1)): a ramp after the lag T (0 before 0)."""
    t = np.maximum(tau, 0.0)
    return np.where(tau > 0, t - lag_s * (1.0 - np.exp(-t / lag_s)), 0.0)


def _steps(t_sp: np.ndarray, u_sp: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The setpoint series as (times, sizes) of its changes, relative to its first value."""
    du = np.diff(u_sp)
    keep = np.abs(du) > MIN_CHANGE
    return t_sp[1:][keep], du[keep]


def _response(unit: Callable, t_out, t_steps, sizes, delay_s: float) -> np.ndarray:
    """Sum of the changes' responses at t_out: sum_k size_k unit(t - t_k - delay)."""
    if len(sizes) == 0:
        return np.zeros_like(t_out)
    tau = t_out[:, None] - t_steps[None, :] - delay_s
    return unit(tau) @ sizes


def simulate(fit: ResponseFit, t_sp, u_sp, t_out, y0: float | None = None) -> np.ndarray:
    """The fitted model's output at t_out for the setpoint series (t_sp, u_sp): the response
    to its changes after the first value, from y0 (default: the fit's offset + gain * u_sp[0],
    i.e. settled on the first setpoint)."""
    t_sp, u_sp, t_out = (np.asarray(a, float) for a in (t_sp, u_sp, t_out))
    t_steps, sizes = _steps(t_sp, u_sp)
    unit = _unit(fit)
    start = fit.offset + fit.gain * u_sp[0] if y0 is None else y0
    if fit.model == "integrating":  # the offset is a rate: the output is the climb itself
        start = fit.offset if y0 is None else y0
    return start + fit.gain * _response(unit, t_out, t_steps, sizes, fit.delay_s)


def _unit(fit: ResponseFit) -> Callable:
    if fit.model == "second_order":
        return lambda tau: second_order_step(tau, fit.wn_rad_s, fit.zeta)
    return lambda tau: integrating_step(tau, fit.lag_s)


def fit_second_order(t_sp, u_sp, t_out, y_out, *, delay_guess_s: float = 0.03) -> ResponseFit:
    """Fit delay, wn, zeta (Nelder-Mead) and gain, offset (least squares) to y_out(t_out)
    following the setpoints u_sp(t_sp), which must start settled (the output at rest on the
    first setpoint). Times in s on one clock."""
    t_sp, u_sp, t_out, y_out = (np.asarray(a, float) for a in (t_sp, u_sp, t_out, y_out))
    t_steps, sizes = _steps(t_sp, u_sp)
    base = np.full_like(t_out, u_sp[0])

    def design(p) -> np.ndarray:
        delay, wn, zeta = p
        shape = _response(
            lambda tau: second_order_step(tau, wn, zeta), t_out, t_steps, sizes, delay
        )
        return np.column_stack([base + shape, np.ones_like(t_out)])

    def valid(p) -> bool:
        delay, wn, zeta = p
        return 0.0 <= delay <= 0.5 and 0.5 <= wn <= 200.0 and 0.05 <= zeta <= 5.0

    starts = [(delay_guess_s, wn, zeta) for wn in (5.0, 15.0, 40.0) for zeta in (0.5, 1.0)]
    p, (gain, offset), rms = _best_fit(design, y_out, starts, valid, scale=(0.01, 2.0, 0.1))
    return ResponseFit(
        "second_order", p[0], gain, wn_rad_s=p[1], zeta=p[2], offset=offset,
        rms_residual=rms, samples=len(t_out),
    )  # fmt: skip


def fit_integrating(t_sp, u_sp, t_out, y_out, *, delay_guess_s: float = 0.03) -> ResponseFit:
    """Fit delay, lag (Nelder-Mead) and gain, initial output (least squares) to y_out(t_out)
    (a rate: the climb) following the input u_sp(t_sp) (thrust), the input's first value being
    the one that held the output steady (hover). Times in s on one clock."""
    t_sp, u_sp, t_out, y_out = (np.asarray(a, float) for a in (t_sp, u_sp, t_out, y_out))
    t_steps, sizes = _steps(t_sp, u_sp)

    def design(p) -> np.ndarray:
        delay, lag = p
        shape = _response(lambda tau: integrating_step(tau, lag), t_out, t_steps, sizes, delay)
        return np.column_stack([shape, np.ones_like(t_out)])

    def valid(p) -> bool:
        return 0.0 <= p[0] <= 0.5 and 0.002 <= p[1] <= 2.0

    starts = [(delay_guess_s, lag) for lag in (0.02, 0.1, 0.3)]
    p, (gain, offset), rms = _best_fit(design, y_out, starts, valid, scale=(0.01, 0.05))
    return ResponseFit(
        "integrating", p[0], gain, lag_s=p[1], offset=offset, rms_residual=rms,
        samples=len(t_out),
    )  # fmt: skip


def _best_fit(design, y, starts, valid, scale):
    """Nelder-Mead over the nonlinear parameters from each start, the linear ones solved
    inside: (parameters, linear coefficients, RMS residual) of the best."""

    def cost(p) -> float:
        if not valid(p):
            return math.inf
        a = design(p)
        coef, *_ = np.linalg.lstsq(a, y, rcond=None)
        return float(np.mean((a @ coef - y) ** 2))

    best = min((nelder_mead(cost, s, scale) for s in starts), key=lambda r: r[1])
    p = best[0]
    a = design(p)
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    return p, tuple(float(c) for c in coef), math.sqrt(best[1])


def nelder_mead(
    f: Callable[[np.ndarray], float],
    x0: Sequence[float],
    scale: Sequence[float],
    *,
    iterations: int = 400,
    tolerance: float = 1e-12,
) -> tuple[np.ndarray, float]:
    """Minimise f from x0 (initial simplex: x0 plus scale along each axis): (x, f(x))."""
    n = len(x0)
    simplex = [np.asarray(x0, float)]
    simplex += [simplex[0] + np.eye(n)[i] * scale[i] for i in range(n)]
    values = [f(x) for x in simplex]
    for _ in range(iterations):
        order = np.argsort(values)
        simplex, values = [simplex[i] for i in order], [values[i] for i in order]
        if abs(values[-1] - values[0]) <= tolerance * (abs(values[0]) + tolerance):
            break
        centre = np.mean(simplex[:-1], axis=0)
        reflected = centre + (centre - simplex[-1])
        fr = f(reflected)
        if fr < values[0]:
            expanded = centre + 2.0 * (centre - simplex[-1])
            fe = f(expanded)
            simplex[-1], values[-1] = (expanded, fe) if fe < fr else (reflected, fr)
        elif fr < values[-2]:
            simplex[-1], values[-1] = reflected, fr
        else:
            contracted = centre + 0.5 * (simplex[-1] - centre)
            fc = f(contracted)
            if fc < values[-1]:
                simplex[-1], values[-1] = contracted, fc
            else:  # shrink towards the best
                simplex = [simplex[0] + 0.5 * (x - simplex[0]) for x in simplex]
                values = [values[0]] + [f(x) for x in simplex[1:]]
    i = int(np.argmin(values))
    return simplex[i], values[i]


def step_figures(delay_s: float, wn: float, zeta: float) -> dict:
    """Rise time (10-90 %), overshoot (%), 2 % settling time and time to 63 % of a unit step
    of the model (delay included in the times)."""
    t = np.linspace(0.0, 20.0 / (zeta * wn) + 10.0 / wn, 20001)
    y = second_order_step(t, wn, zeta)

    def first(level: float) -> float:
        return float(t[np.argmax(y >= level)])

    outside = np.flatnonzero(np.abs(y - 1.0) > 0.02)
    settle = float(t[outside[-1] + 1]) if len(outside) and outside[-1] + 1 < len(t) else 0.0
    return {
        "rise_10_90_s": first(0.9) - first(0.1),
        "t63_s": delay_s + first(1 - math.exp(-1)),
        "overshoot_pct": max(0.0, float(y.max()) - 1.0) * 100.0,
        "settling_2pct_s": delay_s + settle,
    }
