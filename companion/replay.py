"""`nwps replay IN.csv --out OUT.csv [--config FILE] [--fusion NAME]`: the estimator over a log.

Input: one row per event with the columns
``t,lidar1_m,lidar2_m,lidar3_m,lidar4_m,uwb_n_m,uwb_e_m,uwb_d_m,roll_rad,pitch_rad,yaw_rad``
(any order, extra columns ignored); an empty cell means "no new sample of that sensor in
this row". A LIDAR cell that is NaN, inf or <= 0 is an invalid sample (counted); a UWB fix or
attitude needs all three of its cells, and a non-finite one is dropped and counted.
Output: one row per input row, the estimate after that row:
``t,wall_distance_m,wall_yaw_rad,sigma_m,pos_n_m,pos_e_m,pos_d_m,valid``.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import math
import operator
import sys
import time

from companion.cli import UsageError
from companion.config import ConfigError, load_config
from sensors.estimator import (
    OUTPUT_COLUMNS,
    Estimator,
    Event,
    parse_estimator_settings,
    run_events,
)
from sensors.fusion import FUSIONS

LIDAR_COLUMNS = ("lidar1_m", "lidar2_m", "lidar3_m", "lidar4_m")
UWB_COLUMNS = ("uwb_n_m", "uwb_e_m", "uwb_d_m")
ATTITUDE_COLUMNS = ("roll_rad", "pitch_rad", "yaw_rad")
INPUT_COLUMNS = ("t", *LIDAR_COLUMNS, *UWB_COLUMNS, *ATTITUDE_COLUMNS)


class Log:
    """A parsed input log: the rows as sensors.estimator.run_events takes them."""

    def __init__(self):
        self.events: list[Event] = []
        self.dropped = {"uwb_invalid": 0, "attitude_invalid": 0}  # LIDAR: the estimator counts


def _filled(cell: str) -> bool:
    return bool(cell) and not cell.isspace()


class _PartialGroup(ValueError):
    pass


def _group(cells: tuple[str, str, str], columns: tuple[str, ...]) -> tuple | None:
    """A UWB fix or attitude: all cells or none (_PartialGroup naming the empty ones)."""
    filled = [_filled(c) for c in cells]
    if not any(filled):
        return None
    if not all(filled):
        missing = ", ".join(c for c, f in zip(columns, filled, strict=True) if not f)
        raise _PartialGroup(f"{missing} empty while the rest of the group is given")
    return float(cells[0]), float(cells[1]), float(cells[2])


def _samples(cells: tuple[str, ...]) -> tuple:
    """The LIDAR, UWB and attitude samples of a row's cells (INPUT_COLUMNS order); ValueError
    on a bad cell."""
    lidars = [(i, float(c)) for i, c in enumerate(cells[1:5]) if _filled(c)]
    uwb = _group(cells[5:8], UWB_COLUMNS) if cells[5] or cells[6] or cells[7] else None
    attitude = _group(cells[8:11], ATTITUDE_COLUMNS) if cells[8] or cells[9] or cells[10] else None
    return lidars, uwb, attitude


def _not_a_number(cells: tuple[str, ...]) -> str:
    """The first sample cell of a row that failed to parse that is not a number."""
    for column, cell in zip(INPUT_COLUMNS[1:], cells[1:], strict=True):
        if _filled(cell):
            try:
                float(cell)
            except ValueError:
                return f"column {column}: {cell!r} is not a number"
    return "a cell is not a number"


def read_log(path: str) -> Log:
    """Parse IN.csv; a missing column or a non-numeric cell raises UsageError naming it."""
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as e:
        raise UsageError(f"cannot read {path}: {e}") from None
    if not rows:
        raise UsageError(f"{path}: empty file, expected a header {','.join(INPUT_COLUMNS)}")
    header = [h.strip() for h in rows[0]]
    missing = [c for c in INPUT_COLUMNS if c not in header]
    if missing:
        raise UsageError(f"{path}: missing column(s) {', '.join(missing)}")
    pick = operator.itemgetter(*(header.index(c) for c in INPUT_COLUMNS))
    width = len(header)
    log = Log()
    events, dropped = log.events, log.dropped
    previous_t = -math.inf
    for k, row in enumerate(rows[1:]):
        if len(row) < width:
            raise UsageError(f"{path}: row {k + 2}: {len(row)} cells, the header has {width}")
        cells = pick(row)
        try:
            t = float(cells[0])
        except ValueError:
            raise UsageError(
                f"{path}: row {k + 2}, column t: {cells[0]!r} is not a number"
            ) from None
        if not (math.isfinite(t) and t >= previous_t):
            raise UsageError(
                f"{path}: row {k + 2}, column t: {cells[0]!r} (must be finite, not decreasing)"
            )
        previous_t = t
        try:
            lidars, uwb, attitude = _samples(cells)
        except _PartialGroup as e:
            raise UsageError(f"{path}: row {k + 2}: {e}") from None
        except ValueError:
            raise UsageError(f"{path}: row {k + 2}, {_not_a_number(cells)}") from None
        if uwb is not None and not all(map(math.isfinite, uwb)):
            uwb, dropped["uwb_invalid"] = None, dropped["uwb_invalid"] + 1
        if attitude is not None and not all(map(math.isfinite, attitude)):
            attitude, dropped["attitude_invalid"] = None, dropped["attitude_invalid"] + 1
        events.append((t, lidars, uwb, attitude))
    return log


_ROW_FORMAT = "%r,%.6f,%.6f,%.6f,%.6f,%.6f,%.6f,%d\n"  # OUTPUT_COLUMNS


def write_output(path: str, out: list[tuple]) -> None:
    """Rows of OUTPUT_COLUMNS (estimator.replay_row) as CSV: t exact, the rest to 1 um / urad."""
    try:
        with open(path, "w") as f:
            f.write(",".join(OUTPUT_COLUMNS) + "\n")
            f.write("".join([_ROW_FORMAT % row for row in out]))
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
    problems: list[str] = []
    settings = parse_estimator_settings(config.extra.get("estimator", {}), problems)
    if problems:
        raise ConfigError(config.source, problems)
    if args.fusion:
        settings = dataclasses.replace(settings, fusion=args.fusion)
    if len(config.lidars) != 4:
        raise UsageError(
            f"the replay format has 4 LIDAR columns, {config.source} has "
            f"{len(config.lidars)} [[lidars]]"
        )

    log = read_log(args.input)
    estimator = Estimator(config, settings)
    n = len(log.events)

    def progress(k: int) -> None:
        if n >= 100_000:
            print(f"nwps replay: {k}/{n} rows ({100 * k // n} %)", file=sys.stderr)

    start = time.process_time()
    out = run_events(estimator, log.events, progress)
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
