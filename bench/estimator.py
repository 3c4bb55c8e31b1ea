"""`nwps bench estimator [--json FILE] [--png FILE] [--quick]`: the issue's estimator Targets.

On generated data (sim/estimator_data.py, truth beside it):
- static, 1 to 3 m in 0.5 m steps, 5000 samples each: wall-distance MAE of the default
  estimator, of the paper's free 3-D fit, of the fuzzy blend and of the UWB alone;
- approach at 0.2 to 0.5 m/s, square and at 20 deg: p95 and max error;
- faults (s4 dead, s2 through an opening): p95 and max;
- CPU time of one LIDAR cycle (4 samples, fit, filter update), of a UWB update and of
  estimate(), in us, and of a whole flight's stream per LIDAR cycle (with its share of the
  50 Hz attitude and 25 Hz UWB, and one estimate() per cycle);
- replay throughput of the whole command (parse, estimate, write) in rows/s, over a log of
  the recordings above end to end (>= 100k rows), and its CPU time per row by phase.
CPU time is process time, so other jobs on the machine slow it less than wall time.
"""

from __future__ import annotations

import argparse
import gc
import itertools
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from companion import replay
from companion.config import load_config
from sensors.estimator import Estimator, EstimatorSettings
from sensors.estimator_batch import run_rows
from sensors.readings import AttitudeSample, LidarSample, UwbFix
from sim import estimator_data

VARIANTS = {
    "nwps": EstimatorSettings(),  # the default: Kalman filter, levelled fit
    "free_3d": EstimatorSettings(fit="free"),  # the paper's fit, same filter
    "fuzzy": EstimatorSettings(fusion="fuzzy"),  # the paper's fusion, levelled fit
    "uwb": EstimatorSettings(fusion="uwb"),
}
SPEEDS = (0.2, 0.3, 0.4, 0.5)
TARGETS = {"static_mae_m": 0.01, "static_uwb_ratio": 0.1, "p95_m": 0.03, "max_m": 0.06}


def _log(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def _errors(config, recording, settings) -> np.ndarray:
    return recording.wall_errors(recording.replay(Estimator(config, settings)))


def static_results(config, samples: int, seed: int) -> list[dict]:
    results = []
    for k, distance in enumerate((1.0, 1.5, 2.0, 2.5, 3.0)):
        _log(f"static {distance} m ({samples} samples)")
        recording = estimator_data.static(config, distance, samples, seed=seed + k)
        row = {"distance_m": distance}
        for name, settings in VARIANTS.items():
            row[f"{name}_mae_m"] = float(np.mean(_errors(config, recording, settings)))
        row["ratio_to_uwb"] = row["nwps_mae_m"] / row["uwb_mae_m"]
        results.append(row)
    return results


def dynamic_results(config, recordings: list, seed: int) -> list[dict]:
    results = []
    for recording in recordings:
        _log(recording.name)
        row = {"test": recording.name}
        for name in ("nwps", "free_3d", "fuzzy", "uwb"):
            errors = _errors(config, recording, VARIANTS[name])
            row[f"{name}_p95_m"] = float(np.percentile(errors, 95))
            row[f"{name}_max_m"] = float(np.max(errors))
        results.append(row)
    return results


def cpu_cost(config, recording) -> dict:
    """Process time per LIDAR cycle and per UWB fix, fed one by one as the companion does, and
    of a whole flight's stream (the recording's attitude, UWB and LIDAR samples, and one
    estimate() per LIDAR cycle) per LIDAR cycle: what 10 ms of flight costs."""
    estimator = Estimator(config)
    recording.replay(estimator)  # warm the filter up
    lidar_rows = np.flatnonzero(recording.has_lidar)
    samples = [
        [LidarSample(recording.t[k] + 100.0, i, float(r), 100, True) for i, r in enumerate(row)]
        for k, row in zip(lidar_rows, recording.lidar_m[lidar_rows], strict=True)
    ]
    start = time.process_time()
    for cycle in samples:
        for sample in cycle:
            estimator.on_lidar(sample)
    lidar_us = (time.process_time() - start) / len(samples) * 1e6
    fixes = [UwbFix(100.0 + 0.01 * k, (-2.0, 0.0, -1.65)) for k in range(2000)]
    start = time.process_time()
    for fix in fixes:
        estimator.on_uwb(fix)
    uwb_us = (time.process_time() - start) / len(fixes) * 1e6
    start = time.process_time()
    for k in range(2000):
        estimator.estimate(102.0 + k * 1e-3)
    estimate_us = (time.process_time() - start) / 2000 * 1e6
    return {
        "lidar_cycle_us": lidar_us,
        "uwb_fix_us": uwb_us,
        "estimate_us": estimate_us,
        "flight_us_per_cycle": _flight_cost(config, recording),
    }


def _flight_cost(config, recording) -> float:
    """CPU (us) per LIDAR cycle of feeding a recording as the companion would."""
    stream = []  # (method name, argument), in the recording's order
    for k, t in enumerate(recording.t.tolist()):
        if not np.isnan(recording.attitude[k, 0]):
            stream.append(("on_attitude", AttitudeSample(t, *recording.attitude[k].tolist())))
        if not np.isnan(recording.uwb_ned[k, 0]):
            stream.append(("on_uwb", UwbFix(t, tuple(recording.uwb_ned[k].tolist()))))
        if recording.has_lidar[k]:
            for i, r in enumerate(recording.lidar_m[k].tolist()):
                sample = (
                    LidarSample(t, i, r, 100, True)
                    if r == r
                    else LidarSample.invalid(t, i, 0, "weak")
                )
                stream.append(("on_lidar", sample))
            stream.append(("estimate", t))
    estimator = Estimator(config)
    calls = [(getattr(estimator, name), argument) for name, argument in stream]
    start = time.process_time()
    for call, argument in calls:
        call(argument)
    return (time.process_time() - start) / int(recording.has_lidar.sum()) * 1e6


REPLAY_ROWS = 100_000  # the replay log: the recordings end to end, repeated to this many rows


def _write_long_log(path: Path, recordings: list, rows: int) -> int:
    """The recordings one after the other (each 10 ms after the last), as one replay CSV of
    at least `rows` rows, so that the command's start-up cost is amortised; its row count."""
    lines, shift = [",".join(estimator_data.CSV_COLUMNS)], 0.0
    while len(lines) <= rows:
        for recording in recordings:
            for t, cells in zip(recording.t.tolist(), recording.cells(), strict=True):
                cells[0] = repr(t + shift)
                lines.append(",".join(cells))
            shift += float(recording.t[-1]) + 0.01
    path.write_text("\n".join(lines) + "\n")
    return len(lines) - 1


def replay_cost(config, recordings: list, runs: int = 3) -> dict:
    """`nwps replay` over a long log: rows/s of the whole command (parse, estimate, write;
    process time, in process; the median of `runs`), and CPU us per row of each phase (the
    estimation without the cycle collector, as the command runs it)."""
    with tempfile.TemporaryDirectory() as tmp:
        src, out = Path(tmp) / "in.csv", Path(tmp) / "out.csv"
        n = _write_long_log(src, recordings, REPLAY_ROWS)
        rates = []
        for _ in range(runs):
            start = time.process_time()
            replay.main([str(src), "--out", str(out)])
            rates.append(n / (time.process_time() - start))
        clock = [time.process_time()]
        log = replay.read_log(str(src))
        clock.append(time.process_time())
        gc.disable()
        try:
            rows = run_rows(Estimator(config), *log[:5])
        finally:
            gc.enable()
        clock.append(time.process_time())
        replay.write_output(str(out), rows)
        clock.append(time.process_time())
    read_us, estimate_us, write_us = (1e6 * (b - a) / n for a, b in itertools.pairwise(clock))
    return {
        "rows": n,
        "rows_per_s": float(np.median(rates)),
        "rows_per_s_runs": rates,
        "read_us_per_row": read_us,
        "estimate_us_per_row": estimate_us,
        "write_us_per_row": write_us,
    }


def _table(results: dict) -> str:
    lines = ["static: wall-distance MAE (cm)", "  D (m)   nwps  free-3D  fuzzy    uwb  nwps/uwb"]
    for r in results["static"]:
        cm = [100 * r[f"{n}_mae_m"] for n in ("nwps", "free_3d", "fuzzy", "uwb")]
        lines.append(
            f"  {r['distance_m']:4.1f}  {cm[0]:5.2f}  {cm[1]:7.2f}  {cm[2]:5.2f}  {cm[3]:5.2f}"
            f"  {r['ratio_to_uwb']:8.3f}"
        )
    lines.append("dynamic: p95 / max error (cm)")
    lines.append(f"  {'test':40s}  {'nwps':>11s}  {'free-3D':>11s}  {'fuzzy':>11s}  {'uwb':>11s}")
    for r in results["dynamic"]:
        cells = [
            f"{100 * r[f'{n}_p95_m']:5.2f}/{100 * r[f'{n}_max_m']:5.2f}"
            for n in ("nwps", "free_3d", "fuzzy", "uwb")
        ]
        lines.append(f"  {r['test']:40s}  " + "  ".join(cells))
    c = results["cpu"]
    lines.append(
        f"cpu: LIDAR cycle {c['lidar_cycle_us']:.0f} us, UWB fix {c['uwb_fix_us']:.0f} us, "
        f"estimate() {c['estimate_us']:.0f} us; a flight's stream "
        f"{c['flight_us_per_cycle']:.0f} us per LIDAR cycle"
    )
    r = results["replay"]
    lines.append(
        f"replay: {r['rows_per_s']:,.0f} rows/s (median of {len(r['rows_per_s_runs'])} runs) over "
        f"{r['rows']} rows (per row: read "
        f"{r['read_us_per_row']:.1f} us, estimate {r['estimate_us_per_row']:.1f} us, write "
        f"{r['write_us_per_row']:.1f} us)"
    )
    return "\n".join(lines)


def _verdict(results: dict) -> dict:
    static = results["static"]
    dynamic = [r for r in results["dynamic"] if r["test"].startswith("approach")]
    faults = [r for r in results["dynamic"] if r["test"].startswith("faults")]
    return {
        "static_mae_le_1cm": all(r["nwps_mae_m"] <= TARGETS["static_mae_m"] for r in static),
        "static_le_uwb_over_10": all(
            r["ratio_to_uwb"] <= TARGETS["static_uwb_ratio"] for r in static
        ),
        "approach_p95_le_3cm": all(r["nwps_p95_m"] <= TARGETS["p95_m"] for r in dynamic),
        "approach_max_le_6cm": all(r["nwps_max_m"] <= TARGETS["max_m"] for r in dynamic),
        "faults_p95_le_3cm": all(r["nwps_p95_m"] <= TARGETS["p95_m"] for r in faults),
        "update_under_100us": max(
            results["cpu"]["lidar_cycle_us"], results["cpu"]["flight_us_per_cycle"]
        )
        < 100,
        "replay_ge_100k_rows_per_s": results["replay_rows_per_s"] >= 100_000,
    }


def _plot(config, path: str, seed: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    recording = estimator_data.approach(config, 0.5, 0, seed=seed)
    rows = recording.has_lidar
    fig, ax = plt.subplots(figsize=(8, 4))
    ax.plot(recording.t[rows], recording.truth_distance_m[rows], "k", label="truth")
    for name in ("uwb", "nwps"):
        out = recording.replay(Estimator(config, VARIANTS[name]))
        ax.plot(recording.t[rows], out[rows, 1], label=name, lw=0.8)
    ax.set(xlabel="t (s)", ylabel="wall distance (m)", title=recording.name)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="nwps bench estimator", description=__doc__.splitlines()[0]
    )
    parser.add_argument("--json", metavar="FILE", help="write the results as JSON")
    parser.add_argument("--png", metavar="FILE", help="plot the 0.5 m/s approach")
    parser.add_argument("--config", metavar="FILE")
    parser.add_argument("--quick", action="store_true", help="500 static samples, one speed")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    config = load_config(args.config)
    samples, speeds = (500, (0.5,)) if args.quick else (5000, SPEEDS)
    recordings = [
        estimator_data.approach(config, v, yaw, seed=args.seed + 100 + k)
        for k, (yaw, v) in enumerate((yaw, v) for yaw in (0, 20) for v in speeds)
    ]
    recordings.append(estimator_data.faults(config, seed=args.seed + 200))
    results = {
        "static": static_results(config, samples, args.seed),
        "dynamic": dynamic_results(config, recordings, args.seed),
        "cpu": cpu_cost(config, recordings[-2]),
        "replay": replay_cost(config, recordings),
        "targets": TARGETS,
        "command": "nwps bench estimator " + " ".join(argv),
    }
    results["replay_rows_per_s"] = results["replay"]["rows_per_s"]
    results["verdict"] = _verdict(results)
    print(_table(results))
    print(
        "targets: "
        + ", ".join(f"{k} {'ok' if v else 'MISSED'}" for k, v in results["verdict"].items())
    )
    if args.json:
        Path(args.json).write_text(json.dumps(results, indent=2) + "\n")
    if args.png:
        _plot(config, args.png, args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
