"""Markdown tables of declared settings, for docs/configuration.md (companion/config_docs.py).

One row per key, in the file's terms: its key, its default and bounds in the file's unit
(degrees, milliseconds), and the declaration's help.
"""

from __future__ import annotations

from typing import Any

from sensors.config.setting import REQUIRED, Declared, declared

HEADER = "| key | default | unit | allowed | meaning |\n|---|---|---|---|---|"


def settings_table(*classes: type) -> str:
    """The settings of one TOML table, declared by one or more dataclasses."""
    rows = [_row(d) for cls in classes for d in declared(cls)]
    return "\n".join([HEADER, *rows])


def _row(d: Declared) -> str:
    cells = (f"`{d.key}`", _value(d.file_default), d.setting.unit, _allowed(d), d.setting.help)
    return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"


def _allowed(d: Declared) -> str:
    s = d.setting
    parts = []
    if s.choices:
        parts.append(", ".join(f"`{c}`" for c in s.choices))
    if s.positive:
        parts.append("> 0")
    if s.min is not None and s.max is not None:
        parts.append(f"{_value(s.min)}..{_value(s.max)}")
    elif s.min is not None:
        parts.append(f">= {_value(s.min)}")
    elif s.max is not None:
        parts.append(f"<= {_value(s.max)}")
    if s.normalise:
        parts.append("non-zero (scaled to unit length)")
    return "; ".join(parts)


def _value(v: Any) -> str:
    if v is REQUIRED:
        return "required"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, str):
        return f'`"{v}"`'
    if isinstance(v, tuple):
        return "[" + ", ".join(_value(i).strip("`") for i in v) + "]"
    return str(v)
