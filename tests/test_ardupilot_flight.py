"""The companion on the real ArduCopter 4.7.0-dev SITL end to end, as a user runs it:
`nwps sitl ardupilot --scenario firmware_modes` (sim/firmware/command.py with the ArduPilot
profile of sim/firmware/autopilots.py): the parameter files loaded in two passes, the
companion in the virtual world (its LIDARs and UWB from SIM_STATE), a scripted pilot through
the three modes, a hold at the wall, the hand-back when the companion is stopped (SIGTERM,
the handler of SIGINT) and the landing; and the same flight with the companion SIGKILLed
during the hold (`--fault companion_sigkill@15`). About 55 s each.

Skipped only when ../shared/sitl is absent. NWPS_SITL_INSTANCE moves the ports (default 3).
"""

from __future__ import annotations

import dataclasses
import json
import os

import numpy as np
import pytest

from companion.config import load_config
from sim.firmware.autopilots import ArduPilot
from sim.firmware.command import parse_fault, run_firmware
from sim.scenario import load_scenario
from sim.summary import read_csv

pytestmark = pytest.mark.real_sitl

INSTANCE = int(os.environ.get("NWPS_SITL_INSTANCE", "3"))
STOP_T = 15.0  # scenario time of the fault: 7 s into the hold at 1.5 m (firmware_modes)


def _fly(tmp_path_factory, fault: str):
    """`nwps sitl ardupilot --scenario firmware_modes --fault FAULT@STOP_T`: summary.json and
    the run directory."""
    out = tmp_path_factory.mktemp(f"ardupilot_{fault}")
    scenario = load_scenario("firmware_modes", load_config(ArduPilot.config))
    scenario = dataclasses.replace(scenario, faults=(parse_fault(f"{fault}@{STOP_T}"),))
    return run_firmware("ardupilot", scenario, out, instance=INSTANCE), out


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    return _fly(tmp_path_factory, "companion_sigterm")


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    return _fly(tmp_path_factory, "companion_sigkill")


def _events(out):
    lines = (out / "companion" / "events.jsonl").read_text().splitlines()
    return [json.loads(line) for line in lines if line.strip()]


PILOT_MODES = {"LOITER", "ALT_HOLD"}  # what the pilot flies on after the companion


GUIDED_NOGPS_DRIFT_MPS = 0.25  # the companion gone, GUIDED_NOGPS left alone: 9.7 m in 39 s


def _loiter_drift(out, fault_t: float) -> tuple[float, float]:
    """After the fault, in LOITER: the largest horizontal move from where it entered (m),
    and how long it was there (s), from the SITL's truth."""
    truth = read_csv(out / "truth.csv")
    loiter = (truth["t"] >= fault_t) & (np.array(truth["mode"]) == "LOITER")
    n, e, t = truth["n"][loiter], truth["e"][loiter], truth["t"][loiter]
    return float(np.max(np.hypot(n - n[0], e - e[0]))), float(t[-1] - t[0])


def _handed_back(s: dict) -> tuple[str, float]:
    """The first mode after the fault that is not GUIDED_NOGPS, and when (s after it)."""
    return next((m, dt) for m, dt in s["modes_after_fault"] if m != "GUIDED_NOGPS")


def test_the_companion_flies_the_real_arducopter_end_to_end(flight):
    """EKF3 fuses the vision, arming and take-off, the three modes from the switch, the
    hold, the hand-back when the companion stops (SIGTERM: as SIGINT), the landing, a clean
    exit. Tolerance: the TFMini's +-6 cm for the hold (tilt propulsion on SITL's quad, which
    has no side thrusters)."""
    s, out = flight
    texts = (out / "statustext.log").read_text()
    assert "EKF3 IMU0 is using external nav data" in texts
    assert s["ekf_vision_fused_fraction"] >= 0.95  # EKF_STATUS_REPORT while in the air
    assert [a["command"] for a in s["pilot_actions"]] == ["arm", "takeoff", "land"]
    assert s["modes"][:4] == ["manual", "manual_horizontal", "auto_horizontal", "manual"]
    ap = s["autopilot_modes"]
    assert ap[:3] == ["STABILIZE", "LOITER", "GUIDED_NOGPS"]  # never before the take-off
    assert set(ap[3:-1]) <= PILOT_MODES and ap[-1] == "LAND"
    assert {f["reason"] for f in s["failsafes"]} <= {"deadline_missed"}
    assert s["hold_distance_error_m"]["samples"] > 100
    assert s["hold_distance_error_m"]["rms"] <= 0.06
    assert s["min_tool_clearance_m"] > 0.0
    assert s["companion_exit_code"] == 0 and s["disarmed_at_end"]
    # the pilot's LOITER, in one switch (GUIDED_NOGPS -> ALT_HOLD from an active companion
    # pitched it 10 degrees and drifted it 3.5 m: companion.settings.Flavour)
    assert _handed_back(s)[0] == "LOITER" and _handed_back(s)[1] <= 1.0 + 0.1  # a heartbeat
    drift, loiter_s = _loiter_drift(out, s["fault_t"])
    assert drift < GUIDED_NOGPS_DRIFT_MPS * loiter_s
    events = _events(out)
    assert any(e["kind"] == "signal" and e["name"] == "SIGTERM" for e in events)


def test_a_killed_companion_leaves_arducopter_in_loiter_not_drifting_to_the_wall(killed):
    """SIGKILL during the hold: the thruster script hands GUIDED_NOGPS to LOITER within its
    1.5 s (plus a heartbeat, 1 s, and 0.1 s of slack); the vehicle then holds on its EKF's
    dead reckoning (the vision died with the companion) until the pilot lands it, drifting
    far less than GUIDED_NOGPS left alone did (0.25 m/s: 9.7 m in 39 s, issue 13); the tool
    never reaches the wall."""
    s, out = killed
    assert s["fault"] == "companion_sigkill" and s["disarmed_at_end"]
    assert s["modes"][:3] == ["manual", "manual_horizontal", "auto_horizontal"]
    assert s["modes"].index("auto_horizontal") == len(s["modes"]) - 1  # until the kill
    assert _handed_back(s) == ("LOITER", pytest.approx(1.5, abs=1.0 + 0.1))
    assert "nwps: companion lost, LOITER" in (out / "statustext.log").read_text()
    drift, loiter_s = _loiter_drift(out, s["fault_t"])
    assert drift < GUIDED_NOGPS_DRIFT_MPS * loiter_s
    assert s["min_tool_clearance_after_fault_m"] > 0.0
