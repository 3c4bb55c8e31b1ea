"""Configuration files: TOML read from disk, validated into one typed configuration, and
written back.

Each section's settings are declared and read by their owner (sensors.config: [vehicle],
[[lidars]], [uwb]; sensors.estimator, mpc.settings, flight_modes.settings, companion.settings,
companion.thruster_output), pure and without I/O. This module reads the file, has every
section read into one list of problems, checks the rules that join two sections
(``cross_section_problems``), and raises one ConfigError with every problem of the file.
The core packages take their own sections from the result; CompanionConfig is a
sensors.config.Config (vehicle, lidars, uwb), so what takes that takes it too.
"""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path

from companion.settings import LinkSettings, read_link_settings
from companion.thruster_output import BACKEND_AUTOPILOT, ThrusterOutputConfig, read_thruster_output
from flight_modes.settings import FlightModesConfig, read_flight_modes
from mpc.settings import MpcSettings, read_mpc_settings
from sensors.config import Config, ConfigError, Section, read_lidars, read_uwb, read_vehicle
from sensors.estimator import EstimatorSettings, read_estimator_settings

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "sitl_configs" / "x930.toml"

# Accepted and not read: no setting is declared in it.
RESERVED_SECTIONS = ("log",)


@dataclass(frozen=True)
class CompanionConfig(Config):
    """A whole configuration file: the vehicle and its sensors (sensors.config.Config) and
    every other section's settings, each the type its owner reads."""

    estimator: EstimatorSettings
    mpc: MpcSettings
    modes: FlightModesConfig  # [modes], [modes.rc], [modes.altitude]
    thruster_output: ThrusterOutputConfig
    link: LinkSettings


def load_config(path: str | Path | None = None) -> CompanionConfig:
    """Read and validate a TOML file (default: the paper's X930 in sitl_configs/)."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    return parse_config(read_toml(path), str(path))


def load_config_with(path: str | Path | None = None, **sections: dict) -> CompanionConfig:
    """load_config with some keys of some sections replaced, as a file writes them (its keys
    and units) and validated as the file is: a variant of a configuration."""
    path = Path(path) if path is not None else DEFAULT_CONFIG
    data = read_toml(path)
    for name, values in sections.items():
        data[name] = {**data.get(name, {}), **values}
    return parse_config(data, str(path))


def parse_config(data: dict, source: str = "<config>") -> CompanionConfig:
    """Validate a parsed TOML document: every section, then the rules that join two.
    Raises ConfigError listing every problem of every section."""
    problems: list[str] = []
    root = Section(data, "", problems)
    vehicle = read_vehicle(root.table("vehicle"))
    lidars = read_lidars(root.tables("lidars", min_count=3))
    uwb = read_uwb(root.table("uwb"))
    estimator = read_estimator_settings(root.table("estimator", optional=True))
    mpc = read_mpc_settings(root.table("mpc", optional=True))
    modes = read_flight_modes(
        root.table("modes", optional=True),
        tool_reach_m=vehicle.tool_tip_m[0],
        tool_clearance_m=mpc.clearance_m,
    )
    thruster_output = read_thruster_output(root.table("thruster_output", optional=True))
    link = read_link_settings(root.table("link", optional=True))
    for name in RESERVED_SECTIONS:
        root.table(name, optional=True)
    problems += [f"[{key}]: unknown section" for key in root.unread()]
    config = CompanionConfig(
        source=source,
        vehicle=vehicle,
        lidars=lidars,
        uwb=uwb,
        estimator=estimator,
        mpc=mpc,
        modes=modes,
        thruster_output=thruster_output,
        link=link,
    )
    problems += cross_section_problems(config, problems)
    if problems:
        raise ConfigError(source, problems)
    return config


def cross_section_problems(config: CompanionConfig, problems: list[str]) -> list[str]:
    """The rules that join two sections, each problem naming the keys of both. A rule is
    checked only when the keys it reads have no problem of their own (``problems``, the
    sections' own): a bad value is its section's to report."""

    def valid(section: str, key: str) -> bool:
        return not any(p.startswith((f"[{section}]: ", f"[{section}].{key}: ")) for p in problems)

    found: list[str] = []
    # [thruster_output].backend: the autopilot that takes its commands ([link].autopilot)
    out, autopilot = config.thruster_output, config.link.autopilot
    needs = BACKEND_AUTOPILOT.get(out.backend)
    checked = valid("thruster_output", "backend") and valid("link", "autopilot")
    if checked and needs is not None and needs != autopilot:
        found.append(
            f'[thruster_output].backend: "{out.backend}" works on {needs} only; '
            f"[link].autopilot is {autopilot}"
        )
    # [modes].hold_max_m: at least the closest hold, the tool's reach ([vehicle].tool_tip_m)
    # plus the one tool clearance ([mpc].clearance_m) and the modes' margin (or hold_min_m)
    m = config.modes.modes
    checked = valid("vehicle", "tool_tip_m") and valid("mpc", "clearance_m")
    if checked and not m.hold_max_m >= m.min_hold_m:
        found.append(
            f"[modes].hold_max_m: must be >= {m.min_hold_m:.3f} m (hold_min_m, or the "
            "reach of [vehicle].tool_tip_m + [mpc].clearance_m + clearance_margin_m)"
        )
    return found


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
