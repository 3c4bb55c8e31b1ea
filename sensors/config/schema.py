"""The configuration's core sections, [vehicle], [[lidars]] and [uwb], as frozen dataclasses.

Units in files are SI unless the key says otherwise (``_deg``, ``_mm``); the dataclasses hold
SI. Plain data, so the functional core takes them as arguments without doing any I/O itself.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from sensors.config.section import ConfigError, Section

Vec3 = tuple[float, float, float]


@dataclass(frozen=True)
class LidarMount:
    """One single-point LIDAR. position_m and direction are in body FRD; direction is unit."""

    name: str
    position_m: Vec3
    direction: Vec3
    port: str
    baudrate: int = 115200
    model: str = "tfmini"  # tfmini | tfmini-s | tfmini-plus


@dataclass(frozen=True)
class Thruster:
    """A bidirectional horizontal thruster. position_m and axis in body FRD (axis unit, z = 0).

    Positive force pushes the vehicle along +axis. Reverse thrust is weaker than forward on a
    real propeller, hence two bounds.
    """

    name: str
    position_m: Vec3
    axis: Vec3
    max_forward_n: float
    max_reverse_n: float
    time_constant_s: float
    max_rate_n_per_s: float


@dataclass(frozen=True)
class Vehicle:
    """Rigid-body numbers shared by the simulator (truth) and the MPC (its model)."""

    name: str
    mass_kg: float
    drag_linear_n_s_per_m: tuple[float, float]  # body x, y
    drag_quadratic_n_s2_per_m2: tuple[float, float]  # body x, y
    tool_tip_m: Vec3  # body FRD
    propulsion: str  # "thrusters" | "tilt"
    thrusters: tuple[Thruster, ...]


@dataclass(frozen=True)
class UwbAnchor:
    id: int
    position_mm: Vec3  # Pozyx frame (x, y horizontal, z up), millimetres: the survey


@dataclass(frozen=True)
class Uwb:
    """The Pozyx tag and the anchor survey that ties the Pozyx frame to world NED.

    p_ned = origin + R(heading) * (x, y, -z)/1000 with the Pozyx x axis pointing at
    frame_heading_deg (clockwise from north) and its y axis 90 degrees anticlockwise of it.
    """

    port: str
    baudrate: int
    mode: str  # "position" (the tag's own solution) | "ranges" (our multilateration)
    rate_hz: float
    tag_offset_m: Vec3  # body FRD
    frame_origin_ned_m: Vec3
    frame_heading_deg: float
    anchors: tuple[UwbAnchor, ...]


@dataclass(frozen=True)
class Config:
    source: str
    vehicle: Vehicle
    lidars: tuple[LidarMount, ...]
    uwb: Uwb
    extra: dict = field(default_factory=dict)  # sections owned by later stages, read raw


def _thruster(t: Section) -> Thruster:
    return Thruster(
        name=t.string("name"),
        position_m=t.vector("position_m"),
        axis=t.vector("axis", unit=True),
        max_forward_n=t.number("max_forward_n", positive=True),
        max_reverse_n=t.number("max_reverse_n", positive=True),
        time_constant_s=t.number("time_constant_s", min=0.0),
        max_rate_n_per_s=t.number("max_rate_n_per_s", positive=True),
    )


def _vehicle(s: Section) -> Vehicle:
    thrusters = tuple(_read_all(s.tables("thrusters"), _thruster))
    propulsion = s.string("propulsion", "thrusters", choices=("thrusters", "tilt"))
    if propulsion == "thrusters" and len(thrusters) < 3:
        s.fail("thrusters", f"propulsion = 'thrusters' needs at least 3, got {len(thrusters)}")
    return Vehicle(
        name=s.string("name", "vehicle"),
        mass_kg=s.number("mass_kg", positive=True),
        drag_linear_n_s_per_m=s.vector("drag_linear_n_s_per_m", n=2),
        drag_quadratic_n_s2_per_m2=s.vector("drag_quadratic_n_s2_per_m2", n=2),
        tool_tip_m=s.vector("tool_tip_m"),
        propulsion=propulsion,
        thrusters=thrusters,
    )


def _lidar(s: Section) -> LidarMount:
    return LidarMount(
        name=s.string("name"),
        position_m=s.vector("position_m"),
        direction=s.vector("direction", unit=True),
        port=s.string("port"),
        baudrate=s.integer("baudrate", 115200, min=1200),
        model=s.string("model", "tfmini", choices=("tfmini", "tfmini-s", "tfmini-plus")),
    )


def _anchor(s: Section) -> UwbAnchor:
    return UwbAnchor(id=s.integer("id", min=0), position_mm=s.vector("position_mm"))


def _uwb(s: Section) -> Uwb:
    anchors = tuple(_read_all(s.tables("anchors", min_count=3), _anchor))
    if len({a.id for a in anchors}) != len(anchors):
        s.fail("anchors", "anchor ids must be unique")
    return Uwb(
        port=s.string("port"),
        baudrate=s.integer("baudrate", 115200, min=1200),
        mode=s.string("mode", "position", choices=("position", "ranges")),
        rate_hz=s.number("rate_hz", 25.0, positive=True),
        tag_offset_m=s.vector("tag_offset_m", (0.0, 0.0, 0.0)),
        frame_origin_ned_m=s.vector("frame_origin_ned_m", (0.0, 0.0, 0.0)),
        frame_heading_deg=s.number("frame_heading_deg", 0.0, min=-360.0, max=360.0),
        anchors=anchors,
    )


def _read_all(sections: list[Section], parse):
    items = []
    for section in sections:
        items.append(parse(section))
        section.finish()
    return items


# Sections parsed here; others (estimator, mpc, modes, link, ...) are kept raw in Config.extra
# for the stage that owns them, which validates them with its own Section reader.
KNOWN_EXTRA_SECTIONS = ("estimator", "mpc", "modes", "link", "thruster_output", "log")


def parse_config(data: dict, source: str = "<config>") -> Config:
    """Validate a parsed TOML document. Raises ConfigError listing every problem."""
    problems: list[str] = []
    root = Section(data, "", problems)
    vehicle_section = root.table("vehicle")
    lidar_sections = root.tables("lidars", min_count=3)
    uwb_section = root.table("uwb")
    config = Config(
        source=source,
        vehicle=_read_all([vehicle_section], _vehicle)[0],
        lidars=tuple(_read_all(lidar_sections, _lidar)),
        uwb=_read_all([uwb_section], _uwb)[0],
        extra={k: root.table(k, optional=True).data for k in KNOWN_EXTRA_SECTIONS},
    )
    for key in data:
        if key not in root._read:
            problems.append(f"[{key}]: unknown section")
    if problems:
        raise ConfigError(source, problems)
    return config
