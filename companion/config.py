"""Configuration files: TOML read from disk and validated (sensors.config), and written back.

The schema and its validation are pure and live in the core's sensors/config/; this module
is the file I/O around them.
"""

from __future__ import annotations

import json
import math
import tomllib
from pathlib import Path

from sensors.config import Config, ConfigError, parse_config

DEFAULT_CONFIG = Path(__file__).resolve().parent.parent / "sitl_configs" / "x930.toml"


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
