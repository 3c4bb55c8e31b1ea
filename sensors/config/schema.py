"""The configuration's core sections, [vehicle], [[lidars]] and [uwb], as frozen dataclasses.

Units in files are SI unless the key says otherwise (``_deg``, ``_mm``); the dataclasses hold
SI. Plain data, so the functional core takes them as arguments without doing any I/O itself.
``Config`` holds these three, the vehicle and its sensors that the estimator, the MPC's model
and the simulator take; the shell (companion/config.py) reads the whole file into its
subclass with every other section's settings beside them.
"""

from __future__ import annotations

from dataclasses import dataclass

from sensors.config.section import Section
from sensors.config.setting import REQUIRED, read_settings, setting

Vec3 = tuple[float, float, float]


MODELS = ("tfmini", "tfmini-s", "tfmini-plus")  # their invalid-reading codes differ


@dataclass(frozen=True)
class LidarMount:
    """One single-point LIDAR. position_m and direction are in body FRD; direction is unit."""

    name: str = setting(REQUIRED, help="its name in logs")
    position_m: Vec3 = setting(REQUIRED, unit="m", help="body FRD")
    direction: Vec3 = setting(REQUIRED, normalise=True, help="its beam, body FRD")
    port: str = setting(REQUIRED, help="the UART")
    baudrate: int = setting(115200, min=1200, help="the UART's")
    model: str = setting("tfmini", choices=MODELS, help="their invalid-reading codes differ")


@dataclass(frozen=True)
class Thruster:
    """A bidirectional horizontal thruster. position_m and axis in body FRD (axis unit, z = 0).

    Positive force pushes the vehicle along +axis. Reverse thrust is weaker than forward on a
    real propeller, hence two bounds.
    """

    name: str = setting(REQUIRED, help="its name in logs")
    position_m: Vec3 = setting(REQUIRED, unit="m", help="body FRD")
    axis: Vec3 = setting(REQUIRED, normalise=True, help="which way positive thrust pushes")
    max_forward_n: float = setting(REQUIRED, unit="N", positive=True, help="push along +axis")
    max_reverse_n: float = setting(
        REQUIRED, unit="N", positive=True, help="a propeller pushes less in reverse"
    )
    time_constant_s: float = setting(REQUIRED, unit="s", min=0.0, help="first-order lag")
    max_rate_n_per_s: float = setting(REQUIRED, unit="N/s", positive=True, help="slew limit")


@dataclass(frozen=True, kw_only=True)
class Vehicle:
    """Rigid-body numbers shared by the simulator (truth) and the MPC (its model)."""

    name: str = setting("vehicle", help="free text")
    mass_kg: float = setting(REQUIRED, unit="kg", positive=True, help="take-off mass")
    drag_linear_n_s_per_m: tuple[float, float] = setting(
        REQUIRED, unit="N s/m", help="body x, y: c in c v + q |v| v"
    )
    drag_quadratic_n_s2_per_m2: tuple[float, float] = setting(
        REQUIRED, unit="N s^2/m^2", help="body x, y: q in c v + q |v| v"
    )
    tool_tip_m: Vec3 = setting(
        REQUIRED, unit="m", help="the probe's tip, body FRD (the paper: 0.80 m ahead)"
    )
    propulsion: str = setting(
        "thrusters",
        choices=("thrusters", "tilt"),
        help="the paper's side thrusters, or none: the horizontal force as roll/pitch setpoints",
    )
    thrusters: tuple[Thruster, ...]  # [[vehicle.thrusters]]


@dataclass(frozen=True)
class UwbAnchor:
    id: int = setting(REQUIRED, min=0, help="the anchor's Pozyx network id")
    position_mm: Vec3 = setting(
        REQUIRED, unit="mm", help="Pozyx frame (x, y horizontal, z up): the survey"
    )


@dataclass(frozen=True, kw_only=True)
class Uwb:
    """The Pozyx tag and the anchor survey that ties the Pozyx frame to world NED.

    p_ned = origin + R(heading) * (x, y, -z)/1000 with the Pozyx x axis pointing at
    frame_heading_deg (clockwise from north) and its y axis 90 degrees anticlockwise of it.
    """

    port: str = setting(REQUIRED, help="the tag's USB serial port")
    baudrate: int = setting(115200, min=1200, help="the serial port's")
    mode: str = setting(
        "position",
        choices=("position", "ranges"),
        help="the tag's own solution, or two-way ranges and our robust multilateration",
    )
    rate_hz: float = setting(25.0, unit="Hz", positive=True, help="polling rate")
    tag_offset_m: Vec3 = setting((0.0, 0.0, 0.0), unit="m", help="the tag, body FRD")
    frame_origin_ned_m: Vec3 = setting(
        (0.0, 0.0, 0.0), unit="m", help="the Pozyx frame's origin in world NED"
    )
    frame_heading_deg: float = setting(
        0.0,
        unit="deg",
        min=-360.0,
        max=360.0,
        help="the Pozyx x axis, clockwise from north (y 90 deg anticlockwise of it, z up)",
    )
    anchors: tuple[UwbAnchor, ...]  # [[uwb.anchors]]


@dataclass(frozen=True)
class Config:
    """The vehicle and its sensors: the sections every part of the core may take."""

    source: str
    vehicle: Vehicle
    lidars: tuple[LidarMount, ...]
    uwb: Uwb


def read_vehicle(s: Section) -> Vehicle:
    """Validate a [vehicle] table (its thrusters too); problems go to the section's list."""
    thrusters = tuple(_read_all(s.tables("thrusters"), Thruster))
    vehicle = read_settings(s, Vehicle, thrusters=thrusters)
    if vehicle.propulsion == "thrusters" and len(thrusters) < 3:
        s.fail("thrusters", f"propulsion = 'thrusters' needs at least 3, got {len(thrusters)}")
    s.finish()
    return vehicle


def read_lidars(sections: list[Section]) -> tuple[LidarMount, ...]:
    """Validate the [[lidars]] tables; problems go to their list."""
    return tuple(_read_all(sections, LidarMount))


def read_uwb(s: Section) -> Uwb:
    """Validate a [uwb] table (its anchors too); problems go to the section's list."""
    anchors = tuple(_read_all(s.tables("anchors", min_count=3), UwbAnchor))
    if len({a.id for a in anchors}) != len(anchors):
        s.fail("anchors", "anchor ids must be unique")
    uwb = read_settings(s, Uwb, anchors=anchors)
    s.finish()
    return uwb


def _read_all(sections: list[Section], cls: type) -> list:
    items = []
    for section in sections:
        items.append(read_settings(section, cls))
        section.finish()
    return items
