"""The numbers of a SITL run, from the simulator's truth log and the companion's tick log.

Both logs carry the same monotonic clock (truth ``t_mono``, companion ``t``), so each
companion tick is compared with the truth interpolated at its time.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from sim.physics.world import along_wall

HANDOVER_S = 0.5  # entering OFFBOARD, the tilt the autopilot's own mode left takes this to level


def read_csv(path: Path) -> dict[str, np.ndarray | list[str]]:
    """Columns of a log: floats where every cell parses (empty = NaN), strings otherwise."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    columns: dict[str, np.ndarray | list[str]] = {}
    for i, name in enumerate(header):
        cells = [r[i] if i < len(r) else "" for r in body]
        try:
            columns[name] = np.array([float(c) if c else math.nan for c in cells])
        except ValueError:
            columns[name] = cells
    return columns


def _stats(errors: np.ndarray) -> dict[str, float]:
    errors = np.abs(errors[np.isfinite(errors)])
    if errors.size == 0:
        return {"mean": math.nan, "p95": math.nan, "max": math.nan, "samples": 0}
    return {
        "mean": float(errors.mean()),
        "p95": float(np.percentile(errors, 95)),
        "max": float(errors.max()),
        "samples": int(errors.size),
    }


def _modes_entered(modes: list[str]) -> list[str]:
    entered: list[str] = []
    for m in modes:
        if not entered or entered[-1] != m:
            entered.append(m)
    return entered


def summarise(
    run_dir: Path,
    scenario: str,
    events: list[dict],
    extra: dict,
    towards_wall=(1.0, 0.0, 0.0),
) -> dict:
    """``towards_wall``: the wall's normal (world NED, from the vehicle into the wall), for
    the along-wall and yaw figures of the holds."""
    truth = read_csv(run_dir / "truth.csv")
    ticks = read_csv(run_dir / "companion" / "ticks.csv")
    t = ticks["t"]
    true_distance = np.interp(t, truth["t_mono"], truth["wall_distance_m"])
    modes = ticks["mode"]
    auto = np.array([m == "auto_horizontal" for m in modes])
    holding = _holding(t, auto, ticks["ref_distance_m"])
    hold_error = (true_distance - ticks["ref_distance_m"])[holding]
    uwb_distance = np.interp(t, truth["t_mono"], truth["uwb_wall_distance_m"])
    truth_horizontal = under_offboard(truth["t"], truth["mode"])
    tilt = np.degrees(np.hypot(truth["roll"], truth["pitch"]))
    in_flight = truth["d"] < truth["d"][0] - 0.2
    solve = ticks["mpc_solve_ms"][np.isfinite(ticks["mpc_solve_ms"])]
    latency = ticks["loop_latency_ms"][np.isfinite(ticks["loop_latency_ms"])]
    duration = float(truth["t"][-1]) if len(truth["t"]) else 0.0
    summary = {
        "scenario": scenario,
        "duration_s": duration,
        "modes": _modes_entered(list(modes)),
        "wall_distance_error_nwps_m": _stats(
            (ticks["wall_distance_m"] - true_distance)[in_flight_at(t, truth, in_flight)]
        ),
        "wall_distance_error_uwb_m": _stats(
            (uwb_distance - true_distance)[in_flight_at(t, truth, in_flight)]
        ),
        "hold_distance_error_m": {
            "rms": float(np.sqrt(np.mean(hold_error**2))) if hold_error.size else math.nan,
            "max": float(np.max(np.abs(hold_error))) if hold_error.size else math.nan,
            "samples": int(hold_error.size),
        },
        **hold_figures(t[holding], truth, towards_wall),
        "max_tilt_deg": float(tilt[truth_horizontal].max()) if truth_horizontal.any() else math.nan,
        "thruster_force_n": _thruster_usage(truth, truth_horizontal),
        "min_tool_clearance_m": float(np.nanmin(truth["tool_clearance_m"])),
        "max_contact_speed_mps": _nanmax(truth["contact_speed_mps"]),
        "mpc_solve_ms": _percentiles(solve),
        "loop_latency_ms": _percentiles(latency),
        "vision_rate_hz": extra.get("vision_rate_hz", math.nan),
        "failsafes": [e for e in events if e.get("kind") == "failsafe"],
        **{k: v for k, v in extra.items() if k != "vision_rate_hz"},
    }
    (run_dir / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=True))
    write_log(run_dir / "log.csv", truth, ticks)
    return summary


def hold_figures(t_hold: np.ndarray, truth: dict, towards_wall) -> dict:
    """During the holds (companion tick times ``t_hold``), from the truth: how far the vehicle
    moved along the wall from where each hold began, its yaw off square to the wall (heading
    less the wall's: the relative yaw of sensors.geometry with the opposite sign), its tilt."""
    n = np.asarray(towards_wall, float)
    along = along_wall(n)
    at = {k: np.interp(t_hold, truth["t_mono"], truth[k]) for k in ("n", "e", "roll", "pitch")}
    yaw = np.interp(t_hold, truth["t_mono"], np.unwrap(truth["yaw"])) if t_hold.size else t_hold
    position = at["n"] * along[0] + at["e"] * along[1]
    starts = np.flatnonzero(np.diff(t_hold, prepend=-math.inf) > 0.5)  # a gap: a new hold
    offset = position - np.repeat(position[starts], np.diff(np.append(starts, t_hold.size)))
    yaw_error = np.degrees(np.remainder(yaw - math.atan2(n[1], n[0]) + math.pi, 2 * math.pi))
    tilt = np.degrees(np.hypot(at["roll"], at["pitch"]))
    yaw_error -= 180.0
    return {
        "along_wall_error_m": _rms_max(offset),
        "hold_yaw_error_deg": {**_rms_max(yaw_error), "p95": _p95(np.abs(yaw_error))},
        "hold_tilt_deg": {"p95": _p95(tilt), "max": float(tilt.max()) if tilt.size else math.nan},
    }


def _p95(values: np.ndarray) -> float:
    return float(np.percentile(values, 95)) if values.size else math.nan


def _thruster_usage(truth: dict, horizontal: np.ndarray) -> dict[str, float]:
    """The thrusters' actual forces (truth f1-f4, N) while the companion flies: RMS and max of
    |F| over the four (NaN where a run has none: tilt propulsion, a firmware's own physics)."""
    forces = np.stack([truth[f"f{i}"] for i in range(1, 5) if f"f{i}" in truth], axis=-1)
    return _rms_max(forces[horizontal][np.isfinite(forces[horizontal])])


def _nanmax(values: np.ndarray) -> float:
    """The largest finite value, NaN when there is none (a firmware's physics has no wall
    contact: its column is empty), without numpy's all-NaN warning."""
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else math.nan


def _rms_max(errors: np.ndarray) -> dict[str, float]:
    if errors.size == 0:
        return {"rms": math.nan, "max": math.nan}
    return {"rms": float(np.sqrt(np.mean(errors**2))), "max": float(np.max(np.abs(errors)))}


def write_log(path: Path, truth: dict, ticks: dict) -> None:
    """One table of the run: every companion tick (sensor data, estimate, mode, reference,
    commands) beside the truth at that instant (`truth_*`: interpolated, modes the latest)."""
    t = ticks["t"]
    columns = dict(ticks)
    latest = np.clip(np.searchsorted(truth["t_mono"], t, side="right") - 1, 0, None)
    for name, values in truth.items():
        if name == "t_mono":
            continue
        if isinstance(values, np.ndarray):
            columns[f"truth_{name}"] = np.interp(t, truth["t_mono"], values)
        else:
            columns[f"truth_{name}"] = [values[i] for i in latest]
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(columns)
        for row in zip(*columns.values(), strict=True):
            writer.writerow("" if isinstance(v, float) and math.isnan(v) else v for v in row)


def in_flight_at(t: np.ndarray, truth: dict, in_flight: np.ndarray) -> np.ndarray:
    return np.interp(t, truth["t_mono"], in_flight.astype(float)) > 0.5


COMPANION_MODES = ("OFFBOARD", "GUIDED_NOGPS")  # PX4's, ArduCopter's: the companion flies


def under_offboard(t: np.ndarray, modes: list[str], handover_s: float = HANDOVER_S):
    """Samples where the companion flies the vehicle: the autopilot in OFFBOARD (ArduCopter
    GUIDED_NOGPS), past the handover_s in which the attitude the autopilot's own controller
    left levels out."""
    keep = np.zeros(len(t), bool)
    since = None
    for i, mode in enumerate(modes):
        since = (since if since is not None else t[i]) if mode in COMPANION_MODES else None
        keep[i] = since is not None and t[i] - since >= handover_s
    return keep


def _holding(t: np.ndarray, auto: np.ndarray, reference: np.ndarray, settle_s: float = 3.0):
    """Ticks of a hold: Auto-horizontal with the distance reference unchanged (within 1 mm)
    for settle_s; moving the reference with the stick is an approach, not a hold."""
    keep = np.zeros(len(t), bool)
    since = None
    for i in range(len(t)):
        steady = auto[i] and np.isfinite(reference[i])
        if steady and i and since is not None and abs(reference[i] - reference[i - 1]) < 1e-3:
            keep[i] = t[i] - since >= settle_s
        else:
            since = t[i] if steady else None
    return keep


def _percentiles(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {"median": math.nan, "p99": math.nan}
    return {"median": float(np.median(values)), "p99": float(np.percentile(values, 99))}
