"""Robust UWB multilateration: the tag position (world NED) from two-way ranges to surveyed
anchors, with one multipath-long range or spike rejected.

Method: Gauss-Newton least squares from a closed-form start, inside a consensus search over
anchor subsets (RANSAC made exhaustive, which is cheap for the 4-8 anchors of a Pozyx setup).
The full set is tried first; if a residual exceeds the gate (3 range sigmas), subsets with
one, then two anchors left out are solved, keeping at least one redundant range so that a
subset can be checked at all. The candidate agreeing with the most anchors wins; the final
fix is re-solved on the anchors it agrees with. Each least-squares problem starts from the
prior, the fit of all ranges and a closed form, because with 4-5 anchors and decimetre noise
it can have two minima that both fit within the noise.

Ties (two subsets, or two minima, that each explain the ranges) are a property of the anchor
layout, not of the solver: with 5 anchors a wrong subset can fit about as well as the right
one. Both kinds are broken by the nearest candidate to ``initial_ned`` when given (pass the
previous fix); without it, subsets by preferring those whose rejected ranges are long
(multipath only lengthens a path), then, like minima, by the smaller residual (the
maximum-likelihood choice).

Pure functions; positions and anchors in world NED (m).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from sensors.readings import UwbFix, UwbRanges

MAX_GDOP = 20.0  # beyond this the geometry cannot give a useful fix
MAX_ITERATIONS = 30
# A fit whose squared residuals still sum to this many times the gate^2 per range after
# HOPELESS_AFTER iterations cannot end within the gate: give up early (spikes cost time).
HOPELESS_COST = 100.0
HOPELESS_AFTER = 4
STEP_TOLERANCE_M = 1e-5
GATE_SIGMAS = 3.0
MAX_LEFT_OUT = 2


@dataclass(frozen=True)
class MultilaterationResult:
    """A fix. position_ned: world NED (m). rejected_ids: every input anchor not used (an
    outlier, an unusable range or an unknown anchor). gdop: sqrt(trace((J^T J)^-1)) of the
    used anchors over the solved axes: the position error is about range_sigma * gdop (RMS)."""

    position_ned: tuple[float, float, float]
    residual_rms_m: float
    used_ids: tuple[int, ...]
    rejected_ids: tuple[int, ...]
    gdop: float


@dataclass(frozen=True)
class _Solution:
    p: np.ndarray  # full NED position
    residuals: np.ndarray  # range - predicted, for the anchors of the problem
    gdop: float


def multilaterate(
    ranges: UwbRanges,
    anchors_ned: dict[int, np.ndarray],
    initial_ned=None,
    known_down_m: float | None = None,
    range_sigma_m: float = 0.10,
) -> MultilaterationResult | None:
    """Robust position from ``ranges`` (m) to ``anchors_ned`` (world NED, m).

    initial_ned (world NED, m): the Gauss-Newton start and the tie-break reference, e.g. the
    previous fix. range_sigma_m: the ranging noise (Pozyx: about 0.1 m); the gate is 3 sigma.

    known_down_m fixes the down coordinate (a height prior from the autopilot), so three
    ranges suffice. Returns None with fewer than 4 usable ranges (3 with the prior), when the
    geometry is degenerate, or when no subset of the ranges agrees within the gate.
    Ranges that are not finite, not positive, or to unknown anchors are not usable.
    """
    usable = [
        (i, r)
        for i, r in zip(ranges.anchor_ids, ranges.ranges_m, strict=False)
        if i in anchors_ned and math.isfinite(r) and r > 0.0
    ]
    dims = 3 if known_down_m is None else 2
    if len(usable) < dims + 1:
        return None
    ids = np.array([i for i, _ in usable])
    a = np.array([anchors_ned[i] for i, _ in usable], dtype=float)
    r = np.array([rng for _, rng in usable], dtype=float)
    gate = GATE_SIGMAS * range_sigma_m

    # Starts for every subset: the prior, and the least-squares fit of all ranges (an outlier
    # pulls it, but often not out of the right basin).
    reference = None if initial_ned is None else np.asarray(initial_ned, dtype=float)
    starts = [] if reference is None else [reference]
    everything = _solve(a, r, starts, known_down_m, gate, reference)
    if everything is not None:
        starts.append(everything.p)

    # the same subset comes up more than once
    solved = {np.ones(len(r), dtype=bool).tobytes(): everything}

    def solve(mask: np.ndarray) -> _Solution | None:
        key = mask.tobytes()
        if key not in solved:
            solved[key] = _solve(a[mask], r[mask], starts, known_down_m, gate, reference)
        return solved[key]

    best = _best_candidate(len(r), dims, solve, a, r, gate, reference)
    if best is None:
        return None
    inliers = np.abs(_residuals(best.p, a, r)) <= gate
    final = solve(inliers)
    if final is None:
        return None
    used = tuple(int(i) for i in ids[inliers])
    return MultilaterationResult(
        position_ned=tuple(float(v) for v in final.p),
        residual_rms_m=float(np.sqrt(np.mean(final.residuals**2))),
        used_ids=used,
        rejected_ids=tuple(i for i in ranges.anchor_ids if i not in used),
        gdop=final.gdop,
    )


def as_fix(result: MultilaterationResult, t: float) -> UwbFix:
    """The result as the estimator's UWB message (source "multilateration")."""
    return UwbFix(t, result.position_ned, source="multilateration")


def _best_candidate(n, dims, solve, a, r, gate, reference) -> _Solution | None:
    """Largest consistent subset first; among those, most anchors agreeing, then the tie-break
    described in the module docstring."""
    best, best_key = None, None
    for left_out in range(min(MAX_LEFT_OUT, n - dims - 1) + 1):
        for dropped in itertools.combinations(range(n), left_out):
            mask = np.ones(n, dtype=bool)
            mask[list(dropped)] = False
            candidate = solve(mask)
            if candidate is None or np.max(np.abs(candidate.residuals)) > gate:
                continue
            all_residuals = _residuals(candidate.p, a, r)
            agree = np.abs(all_residuals) <= gate
            if reference is not None:
                tie_break = (-float(np.linalg.norm(candidate.p - reference)),)
            else:
                long = int(np.sum(all_residuals[~agree] > 0))
                tie_break = (long, -float(np.sum(candidate.residuals**2)))
            key = (int(agree.sum()), *tie_break)
            if best_key is None or key > best_key:
                best, best_key = candidate, key
        if best is not None:
            return best
    return None


def _residuals(p: np.ndarray, a: np.ndarray, r: np.ndarray) -> np.ndarray:
    return r - np.linalg.norm(a - p, axis=1)


def _solve(a, r, starts, known_down_m, gate, reference) -> _Solution | None:
    """Least squares on the free axes (n, e, d, or n, e with d = known_down_m).

    With 4-5 anchors and decimetre noise the problem can have two minima that both fit within
    the noise, so every start is tried (the given ones and the closed form). Among the minima
    that fit within the gate: the nearest to the reference when there is one, else the best
    fit (maximum likelihood).
    """
    free = 3 if known_down_m is None else 2
    minima = []
    for start in (*starts, _start(a, r, known_down_m)):
        if start is None:
            continue
        p = np.array(start, dtype=float)
        if known_down_m is not None:
            p[2] = known_down_m
        p = _gauss_newton(p, a, r, free, HOPELESS_COST * len(r) * gate**2)
        if p is None:
            continue
        gdop = _gdop(_jacobian(p, a)[:, :free])
        if gdop <= MAX_GDOP:
            minima.append(_Solution(p, _residuals(p, a, r), gdop))
    fitting = [m for m in minima if np.max(np.abs(m.residuals)) <= gate] or minima
    if not fitting:
        return None
    if reference is not None:
        return min(fitting, key=lambda m: float(np.linalg.norm(m.p - reference)))
    return min(fitting, key=lambda m: float(np.sum(m.residuals**2)))


def _gauss_newton(p: np.ndarray, a, r, free: int, hopeless_cost: float) -> np.ndarray | None:
    cost = _cost(p, a, r)
    for iteration in range(MAX_ITERATIONS):
        if iteration == HOPELESS_AFTER and cost > hopeless_cost:
            return None
        jacobian = _jacobian(p, a)[:, :free]
        try:
            step = np.linalg.solve(jacobian.T @ jacobian, jacobian.T @ _residuals(p, a, r))
        except np.linalg.LinAlgError:  # singular: degenerate geometry
            return None
        # With large residuals on a weak subset the full step can overshoot and oscillate
        # around the minimum; halve it until the fit improves.
        for _ in range(4):
            trial = p.copy()
            trial[:free] += step
            trial_cost = _cost(trial, a, r)
            if trial_cost <= cost:
                break
            step = 0.5 * step
        p, cost = trial, trial_cost
        if np.linalg.norm(step) < STEP_TOLERANCE_M:
            return p
    return None  # did not converge: no trustworthy minimum


def _cost(p, a, r) -> float:
    return float(np.sum(_residuals(p, a, r) ** 2))


def _jacobian(p: np.ndarray, a: np.ndarray) -> np.ndarray:
    """d(predicted range)/dp = unit vectors from the anchors to p; a tag on an anchor has
    no direction, treated as degenerate by the GDOP check via a zero row."""
    diff = p - a
    norms = np.linalg.norm(diff, axis=1, keepdims=True)
    return np.divide(diff, norms, out=np.zeros_like(diff), where=norms > 1e-9)


def _gdop(jacobian: np.ndarray) -> float:
    try:
        gdop = float(np.sqrt(np.trace(np.linalg.inv(jacobian.T @ jacobian))))
    except np.linalg.LinAlgError:
        return math.inf
    return gdop if math.isfinite(gdop) else math.inf


def _start(a: np.ndarray, r: np.ndarray, known_down_m: float | None) -> np.ndarray | None:
    """Closed-form start: subtracting the mean of |p - a_i|^2 = r_i^2 leaves linear equations
    -2 (a_i - mean a) . p = r_i^2 - mean r^2 - |a_i|^2 + mean |a|^2 (on the free axes)."""
    if known_down_m is not None:
        # move the known down offset into the ranges: horizontal range^2
        r2 = r**2 - (known_down_m - a[:, 2]) ** 2
        a = a[:, :2]
    else:
        r2 = r**2
    sq = np.sum(a**2, axis=1)
    lhs = -2.0 * (a - a.mean(axis=0))
    rhs = r2 - r2.mean() - sq + sq.mean()
    solution, _, rank, _ = np.linalg.lstsq(lhs, rhs, rcond=None)
    if rank < a.shape[1]:
        return None  # anchors on a line (2-D) or a plane (3-D): no unique start
    if known_down_m is not None:
        return np.array([solution[0], solution[1], known_down_m])
    return solution
