"""The physics alone in simulated time: scenario + vehicle + a controller callback.

``run_inprocess`` steps the vehicle at its own dt (500 Hz) and calls the controller at the
control rate (50 Hz) with the truth, the transmitter's RC channels and the time; the
commands it returns act until the next call. Each call is one logged row. A controller may
return a third item, a mapping of extra numbers to log (estimates: ``est_*_distance_m`` are
drawn against the truth by sim.plots). A conveyor scenario moves the truth itself, with no
controller. Nothing here reads a clock: it runs as fast as it can and gives the same rows
for the same seed.

The companion's own flights in simulated time (its core against the mock PX4) are
sim.simtime's.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from sensors.config import Config
from sensors.geometry import wrap_angle
from sim.interfaces import RotorCommand, TruthState
from sim.physics.aero import X930_AERO, AeroParams
from sim.physics.vehicle import VehicleSim
from sim.physics.world import World
from sim.pilot import DEFAULT_CHANNELS, REST, to_channels
from sim.scenario import Scenario

Controller = Callable[[TruthState, tuple[int, ...], float], tuple]
IDLE = RotorCommand(0.0, 0.0, 0.0, 0.0)


@dataclass
class RunResult:
    """One run: a column per logged quantity (rows at the control rate), and a summary."""

    scenario: str
    columns: dict[str, np.ndarray]
    summary: dict

    def to_csv(self, path: str | Path) -> None:
        names = list(self.columns)
        with open(path, "w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(names)
            for row in zip(*(self.columns[n] for n in names), strict=True):
                writer.writerow([_cell(v) for v in row])

    def to_json(self, path: str | Path) -> None:
        Path(path).write_text(json.dumps(self.summary, indent=2) + "\n")


def _cell(value) -> str:
    if isinstance(value, float | np.floating):
        return f"{float(value):.6g}"
    return str(value)


def run_inprocess(
    scenario: Scenario,
    config: Config,
    controller: Controller | None,
    *,
    control_rate_hz: float = 50.0,
    dt: float = 0.002,
    on_progress: Callable[[float], None] | None = None,
    aero: AeroParams = X930_AERO,
) -> RunResult:
    """Run a scenario to its end. A conveyor scenario moves the truth itself and only logs
    what the controller (which may be None) returns; a flight needs a controller."""
    if scenario.conveyor is None and controller is None:
        raise ValueError(f"scenario {scenario.name!r} is a flight: it needs a controller")
    steps = round(1.0 / (control_rate_hz * dt))
    if steps < 1 or not math.isclose(steps * dt * control_rate_hz, 1.0, rel_tol=1e-9):
        raise ValueError(f"control period 1/{control_rate_hz} s is not a multiple of dt={dt}")
    sim = VehicleSim(
        config.vehicle,
        scenario.world,
        seed=scenario.seed,
        dt=dt,
        initial_position_ned=scenario.initial_position_ned,
        initial_yaw=scenario.initial_yaw_rad,
        wind=scenario.wind,
        aero=aero,
    )
    log = _Log(scenario.world, config)
    ticks = int(scenario.duration_s * control_rate_hz + 1e-9)
    for k in range(ticks + 1):
        t = k / control_rate_hz
        if scenario.conveyor is not None:
            truth = scenario.conveyor_truth(t, config.vehicle.tool_tip_m)
        else:
            truth = sim.state
        inputs = scenario.pilot.inputs_at(t) if scenario.pilot is not None else REST
        channels = to_channels(inputs, DEFAULT_CHANNELS)
        rotor, thrusters, extra = IDLE, (0.0,) * len(config.vehicle.thrusters), {}
        if controller is not None:
            rotor, thrusters, *rest = controller(truth, channels, t)
            extra = rest[0] if rest else {}
        log.add(truth, inputs, rotor, thrusters, extra)
        if scenario.conveyor is None and k < ticks:
            for _ in range(steps):
                sim.step(rotor, thrusters)
        if on_progress is not None and (k % max(ticks // 100, 1) == 0 or k == ticks):
            on_progress(k / max(ticks, 1))
    columns = log.columns()
    return RunResult(scenario.name, columns, summarise(scenario, columns))


# --- logging ------------------------------------------------------------------------------


class _Log:
    def __init__(self, world: World, config: Config):
        self.wall = world.find("wall")
        self.thruster_names = [t.name for t in config.vehicle.thrusters]
        self.rows: list[dict] = []

    def add(self, truth: TruthState, inputs, rotor: RotorCommand, thrusters, extra) -> None:
        roll, pitch, yaw = truth.attitude_rpy
        row = {
            "t": truth.t,
            **dict(zip(("north", "east", "down"), truth.position_ned, strict=True)),
            **dict(zip(("v_north", "v_east", "v_down"), truth.velocity_ned, strict=True)),
            "roll_deg": math.degrees(roll),
            "pitch_deg": math.degrees(pitch),
            "yaw_deg": math.degrees(yaw),
            "tilt_deg": math.degrees(math.acos(min(1.0, math.cos(roll) * math.cos(pitch)))),
            **dict(zip(("tool_north", "tool_east", "tool_down"), truth.tool_tip_ned, strict=True)),
            "wall_distance_m": math.nan,
            "tool_gap_m": math.nan,
            "relative_yaw_deg": math.nan,
            "contact": int(truth.contact),
            "contact_force_n": truth.contact_force_n,
            "contact_speed_mps": truth.contact_speed_mps,
            "mode": inputs.mode_switch,
            **{f"stick_{s}": getattr(inputs, s) for s in ("roll", "pitch", "throttle", "yaw")},
            "cmd_roll_deg": math.degrees(rotor.roll_rad),
            "cmd_pitch_deg": math.degrees(rotor.pitch_rad),
            "cmd_yaw_deg": math.degrees(rotor.yaw_rad),
            "cmd_thrust_n": rotor.thrust_n,
        }
        forces = truth.thruster_forces_n or (0.0,) * len(self.thruster_names)
        for name, force, command in zip(self.thruster_names, forces, thrusters, strict=True):
            row[f"force_{name}_n"] = force
            row[f"cmd_{name}"] = float(command)
        if self.wall is not None:
            n = self.wall.normal
            row["wall_distance_m"] = self.wall.signed_distance(np.array(truth.position_ned))
            row["tool_gap_m"] = self.wall.signed_distance(np.array(truth.tool_tip_ned))
            row["relative_yaw_deg"] = math.degrees(wrap_angle(yaw - math.atan2(n[1], n[0])))
        row.update({k: float(v) for k, v in extra.items()})
        self.rows.append(row)

    def columns(self) -> dict[str, np.ndarray]:
        names = list(dict.fromkeys(k for row in self.rows for k in row))
        return {n: np.array([row.get(n, math.nan) for row in self.rows]) for n in names}


def summarise(scenario: Scenario, c: Mapping[str, np.ndarray]) -> dict:
    """Figures of a run, JSON-ready."""
    contact = c["contact"].astype(bool)
    touches = int(np.count_nonzero(contact[1:] & ~contact[:-1]) + int(contact[0]))
    speed = np.sqrt(c["v_north"] ** 2 + c["v_east"] ** 2)
    modes = {m: float(np.count_nonzero(c["mode"] == m) / len(c["t"])) for m in set(c["mode"])}
    return {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "duration_s": float(c["t"][-1]),
        "rows": len(c["t"]),
        "max_tilt_deg": float(np.max(c["tilt_deg"])),
        "max_horizontal_speed_mps": float(np.max(speed)),
        "min_wall_distance_m": _nanmin(c["wall_distance_m"]),
        "min_tool_gap_m": _nanmin(c["tool_gap_m"]),
        "touches": touches,
        "max_contact_force_n": float(np.max(c["contact_force_n"])),
        "max_contact_speed_mps": float(np.max(c["contact_speed_mps"])),
        "final_position_ned": [float(c[k][-1]) for k in ("north", "east", "down")],
        "mode_share": modes,
    }


def _nanmin(values: np.ndarray) -> float | None:
    return None if np.all(np.isnan(values)) else float(np.nanmin(values))
