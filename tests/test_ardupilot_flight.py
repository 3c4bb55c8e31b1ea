"""The companion on the real ArduCopter 4.7.0-dev SITL end to end, as a user runs it:
`nwps sitl ardupilot --scenario firmware_modes` (sim/firmware/command.py with the ArduPilot
profile of sim/firmware/autopilots.py): the parameter files loaded in two passes, the
companion in the virtual world (its LIDARs and UWB from SIM_STATE), a scripted pilot through
the three modes, a hold at the wall, the hand-back and the landing. About 50 s.

Skipped only when ../shared/sitl is absent. NWPS_SITL_INSTANCE moves the ports (default 0).
"""

from __future__ import annotations

import os

import pytest

from sim.firmware.command import run_firmware
from sim.firmware.launch import sitl_available

pytestmark = pytest.mark.skipif(not sitl_available(), reason="no ../shared/sitl")

INSTANCE = int(os.environ.get("NWPS_SITL_INSTANCE", "0"))


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    """`nwps sitl ardupilot --scenario firmware_modes`: summary.json and the run directory."""
    out = tmp_path_factory.mktemp("ardupilot_flight")
    summary = run_firmware("ardupilot", "firmware_modes", out, instance=INSTANCE)
    return summary, out


def test_the_companion_flies_the_real_arducopter_end_to_end(flight):
    """EKF3 fuses the vision, arming and take-off, the three modes from the switch, the
    hold, the hand-back to LOITER, the landing, a clean exit. Tolerance: the TFMini's +-6 cm
    for the hold (tilt propulsion on SITL's quad, which has no side thrusters)."""
    s, out = flight
    texts = (out / "statustext.log").read_text()
    assert "EKF3 IMU0 is using external nav data" in texts
    assert s["ekf_vision_fused_fraction"] >= 0.95  # EKF_STATUS_REPORT while in the air
    assert [a["command"] for a in s["pilot_actions"]] == ["arm", "takeoff", "land"]
    assert s["modes"][:4] == ["manual", "manual_horizontal", "auto_horizontal", "manual"]
    ap = s["autopilot_modes"]
    assert ap[ap.index("GUIDED_NOGPS") :][:3] == ["GUIDED_NOGPS", "LOITER", "LAND"]
    assert "GUIDED_NOGPS" not in ap[: ap.index("LOITER") + 1]  # never before the take-off
    assert {f["reason"] for f in s["failsafes"]} <= {"deadline_missed"}
    assert s["hold_distance_error_m"]["samples"] > 100
    assert s["hold_distance_error_m"]["rms"] <= 0.06
    assert s["min_tool_clearance_m"] > 0.0
    assert s["companion_exit_code"] == 0 and s["disarmed_at_end"]
