"""`python -m bench.tilt_hold [--out DIR]`: the tilt hold of issue 12 against the mock PX4.

The companion's core (propulsion = "tilt") flies sim/scenarios/hold_1m_tilt.toml against the
mock PX4, whose attitude response and attitude-estimate error are those identified on the
real PX4 SIH (bench/px4_attitude_steps.py), in simulated time (sim.simtime): the figures do
not depend on the host's load. Figures over the hold (from 3 s after the distance target
settles to the end): the true distance error (RMS, max), the true tilt (p95, max), the share
of ticks whose tilt setpoint is at its limit, the true yaw off square to the wall.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import tomllib
from pathlib import Path

import numpy as np

from companion.config import DEFAULT_CONFIG, dump_toml, load_config
from sim.scenario import load_scenario
from sim.simtime import run_simtime

SCENARIO = "hold_1m_tilt"
SETTLE_S = 3.0  # after the distance target stops moving


def tilt_config(path: Path, base: Path = DEFAULT_CONFIG) -> Path:
    """The vehicle configuration with propulsion = "tilt", written to path."""
    data = tomllib.loads(Path(base).read_text())
    data["vehicle"]["propulsion"] = "tilt"
    path.write_text(dump_toml(data))
    return path


def hold_figures(run, scenario, max_tilt_rad: float) -> dict:
    """The hold's figures (see the module docstring) from a sim.simtime run."""
    rows = run.rows
    t = np.array([r["t"] for r in rows])
    ref = np.array([r["ref_distance_m"] if r["ref_distance_m"] is not None else np.nan
                    for r in rows], float)  # fmt: skip
    holding = np.array([r["mode"] == "auto_horizontal" for r in rows]) & np.isfinite(ref)
    moving = np.flatnonzero(np.abs(np.diff(np.where(holding, ref, np.nan))) > 1e-6)
    settled_t = (t[moving[-1] + 1] if len(moving) else t[np.argmax(holding)]) + SETTLE_S
    hold = holding & (t >= settled_t)
    if not hold.any():
        return {"hold_s": 0.0, "modes": sorted({r["mode"] for r in rows})}
    wall = scenario.world.wall()
    n = np.asarray(wall.normal, float)
    distance = np.array([wall.signed_distance(np.array(r["position_ned"])) for r in rows])
    error = (distance - ref)[hold]
    rpy = np.array([r["attitude_rpy"] for r in rows])
    tilt = np.degrees(np.arccos(np.cos(rpy[:, 0]) * np.cos(rpy[:, 1])))[hold]
    sp = np.array([r["setpoint"] for r in rows])
    sp_tilt = np.arccos(np.cos(sp[:, 0]) * np.cos(sp[:, 1]))[hold]
    square = math.atan2(n[1], n[0])
    yaw_error = np.degrees(np.angle(np.exp(1j * (rpy[hold, 2] - square))))
    along = np.array([r["position_ned"] for r in rows])[hold] @ np.array([-n[1], n[0], 0.0])
    return {
        "hold_s": float(t[hold][-1] - t[hold][0]),
        "hold_distance_m": float(np.median(ref[hold])),
        "distance_error_rms_m": float(np.sqrt(np.mean(error**2))),
        "distance_error_max_m": float(np.max(np.abs(error))),
        "tilt_p95_deg": float(np.percentile(tilt, 95)),
        "tilt_max_deg": float(np.max(tilt)),
        "tilt_setpoint_at_limit_fraction": float(np.mean(sp_tilt >= max_tilt_rad - 1e-3)),
        "tilt_setpoint_max_deg": float(np.degrees(np.max(sp_tilt))),
        "yaw_off_square_max_deg": float(np.max(np.abs(yaw_error))),
        "yaw_off_square_mean_deg": float(np.mean(yaw_error)),
        "along_wall_drift_m": float(np.max(along) - np.min(along)),
        "modes": list(dict.fromkeys(r["mode"] for r in rows)),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.tilt_hold",
                                     description=__doc__.splitlines()[0])  # fmt: skip
    parser.add_argument("--out", type=Path, default=Path("."))
    parser.add_argument("--json", type=Path, help="write the figures here (nwps bench)")
    parser.add_argument("--config", type=Path, default=DEFAULT_CONFIG)
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    config = load_config(tilt_config(args.out / "tilt.toml", args.config))
    scenario = load_scenario(SCENARIO, config)
    run = run_simtime(scenario, config)
    figures = hold_figures(run, scenario, config.modes.max_tilt_rad)
    figures["command"] = "python -m bench.tilt_hold --out " + str(args.out)
    text = json.dumps(figures, indent=2)
    (args.json or args.out / "tilt_hold.json").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
