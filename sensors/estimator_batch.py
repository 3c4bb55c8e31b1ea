"""The estimator's batch replay: log rows in, one output row (OUTPUT_COLUMNS) per row out.

What does not depend on the estimator's state, the levelled frames, each complete row's beams
and levelled fit, and the UWB tag offset, is computed for thousands of rows at once on NumPy
columns, by the same wallfit functions the online path calls on one cycle's floats; the
stateful rest (stuck test, gate, yaw filter, fusion) is the online Estimator's code, row by
row. tests/test_estimator_speedpath.py checks batch == online per row.
"""

from __future__ import annotations

import math

import numpy as np

from sensors import wallfit
from sensors.estimator import Estimator
from sensors.readings import AttitudeSample

OUTPUT_COLUMNS = (
    "t",
    "wall_distance_m",
    "wall_yaw_rad",
    "sigma_m",
    "pos_n_m",
    "pos_e_m",
    "pos_d_m",
    "valid",
    "wall_valid",
)


_CHUNK_ROWS = 4096  # rows prepared at once: few live objects keep Python's GC cheap


def run_rows(
    estimator: Estimator,
    t: np.ndarray,
    lidar_m: np.ndarray,
    lidar_present: np.ndarray,
    uwb_ned: np.ndarray,
    attitude: np.ndarray,
    progress=None,
) -> np.ndarray:
    """Feed replay rows to the estimator: one output row (OUTPUT_COLUMNS) per input row.

    t (n,) s; lidar_m (n, m) ranges with NaN/inf/<= 0 an invalid sample; lidar_present (n, m)
    whether the row carries a sample of that sensor; uwb_ned (n, 3) tag positions (world NED)
    and attitude (n, 3) roll, pitch, yaw (rad), rows of NaN where absent. Within a row the
    attitude comes first, then the UWB fix, then the LIDAR samples in sensor order, as the
    online calls would. What does not depend on the estimator's state (the levelled frames,
    the beams and the fits of the rows with every sensor, the UWB tag offset) is computed
    for a chunk of rows at once, by the functions the online path calls on one sample.
    progress(k) is called every 10000 rows.
    """
    out: list[tuple] = []
    for start in range(0, len(t), _CHUNK_ROWS):
        rows = slice(start, start + _CHUNK_ROWS)
        chunk = (t[rows], lidar_m[rows], lidar_present[rows], uwb_ned[rows], attitude[rows])
        _run_chunk(estimator, *chunk, out, start, progress)
    return np.array(out, float).reshape(-1, len(OUTPUT_COLUMNS))


def _run_chunk(estimator: Estimator, t, lidar_m, present, uwb_ned, attitude, out, first, progress):
    """run_rows on rows first, first + 1, ... (appended to out)."""
    complete = present.all(axis=1)
    partial = present.any(axis=1) & ~complete
    with_uwb = ~np.isnan(uwb_ned).any(axis=1)
    with_attitude = ~np.isnan(attitude).any(axis=1)
    roll, pitch = _row_attitudes(estimator, attitude, with_attitude)
    # Each input as a queue of the rows that have one, taken in row order.
    attitudes = iter(attitude[with_attitude].tolist())
    tags = _tag_offsets(estimator, with_uwb, roll, pitch)
    fixes = iter(zip(uwb_ned[with_uwb].tolist(), tags, strict=True))
    cycles = iter(_complete_cycles(estimator, complete, lidar_m, roll, pitch))
    samples = iter(
        [(i, r) for i, (r, here) in enumerate(zip(ranges, row, strict=True)) if here]
        for ranges, row in zip(lidar_m[partial].tolist(), present[partial].tolist(), strict=True)
    )
    on_attitude, on_uwb = estimator.on_attitude, estimator.on_uwb_levelled
    on_range, on_cycle, replay_row = estimator.on_range, estimator.on_cycle, estimator.replay_row
    kinds = (with_attitude, with_uwb, complete, partial)
    rows = zip(t.tolist(), *(kind.tolist() for kind in kinds), strict=True)
    for k, (tk, has_attitude, has_uwb, whole, some) in enumerate(rows, first):
        if has_attitude:
            on_attitude(AttitudeSample(tk, *next(attitudes)))
        if has_uwb:
            on_uwb(tk, *next(fixes))
        if whole:
            on_cycle(tk, *next(cycles))
        elif some:
            for i, r in next(samples):
                on_range(tk, i, r)
        out.append(replay_row(tk))
        if progress is not None and k % 10000 == 0:
            progress(k)


def _row_attitudes(estimator: Estimator, attitude, known) -> tuple[np.ndarray, np.ndarray]:
    """The roll and pitch (rad) the estimator holds at each row: the latest given."""
    latest = np.maximum.accumulate(np.where(known, np.arange(len(known)), -1))
    before = estimator.attitude
    start = (0.0, 0.0) if before is None else (before.roll_rad, before.pitch_rad)
    roll, pitch = (np.where(latest >= 0, attitude[latest, k], start[k]) for k in range(2))
    return roll, pitch


def _complete_cycles(estimator: Estimator, complete, lidar_m, roll, pitch) -> list:
    """What Estimator.on_cycle takes after t for each row with every sensor: the ranges with
    NaN for the invalid, their number, their beams, and fit_of: the levelled fit
    (wallfit.fit_lines) computed here, or None for the free fit, which is fitted in the cycle."""
    rows = np.flatnonzero(complete)
    if not len(rows):
        return []
    frames = estimator.mounts.levelled(roll[rows], pitch[rows], np)
    ranges = lidar_m[rows]
    d = list(ranges.T)
    with np.errstate(invalid="ignore"):  # NaN compared; inf * 0 in invalid ranges' beams: unused
        valid = np.where((ranges > 0.0) & (ranges < math.inf), ranges, math.nan)
        columns = [c for beam in wallfit.levelled_beams(frames.horizontal, d) for c in beam]
    invalid = np.isnan(valid).sum(axis=1)
    beams = np.stack(np.broadcast_arrays(*columns), axis=1).reshape(len(rows), -1, 4).tolist()
    fits_of = [None] * len(rows)
    if estimator.levelled_fit:
        f = wallfit.fit_lines(frames.horizontal, d, np)
        used = np.array(f.used).T.tolist()
        values = (f.ok, f.nx, f.ny, f.distance_m, f.sigma_m, f.facing)
        fits_of = [
            _known(wallfit.LineFit((nx, ny), distance, sigma, tuple(u), facing) if ok else None)
            for ok, nx, ny, distance, sigma, facing, u in zip(
                *(np.asarray(c).tolist() for c in values), used, strict=True
            )
        ]
    return list(zip(valid.tolist(), invalid.tolist(), beams, fits_of, strict=True))


def _known(fit):
    """A cycle's fit_of for its fit computed in advance (None: no fit)."""
    return lambda _d: fit


def _tag_offsets(estimator: Estimator, with_uwb, roll, pitch) -> list:
    """The UWB tag's offset in the levelled frame (Estimator.on_uwb) at each UWB row."""
    rows = np.flatnonzero(with_uwb)
    frames = estimator.mounts.levelled(roll[rows], pitch[rows], np)
    offset = frames.to_levelled(estimator.tag_offset)
    return np.stack(np.broadcast_arrays(*offset), axis=1).tolist()
