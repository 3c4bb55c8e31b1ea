"""`nwps replay IN.csv --out OUT.csv [--config FILE] [--fusion NAME]`: the estimator over a log.

Input: one row per event with the columns
``t,lidar1_m,lidar2_m,lidar3_m,lidar4_m,uwb_n_m,uwb_e_m,uwb_d_m,roll_rad,pitch_rad,yaw_rad``
(any order, extra columns ignored); an empty cell means "no new sample of that sensor in
this row". A LIDAR cell that is NaN, inf or <= 0 is an invalid sample (counted); a UWB fix or
attitude needs all three of its cells, and a non-finite one is dropped and counted.
Output: one row per input row, the estimate after that row:
``t,wall_distance_m,wall_yaw_rad,sigma_m,pos_n_m,pos_e_m,pos_d_m,valid,wall_valid``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import gc
import math
import operator
import sys
import time
import warnings
from itertools import chain
from typing import NamedTuple

import numpy as np

from companion.config import load_config
from companion.usage import UsageError
from sensors.estimator import Estimator
from sensors.estimator_batch import OUTPUT_COLUMNS, run_rows
from sensors.fusion import FUSIONS

LIDAR_COLUMNS = ("lidar1_m", "lidar2_m", "lidar3_m", "lidar4_m")
UWB_COLUMNS = ("uwb_n_m", "uwb_e_m", "uwb_d_m")
ATTITUDE_COLUMNS = ("roll_rad", "pitch_rad", "yaw_rad")
INPUT_COLUMNS = ("t", *LIDAR_COLUMNS, *UWB_COLUMNS, *ATTITUDE_COLUMNS)
_LIDARS, _UWB, _ATTITUDE = slice(1, 5), slice(5, 8), slice(8, 11)  # in INPUT_COLUMNS


class Log(NamedTuple):
    """A parsed input log: the arrays sensors.estimator_batch.run_rows takes (NaN rows where a UWB
    fix or attitude is absent or was dropped as non-finite), and what was dropped."""

    t: np.ndarray
    lidar_m: np.ndarray
    lidar_present: np.ndarray
    uwb_ned: np.ndarray
    attitude: np.ndarray
    dropped: dict


def _filled(cell: str) -> bool:
    return bool(cell) and not cell.isspace()


def _row_problem(cells, previous_t: float) -> str | None:
    """What is wrong with one row's cells (INPUT_COLUMNS order), None if nothing."""
    try:
        t = float(cells[0])
    except ValueError:
        return f"column t: {cells[0]!r} is not a number"
    if not (math.isfinite(t) and t >= previous_t):
        return f"column t: {cells[0]!r} (must be finite, not decreasing)"
    for group, columns in ((_UWB, UWB_COLUMNS), (_ATTITUDE, ATTITUDE_COLUMNS)):
        filled = [_filled(c) for c in cells[group]]
        if any(filled) and not all(filled):
            missing = ", ".join(c for c, f in zip(columns, filled, strict=True) if not f)
            return f"{missing} empty while the rest of the group is given"
    for column, cell in zip(INPUT_COLUMNS[1:], cells[1:], strict=True):
        if _filled(cell):
            try:
                float(cell)
            except ValueError:
                return f"column {column}: {cell!r} is not a number"
    return None


def _first_problem(path: str, rows: list, pick, width: int) -> str:
    """The one-line error for the first bad row (row numbers count the header as 1)."""
    previous_t = -math.inf
    for k, row in enumerate(rows):
        if len(row) < width:
            return f"{path}: row {k + 2}: {len(row)} cells, the header has {width}"
        cells = pick(row)
        problem = _row_problem(cells, previous_t)
        if problem is not None:
            separator = ", " if problem.startswith("column") else ": "
            return f"{path}: row {k + 2}{separator}{problem}"
        previous_t = float(cells[0])
    return f"{path}: unreadable rows"


def _text(path: str) -> str:
    """The file's text with every line ended by \n."""
    try:
        with open(path, newline="") as f:
            text = f.read()
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"cannot read {path}: {e}") from None
    text = text.replace("\r\n", "\n").replace("\r", "\n")
    if not text:
        raise UsageError(f"{path}: empty file, expected a header {','.join(INPUT_COLUMNS)}")
    return text if text.endswith("\n") else text + "\n"


def _rows(text: str) -> tuple[list[str], list[list[str]]]:
    """The header (stripped) and the rows of the CSV text."""
    lines = text.split("\n")[:-1]
    # Plain numbers need no CSV quoting rules: split, unless a cell is quoted.
    rows = list(csv.reader(lines)) if '"' in text else [line.split(",") for line in lines]
    return [h.strip() for h in rows[0]], rows[1:]


# The bytes of a plain file: numbers (digits, sign, point, exponent, nan, inf, infinity),
# commas and line ends. Over these NumPy's parser reads a cell exactly as float() does.
_PLAIN = b"0123456789+-.eEnNaAiIfFtTyY,\n"


def _plain_numbers(text: str, width: int, columns: list[int]):
    """The cells of columns (indices into the header) of a plain file, every row `width`
    cells of numbers or nothing, as _as_numbers gives them; None for any other file.

    The cells are found on the file's bytes and parsed in one call of NumPy's C parser (a
    tenth of the time of a Python string per cell); the general path reads the others and
    names what is wrong in them.
    """
    body = text.partition("\n")[2].encode()
    if not body or body.translate(None, _PLAIN):  # what is left without the plain bytes
        return None
    data = np.frombuffer(body, np.uint8)
    ends = np.flatnonzero((data == ord(",")) | (data == ord("\n")))  # each cell's end
    rows = len(ends) // width
    line_ends = ends[width - 1 :: width]
    if len(ends) != rows * width or not (data[line_ends] == ord("\n")).all():
        return None
    if np.count_nonzero(data == ord("\n")) != rows:
        return None
    starts = np.concatenate(([0], ends[:-1] + 1))
    filled = (ends > starts).reshape(rows, width)
    wanted = np.zeros(width, bool)
    wanted[columns] = True
    taken = filled & wanted
    cells = data[np.repeat(taken.ravel(), ends - starts + 1)]  # with their ends
    cells[cells == ord("\n")] = ord(",")
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # a cell that is not a number warns, or raises
            numbers = np.fromstring(cells.tobytes(), sep=",")
    except (ValueError, DeprecationWarning):
        return None
    if len(numbers) != np.count_nonzero(taken):
        return None
    values = np.full((rows, width), math.nan)
    values[taken] = numbers
    return values[:, columns], filled[:, columns]


def _as_numbers(cells: list[str]) -> tuple[np.ndarray, np.ndarray]:
    """Cells (INPUT_COLUMNS order, row after row) as rows of floats, NaN where empty, and
    where they are filled; ValueError when a filled cell is not a number."""
    filled = np.fromiter(map(len, cells), np.int64, len(cells)) > 0
    values = np.array([c or "nan" for c in cells], float)
    shape = (-1, len(INPUT_COLUMNS))
    return values.reshape(shape), filled.reshape(shape)


def _numbers(cells: list[str]) -> tuple[np.ndarray, np.ndarray] | None:
    """_as_numbers, with blank cells empty; None when a filled cell is not a number."""
    try:
        return _as_numbers(cells)
    except ValueError:
        try:
            return _as_numbers([c.strip() for c in cells])
        except ValueError:
            return None


def read_log(path: str) -> Log:
    """Parse IN.csv; a missing column or a non-numeric cell raises UsageError naming it.

    The cells are converted all at once; only a bad file is walked row by row, to name the
    first bad row.
    """
    text = _text(path)
    header = _rows(text[: text.index("\n") + 1])[0]
    missing = [c for c in INPUT_COLUMNS if c not in header]
    if missing:
        raise UsageError(f"{path}: missing column(s) {', '.join(missing)}")
    columns = [header.index(c) for c in INPUT_COLUMNS]
    pick = operator.itemgetter(*columns)
    numbers = _plain_numbers(text, len(header), columns)
    if numbers is None:
        rows = _rows(text)[1]
        if rows and min(map(len, rows)) < len(header):
            raise UsageError(_first_problem(path, rows, pick, len(header)))
        numbers = _numbers(list(chain.from_iterable(map(pick, rows))))
        if numbers is None:
            raise UsageError(_first_problem(path, rows, pick, len(header)))
    values, filled = numbers
    t = values[:, 0]
    monotone = np.all(t[1:] >= t[:-1]) if len(t) > 1 else True
    partial = [filled[:, g].any(axis=1) & ~filled[:, g].all(axis=1) for g in (_UWB, _ATTITUDE)]
    if not (filled[:, 0].all() and np.isfinite(t).all() and monotone) or any(
        p.any() for p in partial
    ):
        raise UsageError(_first_problem(path, _rows(text)[1], pick, len(header)))
    dropped = {}
    groups = []
    for name, g in (("uwb_invalid", _UWB), ("attitude_invalid", _ATTITUDE)):
        group = values[:, g].copy()
        bad = filled[:, g].all(axis=1) & ~np.isfinite(group).all(axis=1)
        group[bad] = math.nan
        dropped[name] = int(bad.sum())
        groups.append(group)
    return Log(t, values[:, _LIDARS], filled[:, _LIDARS], *groups, dropped)


_ROW_FORMAT = "%r,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%d,%d\n"  # OUTPUT_COLUMNS


def write_output(path: str, out: np.ndarray) -> None:
    """Rows of OUTPUT_COLUMNS (estimator.replay_row) as CSV: t exact, the rest to 1 um / urad."""
    try:
        with open(path, "w") as f:
            f.write(",".join(OUTPUT_COLUMNS) + "\n")
            f.write("".join([_ROW_FORMAT % tuple(row) for row in out.tolist()]))
    except OSError as e:
        raise UsageError(f"cannot write {path}: {e}") from None


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nwps replay", description=__doc__.splitlines()[0])
    parser.add_argument("input", metavar="IN.csv")
    parser.add_argument("--out", required=True, metavar="OUT.csv")
    parser.add_argument("--config", metavar="FILE", help="default: sitl_configs/x930.toml")
    parser.add_argument("--fusion", choices=FUSIONS, help="override [estimator].fusion")
    args = parser.parse_args(argv)

    config = load_config(args.config)
    settings = config.estimator
    if args.fusion:
        settings = dataclasses.replace(settings, fusion=args.fusion)
    if len(config.lidars) != 4:
        raise UsageError(
            f"the replay format has 4 LIDAR columns, {config.source} has "
            f"{len(config.lidars)} [[lidars]]"
        )

    log = read_log(args.input)
    estimator = Estimator(config, settings)
    n = len(log.t)

    def progress(k: int) -> None:
        if n >= 100_000:
            print(f"nwps replay: {k}/{n} rows ({100 * k // n} %)", file=sys.stderr)

    start = time.process_time()
    # The estimator makes no reference cycles (tests/test_replay.py checks): the cycle
    # collector would only rescan the rows held in memory, a tenth of the time.
    gc.disable()
    try:
        out = run_rows(estimator, *log[:5], progress)
    finally:
        gc.enable()
    elapsed = time.process_time() - start
    write_output(args.out, out)
    counts = {**log.dropped, **estimator.counts}
    summary = ", ".join(f"{v} {k.replace('_', ' ')}" for k, v in counts.items() if v)
    rate = n / elapsed if elapsed > 0 else math.inf
    print(
        f"nwps replay: {n} rows -> {args.out} ({settings.fusion}, {rate:,.0f} rows/s)"
        + (f"; {summary}" if summary else ""),
        file=sys.stderr,
    )
    return 0
