"""The in-process closed loop: scenario + vehicle + a controller callback, in simulated time.

``run_inprocess`` steps the vehicle at its own dt (500 Hz) and calls the controller at the
control rate (50 Hz) with the truth, the transmitter's RC channels and the time; the
commands it returns act until the next call. Each call is one logged row. A controller may
return a third item, a mapping of extra numbers to log (estimates: ``est_*_distance_m`` are
drawn against the truth by sim.plots). Nothing here reads a clock: it runs as fast as it can
and gives the same rows for the same seed.

``ReferenceController`` is a stand-in for autopilot + companion that flies every scenario
from the truth, with the paper's three modes (section 4.3):
- manual: PX4 position-mode-like, sticks = velocity (3 m/s full), by tilting;
- manual_horizontal: sticks = thruster force (full stick = full thrust), level;
- auto_horizontal: level; the pitch stick moves the distance-to-wall setpoint (0.5 m/s),
  roll moves sideways (0.5 m/s), yaw faces the wall.
In every mode the throttle is a climb rate (centre holds altitude), yaw a yaw rate, and
centred sticks hold position.
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from flight_modes.settings import parse_flight_modes
from mpc.settings import load_settings as load_mpc_settings
from sensors.config import Config
from sensors.geometry import GRAVITY_MPS2, wrap_angle
from sim.interfaces import RotorCommand, TruthState
from sim.physics.aero import X930_AERO, AeroParams
from sim.physics.vehicle import X930, VehicleSim, force_to_command
from sim.physics.world import World, along_wall
from sim.pilot import DEFAULT_CHANNELS, REST, ChannelMap, from_channels, to_channels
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


# --- the reference controller -------------------------------------------------------------


def _deadband(stick: float, width: float = 0.05) -> float:
    return 0.0 if abs(stick) < width else stick


class ReferenceController:
    """Flies the scenarios from the truth (module doc). Call as controller(truth, rc, t)."""

    max_speed_mps = 3.0
    max_climb_mps = 1.5
    land_speed_mps = 0.5  # below 1 m, as PX4's MPC_LAND_SPEED
    max_yaw_rate = math.radians(45)
    max_tilt = math.radians(30)
    approach_rate_mps = 0.5
    max_accel = 1.0  # m/s^2: slew of the velocity setpoint
    approach_accel = 0.5  # m/s^2: slew of the auto_horizontal setpoint rates
    position_gain = 0.8  # 1/s: position error -> velocity
    velocity_gain = 3.0  # 1/s: velocity error -> acceleration
    height_gain = 2.0
    climb_gain = 3.0

    def __init__(self, config: Config, world: World, channel_map: ChannelMap = DEFAULT_CHANNELS):
        self.vehicle = config.vehicle
        modes = parse_flight_modes(config, load_mpc_settings(config)).modes
        self.closest_hold_m = modes.min_hold_m
        self.wall = world.find("wall")
        self.floors = [p for p in world.planes if p.normal[2] > 0.7]
        self.channel_map = channel_map
        axes = np.array([t.axis for t in self.vehicle.thrusters])
        positions = np.array([t.position_m for t in self.vehicle.thrusters])
        yaw_arms = positions[:, 0] * axes[:, 1] - positions[:, 1] * axes[:, 0]
        self.allocation = np.linalg.pinv(np.vstack([axes[:, 0], axes[:, 1], yaw_arms]))
        self.last_t: float | None = None
        self.down_sp = self.yaw_sp = 0.0
        self.hold: np.ndarray | None = None  # horizontal position being held (NED)
        self.velocity_sp = np.zeros(2)  # NE
        self.wall_sp: np.ndarray | None = None  # auto: (distance to the wall, along it)
        self.wall_rate = np.zeros(2)
        self.accel_ff = np.zeros(2)  # NE: the auto setpoint's own acceleration

    def __call__(self, truth: TruthState, rc_channels: Sequence[int], t: float):
        dt = 0.0 if self.last_t is None else t - self.last_t
        if self.last_t is None:
            self.down_sp, self.yaw_sp = truth.position_ned[2], truth.attitude_rpy[2]
        self.last_t = t
        sticks = from_channels(rc_channels, self.channel_map)
        p, v = np.array(truth.position_ned), np.array(truth.velocity_ned)
        climb = self.max_climb_mps * _deadband((sticks.throttle - 0.5) / 0.5, 0.2)
        if self._height(p) < 1.0:
            climb = max(climb, -self.land_speed_mps)
        if self._height(p) < X930.rest_height_m + 0.03 and climb <= 0:
            self.down_sp, self.yaw_sp, self.hold = p[2], truth.attitude_rpy[2], p[:2].copy()
            self.velocity_sp, self.wall_sp = np.zeros(2), None
            return IDLE, (0.0,) * len(self.vehicle.thrusters), {}
        thrust = self._thrust(truth, p, v, climb, dt)
        yaw = truth.attitude_rpy[2]
        auto = sticks.mode_switch == "auto_horizontal" and self.wall is not None
        if auto:
            self.yaw_sp = math.atan2(self.wall.normal[1], self.wall.normal[0])
        else:
            self.yaw_sp = wrap_angle(self.yaw_sp + self.max_yaw_rate * _deadband(sticks.yaw) * dt)
        velocity_sp, force_sp = self._horizontal(sticks, p, v, yaw, auto, dt)
        tilt = sticks.mode_switch == "manual" or self.vehicle.propulsion == "tilt"
        extra = {} if self.wall_sp is None else {"sp_wall_distance_m": float(self.wall_sp[0])}
        off = (0.0,) * len(self.vehicle.thrusters)
        if tilt:
            return self._tilt_command(self._accel(velocity_sp, v, yaw), thrust), off, extra
        if force_sp is not None:
            body_force = force_sp * self._max_force()
        else:
            body_force = self.vehicle.mass_kg * self._accel(velocity_sp, v, yaw)
        level = RotorCommand(0.0, 0.0, self.yaw_sp, thrust)
        return level, self._thruster_commands(body_force), extra

    # vertical ---------------------------------------------------------------------------

    def _height(self, p: np.ndarray) -> float:
        """Of the centre of mass above the floor (m)."""
        return min((f.signed_distance(p) for f in self.floors), default=math.inf)

    def _thrust(self, truth: TruthState, p, v, climb: float, dt: float) -> float:
        self.down_sp = float(np.clip(self.down_sp - climb * dt, p[2] - 1.0, p[2] + 1.0))
        accel_down = self.height_gain * (self.down_sp - p[2]) + self.climb_gain * (-climb - v[2])
        roll, pitch, _ = truth.attitude_rpy
        tilt = max(math.cos(roll) * math.cos(pitch), 0.5)
        mass = self.vehicle.mass_kg
        return float(
            np.clip(mass * (GRAVITY_MPS2 - accel_down) / tilt, 0.0, 2 * mass * GRAVITY_MPS2)
        )

    # horizontal ---------------------------------------------------------------------------

    def _horizontal(self, sticks, p, v, yaw, auto: bool, dt: float):
        """(velocity setpoint NE, None), or (None, body x, y force fraction) for direct thrust."""
        forward, right = _deadband(sticks.pitch), _deadband(sticks.roll)
        if auto:
            return self._auto(forward, right, p, dt), None
        self.wall_sp, self.accel_ff = None, np.zeros(2)
        direct = (
            sticks.mode_switch == "manual_horizontal" and self.vehicle.propulsion == "thrusters"
        )
        if forward or right:
            self.hold = None
            if direct:
                self.velocity_sp = v[:2].copy()
                return None, np.array([forward, right])
            c, s = math.cos(yaw), math.sin(yaw)
            target = self.max_speed_mps * np.array(
                [c * forward - s * right, s * forward + c * right]
            )
        elif self.hold is None:  # sticks released: brake, then hold where it stopped
            target = np.zeros(2)
            if np.linalg.norm(self.velocity_sp) < 0.05:
                self.hold = p[:2].copy()
        else:
            target = self.position_gain * (self.hold - p[:2])
        change = target - self.velocity_sp
        step = self.max_accel * dt
        norm = float(np.linalg.norm(change))
        self.velocity_sp = self.velocity_sp + (change if norm <= step else change * step / norm)
        return self.velocity_sp, None

    def _auto(self, forward: float, right: float, p, dt: float) -> np.ndarray:
        """Velocity (NE) towards a (distance to the wall, position along it) setpoint that the
        sticks move at up to approach_rate, with rates slewed by approach_accel."""
        n = np.array(self.wall.normal[:2])
        along = along_wall(self.wall.normal)[:2]
        here = np.array([self.wall.signed_distance(p), p[:2] @ along])
        if self.wall_sp is None:
            self.wall_sp, self.wall_rate = here, np.zeros(2)
        target = self.approach_rate_mps * np.array([-forward, right])
        # Never faster towards the wall than stops the setpoint at the floor at approach_accel.
        room = max(self.wall_sp[0] - self.closest_hold_m, 0.0)
        target[0] = max(target[0], -math.sqrt(2.0 * self.approach_accel * room))
        step = self.approach_accel * dt
        change = np.clip(target - self.wall_rate, -step, step)
        self.wall_rate = self.wall_rate + change
        self.accel_ff = (-change[0] * n + change[1] * along) / dt if dt > 0 else np.zeros(2)
        self.wall_sp = self.wall_sp + self.wall_rate * dt
        if self.wall_sp[0] <= self.closest_hold_m:  # the companion's floor, as its modes have it
            self.wall_sp[0], self.wall_rate[0] = self.closest_hold_m, max(self.wall_rate[0], 0.0)
        rate = self.wall_rate + self.position_gain * (self.wall_sp - here)
        self.hold = None
        self.velocity_sp = -rate[0] * n + rate[1] * along  # distance falls moving along n
        return self.velocity_sp

    def _accel(self, velocity_sp: np.ndarray, v: np.ndarray, yaw: float) -> np.ndarray:
        """Body-frame (x, y) acceleration: P on velocity plus the drag at the setpoint."""
        c, s = math.cos(yaw), math.sin(yaw)
        to_body = np.array([[c, s], [-s, c]])
        v_sp_body = to_body @ velocity_sp
        drag = np.array(self.vehicle.drag_linear_n_s_per_m) * v_sp_body + np.array(
            self.vehicle.drag_quadratic_n_s2_per_m2
        ) * v_sp_body * np.abs(v_sp_body)
        accel = self.velocity_gain * (velocity_sp - v[:2]) + self.accel_ff
        return to_body @ accel + drag / self.vehicle.mass_kg

    def _tilt_command(self, accel_body: np.ndarray, thrust: float) -> RotorCommand:
        pitch = float(
            np.clip(-math.atan2(accel_body[0], GRAVITY_MPS2), -self.max_tilt, self.max_tilt)
        )
        roll = float(
            np.clip(math.atan2(accel_body[1], GRAVITY_MPS2), -self.max_tilt, self.max_tilt)
        )
        return RotorCommand(roll, pitch, self.yaw_sp, thrust)

    def _max_force(self) -> np.ndarray:
        """Full-stick force along body x and y: the forward maxima of the thrusters on each."""
        axes = np.array([t.axis for t in self.vehicle.thrusters])
        peaks = np.array([t.max_forward_n for t in self.vehicle.thrusters])
        return np.abs(axes[:, :2]).T @ peaks

    def _thruster_commands(self, body_force: np.ndarray) -> tuple[float, ...]:
        forces = self.allocation @ np.array([body_force[0], body_force[1], 0.0])
        bounds = [
            t.max_forward_n if f >= 0 else t.max_reverse_n
            for t, f in zip(self.vehicle.thrusters, forces, strict=True)
        ]
        scale = min([1.0] + [b / abs(f) for b, f in zip(bounds, forces, strict=True) if abs(f) > b])
        return tuple(
            force_to_command(float(f) * scale, t, X930.thrust_curve_exponent)
            for t, f in zip(self.vehicle.thrusters, forces, strict=True)
        )
