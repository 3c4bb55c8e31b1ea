"""A parameter file loaded into a running autopilot over MAVLink, as a user does from
QGroundControl ("Load from file") or MAVProxy (``param load``).

Each name is checked against the autopilot's own list first (PARAM_REQUEST_LIST): a name the
firmware does not have is never sent (an unknown PARAM_SET is silently ignored by both
autopilots) but reported, unless the project lists it as one that exists only on hardware
(``sitl_configs/known_params/<autopilot>_hardware_only.txt``: serial ports, IO-board outputs).
The value each one ends with is read back from the autopilot's PARAM_VALUE echo.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

from companion.param_files import Param, ardupilot_other_name, load_param_file, parse_name_list
from sim.firmware.gcs import Gcs

KNOWN_PARAMS = Path(__file__).resolve().parents[2] / "sitl_configs" / "known_params"
REAL32 = 9


@dataclass
class LoadReport:
    """What a load did: names set (or already right), names the firmware lacks."""

    source: str
    changed: dict[str, tuple[float, float]] = field(default_factory=dict)  # name: (was, now)
    unchanged: list[str] = field(default_factory=list)
    hardware_only: list[str] = field(default_factory=list)  # absent here, listed as such
    unknown: list[str] = field(default_factory=list)  # absent here and not listed: an error
    refused: dict[str, tuple[float, float]] = field(default_factory=dict)  # wanted, holds
    renamed: dict[str, str] = field(default_factory=dict)  # file's name: the firmware's

    @property
    def ok(self) -> bool:
        return not self.unknown and not self.refused

    def problems(self) -> str:
        parts = [f"not in this firmware: {', '.join(self.unknown)}"] if self.unknown else []
        parts += [f"{n} = {got:g} (asked {want:g})" for n, (want, got) in self.refused.items()]
        return f"{self.source}: " + "; ".join(parts)


def hardware_only_names(autopilot: str) -> frozenset[str]:
    path = KNOWN_PARAMS / f"{autopilot}_hardware_only.txt"
    if not path.exists():
        return frozenset()
    return parse_name_list(path.read_text(), str(path)).names


def load_params(
    gcs: Gcs,
    params: list[Param],
    *,
    autopilot: str,
    source: str,
    have: dict[str, tuple[float, int]] | None = None,
) -> LoadReport:
    """Set ``params`` on the autopilot behind ``gcs``; ``have`` is its parameter list
    (fetched when not given)."""
    have = gcs.fetch_params() if have is None else have
    hardware = hardware_only_names(autopilot)
    report = LoadReport(source)
    for p in params:
        other = ardupilot_other_name(p.name) if autopilot == "ardupilot" else None
        if p.name not in have and other in have:  # a 4.6 file on 4.7, or the reverse
            report.renamed[p.name] = other
            p = dataclasses.replace(p, name=other)
        if p.name not in have:
            (report.hardware_only if p.name in hardware else report.unknown).append(p.name)
            continue
        was, mav_type = have[p.name]
        if _same(was, p.value, mav_type):
            report.unchanged.append(p.name)
            continue
        now = gcs.set_param(p.name, p.value, mav_type)
        if _same(now, p.value, mav_type):
            report.changed[p.name] = (was, now)
        else:
            report.refused[p.name] = (p.value, now)
    return report


def load_param_files(gcs: Gcs, paths, *, autopilot: str) -> list[LoadReport]:
    """Each file in order (a later one overrides an earlier one), one parameter list fetch."""
    have = gcs.fetch_params()
    reports = []
    for path in paths:
        report = load_params(
            gcs, load_param_file(path), autopilot=autopilot, source=Path(path).name, have=have
        )
        for name, (_, now) in report.changed.items():
            have[name] = (now, have[name][1])
        reports.append(report)
    return reports


def _same(a: float, b: float, mav_type: int) -> bool:
    if mav_type == REAL32:  # the autopilot stores a float32
        return math.isclose(a, b, rel_tol=1e-6, abs_tol=1e-6)
    return int(round(a)) == int(round(b))
