"""What is ArduCopter's own in running it for nwps (the rest is shared with PX4): the Lua
scripts in RUNDIR/scripts, the reboot, and the parameter load that needs one.

- Scripts: SITL runs the ``*.lua`` of ``RUNDIR/scripts/`` (a vehicle: ``APM/scripts/`` on the SD
  card) once SCR_ENABLE is 1 at boot. nwps's thruster script is ``sitl_configs/scripts/``.
- Reboot: MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN (param1 = 1, disarmed only). SITL re-executes
  itself in the same process: its TCP links drop and come back; the ground station reconnects.
- Parameters that exist only once another is set and the vehicle rebooted (VISO_POS_*,
  VISO_DELAY_MS, VISO_POS_M_NSE after VISO_TYPE; SCR_* after SCR_ENABLE): ``load_with_reboot``
  loads what the firmware has, reboots if anything it set needs it or names were missing, and
  loads again; what is still missing then is reported, never silently dropped.
- Names: 4.7 renamed SYSID_MYGCS to MAV_GCS_SYSID and the SRn_ stream rates to MAVn_
  (companion.param_files.ARDUPILOT_RENAMED).
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

from companion.param_files import Param
from sim.firmware.gcs import Gcs, GcsError, mav

SCRIPTS = Path(__file__).resolve().parents[2] / "sitl_configs" / "scripts"
REBOOT_TIMEOUT_S = 30.0
REBOOT_SILENCE_S = 1.5  # heartbeats come at 1 Hz: this long without one, it has gone down
REAL32 = mav.MAV_PARAM_TYPE_REAL32


def install_scripts(rundir: Path) -> list[Path]:
    """Copy nwps's Lua scripts into RUNDIR/scripts, where ArduPilot SITL runs them."""
    target = Path(rundir) / "scripts"
    target.mkdir(parents=True, exist_ok=True)
    return [Path(shutil.copy(script, target)) for script in sorted(SCRIPTS.glob("*.lua"))]


def reboot(gcs: Gcs, timeout_s: float = REBOOT_TIMEOUT_S) -> None:
    """Reboot the autopilot and return once it is back (its heartbeat after a silence)."""
    result = gcs.command(mav.MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN, 1)
    if result != mav.MAV_RESULT_ACCEPTED:
        raise GcsError(f"reboot refused (MAV_RESULT {result})")
    gcs.wait_for(lambda: gcs.newest("HEARTBEAT", REBOOT_SILENCE_S) is None, 5.0, "reboot")
    wait_heartbeat(gcs, timeout_s)


@dataclass
class LoadResult:
    """A parameter file's load: what changed, what the firmware lacks, whether it rebooted."""

    changed: dict[str, tuple[float, float]] = field(default_factory=dict)  # name: (was, now)
    unknown: list[str] = field(default_factory=list)
    refused: dict[str, tuple[float, float]] = field(default_factory=dict)  # name: (asked, holds)
    rebooted: bool = False

    @property
    def ok(self) -> bool:
        return not self.unknown and not self.refused


def load_once(gcs: Gcs, params: list[Param]) -> LoadResult:
    """Set every parameter the firmware has (ArduPilot: values travel as floats)."""
    have = gcs.fetch_params()
    result = LoadResult()
    for p in params:
        if p.name not in have:
            result.unknown.append(p.name)
            continue
        was, mav_type = have[p.name]
        if _same(was, p.value, mav_type):
            continue
        now = gcs.set_param(p.name, p.value, mav_type)
        if _same(now, p.value, mav_type):
            result.changed[p.name] = (was, now)
        else:
            result.refused[p.name] = (p.value, now)
    return result


def load_with_reboot(gcs: Gcs, params: list[Param]) -> LoadResult:
    """The two-pass load: load, reboot if anything changed, load what is left, and report."""
    first = load_once(gcs, params)
    if not first.changed:
        return first
    reboot(gcs)
    second = load_once(gcs, params)
    return LoadResult(
        changed={**first.changed, **second.changed},
        unknown=second.unknown,
        refused=second.refused,
        rebooted=True,
    )


def _same(value: float, wanted: float, mav_type: int) -> bool:
    if mav_type == REAL32:
        return abs(value - wanted) <= 1e-6 * max(1.0, abs(wanted))
    return round(value) == round(wanted)


def wait_heartbeat(gcs: Gcs, timeout_s: float = 20.0) -> None:
    gcs.wait_for(lambda: gcs.newest("HEARTBEAT", 2.0) is not None, timeout_s, "heartbeat")
