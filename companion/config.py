"""Configuration: TOML files validated on load into frozen dataclasses.

Every problem in a file is collected and reported at once, each naming its key
(``[vehicle].mass_kg: expected a number > 0, got -1``); nothing raises a traceback at a user.
Units in files are SI unless the key says otherwise (``_deg``, ``_mm``); the dataclasses hold SI.

The dataclasses are plain data, so the functional core (sensors/, mpc/, sim/) may take them
as arguments without doing any I/O itself.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "sitl_configs" / "x930.toml"

Vec3 = tuple[float, float, float]


class ConfigError(Exception):
    """A configuration file is wrong; ``str()`` lists every problem, one per line."""

    def __init__(self, source: str, problems: list[str]):
        self.source = source
        self.problems = problems
        super().__init__("\n".join(f"{source}: {p}" for p in problems))


_MISSING = object()


class Section:
    """A TOML table being read; problems are appended to a list shared by the whole file."""

    def __init__(self, data: Any, name: str, problems: list[str]):
        self.name = name
        self.problems = problems
        if not isinstance(data, dict):
            self.fail("", f"expected a table, got {data!r}")
            data = {}
        self.data = data
        self._read: set[str] = set()

    def _key(self, key: str) -> str:
        if not self.name:
            return key
        return f"[{self.name}].{key}" if key else f"[{self.name}]"

    def fail(self, key: str, message: str) -> None:
        self.problems.append(f"{self._key(key)}: {message}")

    def _get(self, key: str, default: Any) -> Any:
        self._read.add(key)
        if key in self.data:
            return self.data[key]
        if default is _MISSING:
            self.fail(key, "missing")
        return default

    def has(self, key: str) -> bool:
        return key in self.data

    def number(
        self,
        key: str,
        default: Any = _MISSING,
        *,
        min: float | None = None,
        max: float | None = None,
        positive: bool = False,
    ) -> float:
        value = self._get(key, default)
        if value is _MISSING:
            return math.nan
        ok = isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)
        ok = ok and not (positive and value <= 0)
        ok = ok and (min is None or value >= min) and (max is None or value <= max)
        if not ok:
            bounds = " > 0" if positive else ""
            if min is not None or max is not None:
                bounds += f" in [{'-inf' if min is None else min}, {'inf' if max is None else max}]"
            self.fail(key, f"expected a finite number{bounds}, got {value!r}")
            return math.nan
        return float(value)

    def integer(self, key: str, default: Any = _MISSING, *, min: int | None = None) -> int:
        value = self._get(key, default)
        if value is _MISSING:
            return 0
        if (
            not isinstance(value, int)
            or isinstance(value, bool)
            or (min is not None and value < min)
        ):
            bound = "" if min is None else f" >= {min}"
            self.fail(key, f"expected an integer{bound}, got {value!r}")
            return 0
        return value

    def boolean(self, key: str, default: Any = _MISSING) -> bool:
        value = self._get(key, default)
        if value is _MISSING:
            return False
        if not isinstance(value, bool):
            self.fail(key, f"expected true or false, got {value!r}")
            return False
        return value

    def string(self, key: str, default: Any = _MISSING, *, choices: tuple[str, ...] = ()) -> str:
        value = self._get(key, default)
        if value is _MISSING:
            return ""
        if not isinstance(value, str) or (choices and value not in choices):
            expected = f"one of {', '.join(repr(c) for c in choices)}" if choices else "a string"
            self.fail(key, f"expected {expected}, got {value!r}")
            return choices[0] if choices else ""
        return value

    def vector(self, key: str, default: Any = _MISSING, *, n: int = 3, unit: bool = False) -> tuple:
        value = self._get(key, default)
        if value is _MISSING:
            return (math.nan,) * n
        ok = (
            isinstance(value, list | tuple)
            and len(value) == n
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in value)
            and all(math.isfinite(v) for v in value)
        )
        if ok and unit and math.hypot(*value) < 1e-9:
            ok = False
        if not ok:
            what = f"a list of {n} finite numbers" + (" (non-zero)" if unit else "")
            self.fail(key, f"expected {what}, got {value!r}")
            return (math.nan,) * n
        values = tuple(float(v) for v in value)
        if unit:
            norm = math.hypot(*values)
            values = tuple(v / norm for v in values)
        return values

    def table(self, key: str, *, optional: bool = False) -> Section:
        value = self._get(key, {} if optional else _MISSING)
        name = f"{self.name}.{key}" if self.name else key
        return Section({} if value is _MISSING else value, name, self.problems)

    def tables(self, key: str, *, min_count: int = 0) -> list[Section]:
        value = self._get(key, _MISSING if min_count else [])
        if value is _MISSING:
            return []
        if not isinstance(value, list):
            self.fail(key, f"expected an array of tables ([[{key}]]), got {value!r}")
            return []
        if len(value) < min_count:
            self.fail(key, f"expected at least {min_count} entries, got {len(value)}")
        prefix = f"{self.name}.{key}" if self.name else key
        return [Section(v, f"{prefix}[{i}]", self.problems) for i, v in enumerate(value)]

    def finish(self) -> None:
        """Flag keys nobody read: a typo must not silently fall back to a default."""
        for key in self.data:
            if key not in self._read:
                self.fail(key, "unknown key")


# --- the schema -------------------------------------------------------------------------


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


def load_config(path: str | Path | None = None) -> Config:
    """Read and validate a TOML file (default: the paper's X930 in sitl_configs/)."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    return parse_config(read_toml(path), str(path))


def read_toml(path: Path) -> dict:
    """A TOML file's tables; ConfigError (one line) when it is absent, unreadable or not TOML."""
    try:
        return tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(str(path), ["file not found"]) from None
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(str(path), [f"cannot read: {e}"]) from None
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(str(path), [f"not valid TOML: {e}"]) from None


def dump_toml(data: dict) -> str:
    """TOML text for the plain subset this project's files use (tables, arrays of tables,
    strings, numbers, booleans, lists of scalars). The simulator writes the companion's
    runtime configuration with it: the base file with the pty paths and link URL swapped in."""
    lines: list[str] = []
    _dump_table(data, [], lines)
    return "\n".join(lines).lstrip("\n") + "\n"


def _dump_table(table: dict, path: list[str], lines: list[str]) -> None:
    scalars = {k: v for k, v in table.items() if not _is_table(v) and not _is_table_array(v)}
    for key, value in scalars.items():
        lines.append(f"{_toml_key(key)} = {_toml_value(value)}")
    for key, value in table.items():
        if _is_table(value):
            lines += ["", f"[{'.'.join(map(_toml_key, [*path, key]))}]"]
            _dump_table(value, [*path, key], lines)
        elif _is_table_array(value):
            for item in value:
                lines += ["", f"[[{'.'.join(map(_toml_key, [*path, key]))}]]"]
                _dump_table(item, [*path, key], lines)


def _is_table(v) -> bool:
    return isinstance(v, dict)


def _is_table_array(v) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(i, dict) for i in v)


def _toml_key(key: str) -> str:
    return key if key.replace("_", "").replace("-", "").isalnum() else json.dumps(key)


def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v) or math.isinf(v):
            raise ValueError(f"TOML cannot hold {v}")
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list | tuple):
        return "[" + ", ".join(_toml_value(i) for i in v) + "]"
    raise TypeError(f"cannot write {type(v).__name__} to TOML")
