"""Autopilot parameter files, parsed (pure: text in, parameters out; no autopilot is touched).

Two formats, chosen by the file's suffix:

- ``.params``: QGroundControl's format for PX4. ``#`` comment lines, then one parameter a
  line as five tab-separated fields ``sysid compid name value type``, with ``type`` a
  MAV_PARAM_TYPE (6 = INT32, 9 = REAL32; 1-10 accepted) and an integral value for an
  integer type.
- ``.parm`` (also ``.param``): MAVProxy's and Mission Planner's format for ArduPilot.
  ``NAME value`` separated by spaces, tabs or one comma; ``#`` starts a comment, on its own
  line or after the value.

Each parameter keeps the comment that explains it: the nearest comment lines above it in
the same paragraph (no blank line in between), so a block of related lines may share one
comment. A malformed line raises ParamFileError, one line naming ``file:line`` and what is
wrong. The lists of parameter names the project knows (``sitl_configs/known_params/``) are
read by ``parse_name_list``: one name a line, optionally followed by its PX4 type, ``#``
comments (the header says which autopilot version the names were checked against).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import NoReturn

NAME = re.compile(r"[A-Z][A-Z0-9_]{0,15}")  # MAVLink param_id: at most 16 characters
MAV_PARAM_TYPES = {
    1: "UINT8", 2: "INT8", 3: "UINT16", 4: "INT16", 5: "UINT32",
    6: "INT32", 7: "UINT64", 8: "INT64", 9: "REAL32", 10: "REAL64",
}  # fmt: skip
INTEGER_RANGES = {
    1: (0, 2**8 - 1), 2: (-(2**7), 2**7 - 1), 3: (0, 2**16 - 1), 4: (-(2**15), 2**15 - 1),
    5: (0, 2**32 - 1), 6: (-(2**31), 2**31 - 1), 7: (0, 2**64 - 1), 8: (-(2**63), 2**63 - 1),
}  # fmt: skip
PX4_TYPES = {"INT32": 6, "FLOAT": 9}  # how PX4 declares them (PARAM_DEFINE_INT32 / _FLOAT)
# ArduPilot 4.7 renamed these (4.5/4.6 name -> 4.7 name); the SRn_ stream rates became MAVn_.
ARDUPILOT_RENAMED = {"SYSID_MYGCS": "MAV_GCS_SYSID"}
_STREAMS = "RAW_SENS|EXT_STAT|RC_CHAN|RAW_CTRL|POSITION|EXTRA1|EXTRA2|EXTRA3|PARAMS|ADSB"
_STREAM_RATE_46 = re.compile(rf"SR(\d)_({_STREAMS})")
_STREAM_RATE_47 = re.compile(rf"MAV(\d)_({_STREAMS})")


class ParamFileError(ValueError):
    """A parameter file is malformed; str() is one line: ``file:line: what is wrong``."""


@dataclass(frozen=True)
class Param:
    name: str
    value: float
    line: int  # 1-based line number in its file
    comment: str  # the comment that explains it ("" when none)
    mav_type: int | None = None  # MAV_PARAM_TYPE (.params only)
    sysid: int | None = None  # .params only
    compid: int | None = None


@dataclass(frozen=True)
class NameList:
    """A known-parameters list: names (with the PX4 type where given) and its header."""

    types: dict[str, str | None]
    header: str

    @property
    def names(self) -> frozenset[str]:
        return frozenset(self.types)


def load_param_file(path: str | Path) -> list[Param]:
    """Parse a ``.params`` (PX4/QGC) or ``.parm``/``.param`` (ArduPilot) file."""
    path = Path(path)
    parsers = {".params": parse_qgc_params, ".parm": parse_parm, ".param": parse_parm}
    if path.suffix not in parsers:
        raise ParamFileError(f"{path}: unknown parameter file type (expected .params or .parm)")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as e:
        raise ParamFileError(f"{path}: cannot read: {e}") from None
    return parsers[path.suffix](text, str(path))


def parse_qgc_params(text: str, source: str = "<params>") -> list[Param]:
    """QGroundControl ``.params``: ``sysid<TAB>compid<TAB>name<TAB>value<TAB>type`` lines."""

    def entry(number: int, body: str, comment: str) -> Param:
        fields = body.split("\t")
        if len(fields) != 5:
            _fail(source, number, f"expected 5 tab-separated fields, got {len(fields)}: {body!r}")
        sysid = _integer(source, number, "sysid", fields[0], 1, 255)
        compid = _integer(source, number, "compid", fields[1], 0, 255)
        name = _name(source, number, fields[2])
        mav_type = _integer(source, number, "type", fields[4], 1, 10)
        value = _number(source, number, name, fields[3])
        if mav_type in INTEGER_RANGES:
            low, high = INTEGER_RANGES[mav_type]
            if value != int(value) or not low <= value <= high:
                kind = MAV_PARAM_TYPES[mav_type]
                _fail(source, number, f"{name}: {fields[3]!r} is not a valid {kind} value")
        return Param(name, value, number, comment, mav_type, sysid, compid)

    return _parse_lines(text, source, entry, inline_comments=False)


def parse_parm(text: str, source: str = "<parm>") -> list[Param]:
    """MAVProxy / Mission Planner ``.parm``: ``NAME value`` (or ``NAME,value``) lines."""

    def entry(number: int, body: str, comment: str) -> Param:
        fields = body.replace(",", " ").split()
        if len(fields) != 2 or body.count(",") > 1:
            _fail(source, number, f"expected 'NAME value', got {body!r}")
        name = _name(source, number, fields[0])
        return Param(name, _number(source, number, name, fields[1]), number, comment)

    return _parse_lines(text, source, entry, inline_comments=True)


def parse_name_list(text: str, source: str = "<names>") -> NameList:
    """One parameter name a line, optionally its PX4 type (INT32 or FLOAT); ``#`` comments.

    The comment lines before the first name are the header (the version checked against)."""
    types: dict[str, str | None] = {}
    header: list[str] = []
    for number, raw in enumerate(text.splitlines(), start=1):
        body, _, comment = raw.partition("#")
        fields = body.split()
        if not fields:
            if not types and comment.strip():
                header.append(comment.strip())
            continue
        name = _name(source, number, fields[0])
        if len(fields) > 2 or (len(fields) == 2 and fields[1] not in PX4_TYPES):
            _fail(source, number, f"expected 'NAME [INT32|FLOAT]', got {body.strip()!r}")
        if name in types:
            _fail(source, number, f"{name} is listed twice")
        types[name] = fields[1] if len(fields) == 2 else None
    return NameList(types, "\n".join(header))


def ardupilot_other_name(name: str) -> str | None:
    """The same parameter's name in the other ArduPilot generation (4.5/4.6 <-> 4.7), None if
    it was not renamed: SYSID_MYGCS <-> MAV_GCS_SYSID, SRn_X <-> MAVn_X."""
    for old, new in ARDUPILOT_RENAMED.items():
        if name in (old, new):
            return new if name == old else old
    if m := _STREAM_RATE_46.fullmatch(name):
        return f"MAV{m[1]}_{m[2]}"
    if m := _STREAM_RATE_47.fullmatch(name):
        return f"SR{m[1]}_{m[2]}"
    return None


# --- helpers --------------------------------------------------------------------------


def _parse_lines(text: str, source: str, entry, *, inline_comments: bool) -> list[Param]:
    params: list[Param] = []
    seen: dict[str, int] = {}
    comment: list[str] = []
    after_param = False
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.rstrip("\r")
        stripped = line.strip()
        if not stripped:
            comment, after_param = [], False  # a paragraph ends: its comment stops applying
            continue
        if stripped.startswith("#"):
            if after_param:  # a new comment block starts, for the lines below it
                comment, after_param = [], False
            comment.append(stripped.lstrip("#").strip())
            continue
        after_param = True
        body = line.partition("#")[0].strip() if inline_comments else line.strip()
        param = entry(number, body, " ".join(c for c in comment if c))
        if param.name in seen:
            _fail(source, number, f"{param.name} is set twice (first on line {seen[param.name]})")
        seen[param.name] = number
        params.append(param)
    return params


def _fail(source: str, number: int, message: str) -> NoReturn:
    raise ParamFileError(f"{source}:{number}: {message}")


def _name(source: str, number: int, text: str) -> str:
    if not NAME.fullmatch(text):
        _fail(source, number, f"{text!r} is not a parameter name (A-Z, 0-9, _; at most 16)")
    return text


def _number(source: str, number: int, name: str, text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        _fail(source, number, f"{name}: {text!r} is not a number")
    if not math.isfinite(value):
        _fail(source, number, f"{name}: {text!r} is not a finite number")
    return value


def _integer(source: str, number: int, what: str, text: str, low: int, high: int) -> int:
    if not re.fullmatch(r"-?\d+", text.strip()) or not low <= int(text) <= high:
        _fail(source, number, f"{what}: expected an integer in {low}..{high}, got {text!r}")
    return int(text)
