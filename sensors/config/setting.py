"""One declaration per setting: a dataclass field carries its key, unit, bounds and help.

    rate_hz: float = setting(50.0, unit="Hz", positive=True, help="control tick")

is the field, its default (the dataclass's own) and everything the reader and the generated
docs need. ``read_settings(section, MpcSettings)`` reads a TOML table into the dataclass with
Section's messages; fields without a setting are not keys of the file (derived, or read by
the section's own code beside the generic reader).
"""

from __future__ import annotations

import dataclasses
import functools
import math
import typing
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from sensors.config.section import Section

SETTING = "setting"  # the metadata key of a declared field
REQUIRED = dataclasses.MISSING  # a setting the file must give: no default


@dataclass(frozen=True)
class Conversion:
    """A file unit other than SI: the file holds degrees or milliseconds, the dataclass SI."""

    to_si: Callable[[float], float]
    from_si: Callable[[float], float]


DEGREES = Conversion(math.radians, math.degrees)
MILLISECONDS = Conversion(lambda v: v / 1000, lambda v: v * 1000)


@dataclass(frozen=True)
class Setting:
    unit: str = ""  # as written in the file (docs)
    help: str = ""
    min: float | None = None
    max: float | None = None
    positive: bool = False
    choices: tuple[str, ...] = ()  # a string's values, or a list's items
    normalise: bool = False  # a vector scaled to unit length (a direction)
    key: str = ""  # the file's key when it is not the field's name (another unit)
    conversion: Conversion | None = None  # the file's value -> the field's


def setting(
    default: Any,
    *,
    unit: str = "",
    help: str = "",
    min: float | None = None,
    max: float | None = None,
    positive: bool = False,
    choices: tuple[str, ...] = (),
    normalise: bool = False,
    key: str = "",
    conversion: Conversion | None = None,
) -> Any:
    """A dataclass field that is a key of the configuration file."""
    meta = Setting(unit, help, min, max, positive, choices, normalise, key, conversion)
    return dataclasses.field(default=default, metadata={SETTING: meta})


@dataclass(frozen=True)
class Declared:
    """One setting of a dataclass: its field's name, type, default and declaration."""

    name: str
    type: Any
    default: Any
    setting: Setting

    @property
    def key(self) -> str:
        return self.setting.key or self.name

    @property
    def file_default(self) -> Any:
        """The default as the file would hold it (degrees, milliseconds); REQUIRED if none."""
        conversion = self.setting.conversion
        if conversion is None or self.default is REQUIRED:
            return self.default
        return conversion.from_si(self.default)


@functools.cache
def declared(cls: type) -> tuple[Declared, ...]:
    """The settings of a dataclass, in field order."""
    hints = typing.get_type_hints(cls)
    settings = tuple(
        Declared(f.name, hints[f.name], f.default, f.metadata[SETTING])
        for f in dataclasses.fields(cls)
        if SETTING in f.metadata
    )
    for d in settings:
        _check_declaration(cls, d)
    return settings


def _check_declaration(cls: type, d: Declared) -> None:
    """A bound the reader would not apply must not be declared (the docs would show it)."""
    s = d.setting
    if d.type is float:
        return
    if d.type is int:  # Section.integer checks a minimum only
        unchecked = s.max is not None or s.positive
    else:
        unchecked = s.min is not None or s.max is not None or s.positive
    if unchecked:
        raise TypeError(f"{cls.__name__}.{d.name}: bounds its reader does not check")


def read_settings(section: Section, cls: type, **given: Any) -> Any:
    """cls from a TOML table: every declared setting read (the default where absent), the
    rest given. Problems go to the section's list; the caller checks what spans several
    keys and then calls section.finish() (unknown keys)."""
    values = {d.name: read_value(section, d) for d in declared(cls) if d.name not in given}
    return cls(**values, **given)


def read_value(section: Section, d: Declared) -> Any:
    """One setting: read with the Section method of its type, converted to SI."""
    s = d.setting
    if d.default is not REQUIRED and not section.given(d.key):
        return d.default  # as declared: SI, not converted from the file's unit and back
    # Given, or required and absent: Section reports "missing" for a key without a default.
    if d.type is float:
        value = section.number(d.key, min=s.min, max=s.max, positive=s.positive)
    elif d.type is int:
        value = section.integer(d.key, min=s.min)
    elif d.type is bool:
        value = section.boolean(d.key)
    elif d.type is str:
        value = section.string(d.key, choices=s.choices)
    elif _is_vector(d.type):
        value = section.vector(d.key, n=len(d.type.__args__), unit=s.normalise)
    elif _is_str_list(d.type):
        value = section.string_list(d.key, choices=s.choices)
    else:
        raise TypeError(f"{d.name}: no reader for {d.type}")
    return value if s.conversion is None else s.conversion.to_si(value)


def _is_vector(t: Any) -> bool:
    args = typing.get_args(t)
    return typing.get_origin(t) is tuple and bool(args) and Ellipsis not in args


def _is_str_list(t: Any) -> bool:
    return typing.get_origin(t) is tuple and typing.get_args(t) == (str, Ellipsis)
