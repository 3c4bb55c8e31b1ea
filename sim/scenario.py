"""Scenarios: a TOML file each (sim/scenarios/), validated on load like the config.

A scenario is a world (the paper's lab, with optional openings in the wall, or an outdoor
airfield), an initial pose, a duration, a seed, and either a pilot (RC keyframes: a flight)
or a conveyor (a forced kinematic trajectory, no flight: the paper's static and conveyor
tests). A file may hold several ``[[variants]]`` that override its tables, each a scenario
by its own name (``static_1m`` .. ``static_3m`` live in static.toml).

Frames: world local NED; the wall is the lab's plane "wall" (north = 0, room south of it).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from companion.config import load_config, read_toml
from sensors.config import DEGREES, REQUIRED, Config, ConfigError, Section, read_settings, setting
from sensors.pozyx import anchors_ned
from sim.interfaces import TruthState
from sim.physics.aero import WindParams
from sim.physics.vehicle import X930
from sim.physics.world import Box, Feature, World, outdoor, paper_lab
from sim.pilot import MODES, STICKS, RcScript

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"
Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class Conveyor:
    """The paper's conveyor belt: the vehicle carried along a straight line towards the wall.

    Distances are perpendicular, wall to body origin (m). The belt runs at direction_rad from
    the wall normal, the vehicle's heading is yaw_rad off facing the wall squarely (clockwise
    of it, so the relative yaw of sensors.geometry is -yaw_rad); lateral_m is the wall
    frame's y. It stands for hold_s, moves at speed_mps, then stands again. start == end is a
    stand.
    """

    start_distance_m: float = setting(REQUIRED, unit="m", positive=True)
    end_distance_m: float = setting(REQUIRED, unit="m", positive=True)
    speed_mps: float = setting(0.0, unit="m/s", min=0.0)
    height_m: float = setting(1.0, unit="m", positive=True)
    lateral_m: float = setting(0.0, unit="m", help="along the wall, + to the right")
    yaw_rad: float = setting(
        0.0, unit="deg", min=-90.0, max=90.0, key="yaw_deg", conversion=DEGREES
    )
    direction_rad: float = setting(
        0.0, unit="deg", min=-60.0, max=60.0, key="direction_deg", conversion=DEGREES
    )
    hold_s: float = setting(0.0, unit="s", min=0.0, help="standing, before and after")

    def truth_at(self, t: float, world: World, tool_tip_m: Vec3) -> TruthState:
        """The kinematic truth at t (s); level, thrusters off, no contact."""
        wall = world.wall()
        n = np.array(wall.normal)
        along = np.array([-n[1], n[0], 0.0])  # horizontal, along the wall
        path = abs(self.start_distance_m - self.end_distance_m) / math.cos(self.direction_rad)
        travelled = min(max(self.speed_mps * (t - self.hold_s), 0.0), path)
        moving = 0.0 < self.speed_mps * (t - self.hold_s) < path
        towards = math.copysign(1.0, self.start_distance_m - self.end_distance_m)
        heading = towards * (
            math.cos(self.direction_rad) * n + math.sin(self.direction_rad) * along
        )
        start = wall.offset * n - self.start_distance_m * n + self.lateral_m * along
        position = start + travelled * heading + np.array([0.0, 0.0, -self.height_m])
        velocity = self.speed_mps * heading if moving else np.zeros(3)
        yaw = math.atan2(n[1], n[0]) + self.yaw_rad
        tool = np.array(tool_tip_m)
        c, s = math.cos(yaw), math.sin(yaw)
        tool_ned = position + np.array(
            [c * tool[0] - s * tool[1], s * tool[0] + c * tool[1], tool[2]]
        )
        return TruthState(
            t=t,
            position_ned=tuple(position.tolist()),
            velocity_ned=tuple(velocity.tolist()),
            attitude_rpy=(0.0, 0.0, yaw),
            rates_frd=(0.0, 0.0, 0.0),
            thruster_forces_n=(),
            tool_tip_ned=tuple(tool_ned.tolist()),
            contact=False,
            contact_force_n=0.0,
            contact_speed_mps=0.0,
        )


GCS_COMMANDS = ("arm", "disarm", "takeoff", "land")
FAULT_KINDS = (
    "rc_lost",  # the transmitter falls silent (no RC_CHANNELS)
    "link_lost",  # the autopilot sends nothing (its link to the companion died)
    "lidar_dead",  # LIDAR `index` stops sending frames
    "lidar_stuck",  # LIDAR `index` repeats the last frame it sent before the fault
    "lidar_noisy",  # LIDAR `index` gets extra Gaussian noise, sigma `magnitude` m
    "lidar_opening",  # LIDAR `index` reads through an opening: `magnitude` m further
    "lidar_port_lost",  # LIDAR `index`'s serial device vanishes, back on the same path at the end
    "lidar_garbage",  # LIDAR `index`: a corrupt and a truncated frame before every good one
    "uwb_outage",  # the Pozyx tag fails every positioning
    "uwb_spikes",  # UWB fixes jump `magnitude` m (random direction) at `rate_hz` on average
    "uwb_bias_step",  # every UWB fix moves `magnitude` m towards the wall
    "uwb_multipath",  # every UWB fix moves `magnitude` m along the wall (signed: + to the right)
    "mode_switch_glitch",  # the mode switch flickers to the other positions (sim.faults)
    "pilot_takeover",  # the autopilot leaves OFFBOARD on its own (the pilot switched)
    "thruster_stuck",  # thruster `index` gives no force whatever its command
    "gust",  # a force of `magnitude` N pushes the vehicle towards the wall
    "companion_sigterm",  # the companion process is told to stop
    "companion_sigkill",  # the companion process is killed outright
)


@dataclass(frozen=True)
class Fault:
    """A fault injected in a SITL run from t (s) for duration_s (inf: to the end)."""

    t: float
    kind: str  # one of FAULT_KINDS
    duration_s: float = math.inf
    index: int = 0  # lidar_* faults: which LIDAR, thruster_stuck: which thruster (config order)
    magnitude: float = 0.0  # m (lidar_noisy, lidar_opening, uwb_*; signed: uwb_multipath), N (gust)
    rate_hz: float = 0.0  # uwb_spikes: mean spikes per second

    def active(self, t: float) -> bool:
        return self.t <= t < self.t + self.duration_s


@dataclass(frozen=True)
class GcsAction:
    """A ground-station command at t (s), sent to the autopilot in a SITL run and to the
    mock PX4 in sim.simtime; run_inprocess has no autopilot and ignores them.
    """

    t: float
    command: str  # one of GCS_COMMANDS
    altitude_m: float = math.nan  # takeoff: the height to climb to


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    source: str
    duration_s: float
    seed: int
    world: World
    wind: WindParams
    initial_position_ned: Vec3
    initial_yaw_rad: float
    pilot: RcScript | None  # a flight ...
    conveyor: Conveyor | None  # ... or a forced trajectory
    actions: tuple[GcsAction, ...] = ()
    faults: tuple[Fault, ...] = ()

    def conveyor_truth(self, t: float, tool_tip_m: Vec3) -> TruthState:
        if self.conveyor is None:
            raise ValueError(f"scenario {self.name!r} is a flight, not a conveyor run")
        return self.conveyor.truth_at(t, self.world, tool_tip_m)


# --- loading ------------------------------------------------------------------------------


def scenario_names() -> list[str]:
    """Every scenario under sim/scenarios/, variants by their own names."""
    names = []
    for path in sorted(SCENARIO_DIR.glob("*.toml")):
        variants = read_toml(path).get("variants")
        if isinstance(variants, list) and variants:
            names += [v.get("name", "?") for v in variants if isinstance(v, dict)]
        else:
            names.append(path.stem)
    return names


def load_scenario(path_or_name: str | Path, config: Config | None = None) -> Scenario:
    """A scenario by file path or by name; ``file.toml::variant`` picks a variant of a file.

    The anchors come from ``config`` (default: sitl_configs/x930.toml). Raises ConfigError
    naming every bad key.
    """
    config = config if config is not None else load_config()
    path, variant = _locate(str(path_or_name))
    data = read_toml(path)
    variants = data.pop("variants", None)
    if variants is not None:
        data, variant = _pick_variant(path, data, variants, variant)
    elif variant is not None:
        raise ConfigError(str(path), [f"has no [[variants]], so no {variant!r}"])
    return _parse(data, str(path), variant or path.stem, config)


def _locate(text: str) -> tuple[Path, str | None]:
    file, _, variant = text.partition("::")
    path = Path(file)
    if path.suffix == ".toml" or path.exists():
        return path, variant or None
    if (SCENARIO_DIR / f"{file}.toml").exists():
        return SCENARIO_DIR / f"{file}.toml", variant or None
    for candidate in sorted(SCENARIO_DIR.glob("*.toml")):
        variants = read_toml(candidate).get("variants") or []
        if any(isinstance(v, dict) and v.get("name") == file for v in variants):
            return candidate, file
    raise ConfigError(file, [f"no such scenario; known: {', '.join(scenario_names())}"])


def _pick_variant(path: Path, data: dict, variants, name: str | None) -> tuple[dict, str]:
    if not isinstance(variants, list) or not all(isinstance(v, dict) for v in variants):
        raise ConfigError(str(path), ["variants: expected an array of tables ([[variants]])"])
    names = [v.get("name") for v in variants]
    if name not in names:
        wanted = "a variant" if name is None else f"variant {name!r}"
        raise ConfigError(str(path), [f"give {wanted} as {path.name}::NAME, one of {names}"])
    merged = copy.deepcopy(data)
    for key, value in variants[names.index(name)].items():
        if key == "name":
            continue
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = {**merged[key], **value}
        else:
            merged[key] = value
    return merged, name


def _parse(data: dict, source: str, name: str, config: Config) -> Scenario:
    problems: list[str] = []
    root = Section(data, "", problems)
    description = root.string("description", "")
    duration = root.number("duration_s", positive=True)
    seed = root.integer("seed", 0, min=0)
    world = _world(root.table("world", optional=True), config)
    wind = _wind(root.table("wind", optional=True))
    initial = root.table("initial", optional=True)
    position = initial.vector("position_ned_m", (-2.5, 0.0, -X930.rest_height_m))
    yaw = math.radians(initial.number("yaw_deg", 0.0, min=-360.0, max=360.0))
    initial.finish()
    if root.has("pilot") == root.has("conveyor"):
        problems.append("needs exactly one of [pilot] (a flight) or [conveyor] (a forced run)")
    pilot = _pilot(root.table("pilot")) if root.has("pilot") else None
    conveyor = _conveyor(root.table("conveyor")) if root.has("conveyor") else None
    actions = _actions(root.tables("actions"))
    faults = tuple(_read_fault(f, config) for f in root.tables("faults"))
    if conveyor is not None and world.find("wall") is None:
        problems.append("[conveyor]: needs a world with a wall (kind = 'paper_lab')")
    elif conveyor is not None:
        nearest = min(conveyor.start_distance_m, conveyor.end_distance_m)
        if nearest <= config.vehicle.tool_tip_m[0]:
            problems.append(
                f"[conveyor]: {nearest} m from the wall puts the tool "
                f"({config.vehicle.tool_tip_m[0]} m long) into it"
            )
    root.finish()
    if problems:
        raise ConfigError(source, problems)
    return Scenario(
        name=name,
        description=description,
        source=source,
        duration_s=duration,
        seed=seed,
        world=world,
        wind=wind,
        initial_position_ned=position,
        initial_yaw_rad=yaw,
        pilot=pilot,
        conveyor=conveyor,
        actions=actions,
        faults=faults,
    )


def _actions(sections: list[Section]) -> tuple[GcsAction, ...]:
    actions: list[GcsAction] = []
    for a in sections:
        t = a.number("t", min=0.0)
        if actions and t < actions[-1].t:
            a.fail("t", f"must not be earlier than the action before ({actions[-1].t} s)")
        command = a.string("command", choices=GCS_COMMANDS)
        altitude = math.nan
        if command == "takeoff":
            altitude = a.number("altitude_m", positive=True)
        a.finish()
        actions.append(GcsAction(t, command, altitude))
    return tuple(actions)


def _read_fault(s: Section, config: Config) -> Fault:
    t = s.number("t", min=0.0)
    kind = s.string("kind", choices=FAULT_KINDS)
    fault = Fault(
        t=t,
        kind=kind,
        duration_s=s.number("duration_s", positive=True) if s.has("duration_s") else math.inf,
        index=s.integer("index", 0, min=0),
        # a multipath displacement goes either way along the wall; the others are sizes
        magnitude=s.number("magnitude", 0.0, min=None if kind == "uwb_multipath" else 0.0),
        rate_hz=s.number("rate_hz", 0.0, min=0.0),
    )
    things = "thruster" if fault.kind == "thruster_stuck" else "LIDAR"
    count = len(config.vehicle.thrusters) if things == "thruster" else len(config.lidars)
    if fault.index >= count:
        s.fail("index", f"expected a {things} index below {count}, got {fault.index}")
    s.finish()
    return fault


def _world(s: Section, config: Config) -> World:
    kind = s.string("kind", "paper_lab", choices=("paper_lab", "outdoor"))
    holes = []
    for h in s.tables("holes"):
        holes.append(Box(h.vector("lo"), h.vector("hi")))
        h.finish()
    east = s.vector("wall_east_m", [-2.0, 2.0], n=2)
    if not east[0] < east[1]:
        s.fail("wall_east_m", f"expected [lo, hi] with lo < hi, got {list(east)!r}")
    features = []
    for key, sign in (("pillars", 1.0), ("recesses", -1.0)):
        for f in s.tables(key):
            depth = f.number("depth_m", positive=True)
            features.append(Feature(f.vector("east_m", n=2), sign * depth))
            f.finish()
    s.finish()
    if kind == "outdoor":
        return outdoor()
    anchors = tuple(tuple(a.tolist()) for a in anchors_ned(config.uwb).values())
    return paper_lab(
        wall_holes=tuple(holes), anchors_ned=anchors, wall_east_m=east, features=tuple(features)
    )


def _wind(s: Section) -> WindParams:
    wind = read_settings(s, WindParams)
    s.finish()
    return wind


def _pilot(s: Section) -> RcScript | None:
    interpolation = s.string("interpolation", "linear", choices=("linear", "hold"))
    keyframes = []
    for k in s.tables("keyframes", min_count=1):
        t = k.number("t", min=0.0)
        if keyframes and t <= keyframes[-1][0]:
            k.fail("t", f"must be later than the keyframe before ({keyframes[-1][0]} s)")
        values: dict[str, float | str] = {}
        if k.has("mode_switch"):
            values["mode_switch"] = k.string("mode_switch", choices=MODES)
        for stick in STICKS:
            if k.has(stick):
                values[stick] = k.number(stick, min=0.0 if stick == "throttle" else -1.0, max=1.0)
        k.finish()
        keyframes.append((t, values))
    s.finish()
    if s.problems or not keyframes:
        return None
    return RcScript(keyframes, interpolation=interpolation)


def _conveyor(s: Section) -> Conveyor:
    conveyor = read_settings(s, Conveyor)
    s.finish()
    return conveyor
