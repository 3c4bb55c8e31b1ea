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
import sys
import time

import numpy as np

from companion.cli import UsageError
from companion.config import ConfigError, load_config
from sensors.estimator import (
    OUTPUT_COLUMNS,
    Estimator,
    parse_estimator_settings,
    run_rows,
)
from sensors.fusion import FUSIONS

LIDAR_COLUMNS = ("lidar1_m", "lidar2_m", "lidar3_m", "lidar4_m")
UWB_COLUMNS = ("uwb_n_m", "uwb_e_m", "uwb_d_m")
ATTITUDE_COLUMNS = ("roll_rad", "pitch_rad", "yaw_rad")
INPUT_COLUMNS = ("t", *LIDAR_COLUMNS, *UWB_COLUMNS, *ATTITUDE_COLUMNS)


class Log:
    """A parsed input log: arrays as sensors.estimator.run_rows takes them."""

    def __init__(self, n: int):
        self.t = np.empty(n)
        self.lidar_m = np.full((n, 4), math.nan)
        self.lidar_present = np.zeros((n, 4), bool)
        self.uwb_ned = np.full((n, 3), math.nan)
        self.attitude = np.full((n, 3), math.nan)
        self.dropped = {"uwb_invalid": 0, "attitude_invalid": 0}  # LIDAR: the estimator counts


def _number(cell: str, where: str, column: str) -> float:
    try:
        return float(cell)
    except ValueError:
        raise UsageError(f"{where}, column {column}: {cell!r} is not a number") from None


def _group(cells: list[str], where: str, columns: tuple[str, ...]) -> list[float] | None:
    """A UWB fix or attitude: all cells or none."""
    filled = [c.strip() != "" for c in cells]
    if not any(filled):
        return None
    if not all(filled):
        missing = ", ".join(c for c, f in zip(columns, filled, strict=True) if not f)
        raise UsageError(f"{where}: {missing} empty while the rest of the group is given")
    return [_number(c, where, col) for c, col in zip(cells, columns, strict=True)]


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
    index = [header.index(c) for c in INPUT_COLUMNS]
    log = Log(len(rows) - 1)
    previous_t = -math.inf
    for k, row in enumerate(rows[1:]):
        where = f"{path}: row {k + 2}"
        if len(row) < len(header):
            raise UsageError(f"{where}: {len(row)} cells, the header has {len(header)}")
        cells = [row[i] for i in index]
        t = _number(cells[0], where, "t")
        if not math.isfinite(t) or t < previous_t:
            raise UsageError(f"{where}, column t: {cells[0]!r} (must be finite, not decreasing)")
        log.t[k] = previous_t = t
        for i, cell in enumerate(cells[1:5]):
            if cell.strip():
                log.lidar_m[k, i] = _number(cell, where, LIDAR_COLUMNS[i])
                log.lidar_present[k, i] = True
        for values, target, name in (
            (_group(cells[5:8], where, UWB_COLUMNS), log.uwb_ned, "uwb_invalid"),
            (_group(cells[8:11], where, ATTITUDE_COLUMNS), log.attitude, "attitude_invalid"),
        ):
            if values is not None:
                if all(math.isfinite(v) for v in values):
                    target[k] = values
                else:
                    log.dropped[name] += 1
    return log


def write_output(path: str, out: np.ndarray) -> None:
    try:
        with open(path, "w") as f:
            f.write(",".join(OUTPUT_COLUMNS) + "\n")
            f.writelines(
                f"{r[0]!r},{r[1]:.6f},{r[2]:.6f},{r[3]:.6f},{r[4]:.6f},{r[5]:.6f},{r[6]:.6f},"
                f"{int(r[7])}\n"
                for r in out.tolist()
            )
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
    n = len(log.t)

    def progress(k: int) -> None:
        if n >= 100_000:
            print(f"nwps replay: {k}/{n} rows ({100 * k // n} %)", file=sys.stderr)

    start = time.process_time()
    out = run_rows(
        estimator, log.t, log.lidar_m, log.lidar_present, log.uwb_ned, log.attitude, progress
    )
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
