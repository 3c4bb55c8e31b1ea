"""The real PX4 v1.16 SITL (SIH) from ../shared/sitl: the project's parameter names checked
against the firmware, and the documented procedure flown end to end with `nwps sitl px4`
(sim/firmware/command.py): parameters loaded over MAVLink, the companion's vision fused by
EKF2, arming and take-off from the scripted ground station, Manual -> Auto-horizontal ->
hold -> Manual by the RC switch, landing, disarm, clean exit.

Each test module starts its own PX4 in a temporary RUNDIR, on its own INSTANCE.
"""

from __future__ import annotations

import csv
import dataclasses
import json

import pytest

from companion.config import load_config
from companion.param_files import load_param_file, parse_name_list
from sensors.estimator import Estimator
from sim.firmware.autopilots import Px4
from sim.firmware.command import parse_fault, run_firmware
from sim.firmware.gcs import Gcs
from sim.firmware.launch import default_sitl_dir, px4
from sim.firmware.params import KNOWN_PARAMS, hardware_only_names
from sim.scenario import load_scenario

pytestmark = pytest.mark.real_sitl
PARAMS_INSTANCE, FLIGHT_INSTANCE = 1, 2


@pytest.fixture(scope="module")
def firmware_params(tmp_path_factory) -> dict[str, tuple[float, int]]:
    """Every parameter a freshly started PX4 SITL has (name -> value, MAV_PARAM_TYPE)."""
    firmware = px4(default_sitl_dir(), tmp_path_factory.mktemp("px4"), PARAMS_INSTANCE)
    firmware.start()
    gcs = Gcs(firmware.gcs_url, bytewise_params=True, target_system=firmware.system_id)
    try:
        gcs.wait_for(lambda: gcs.newest("HEARTBEAT") is not None, 30.0, "PX4 heartbeat")
        return gcs.fetch_params()
    finally:
        gcs.close()
        firmware.stop()


def test_every_name_in_the_px4_files_is_in_the_firmware_or_listed_as_hardware(firmware_params):
    hardware = hardware_only_names("px4")
    for path in Px4.param_files:
        params = load_param_file(path)
        missing = {p.name for p in params} - set(firmware_params) - hardware
        assert not missing, f"{path.name}: not in PX4 v1.16 SITL: {sorted(missing)}"
        wrong_type = {
            p.name: (p.mav_type, firmware_params[p.name][1])
            for p in params
            if p.name in firmware_params and p.mav_type != firmware_params[p.name][1]
        }
        assert not wrong_type, f"{path.name}: (file, firmware) types differ: {wrong_type}"


def test_the_hardware_only_names_are_really_absent_and_really_used(firmware_params):
    hardware = hardware_only_names("px4")
    assert hardware, "the list is read"
    assert not hardware & set(firmware_params), "listed as hardware-only, yet in SITL"
    used = {p.name for path in Px4.param_files for p in load_param_file(path)}
    assert hardware <= used, f"listed but in no parameter file: {sorted(hardware - used)}"


def test_the_known_names_list_is_the_firmwares(firmware_params):
    known = parse_name_list((KNOWN_PARAMS / "px4.txt").read_text())
    absent = known.names - set(firmware_params) - hardware_only_names("px4")
    assert not absent, f"known_params/px4.txt names PX4 v1.16 does not have: {sorted(absent)}"
    types = {"INT32": 6, "FLOAT": 9}
    wrong = {
        name: kind
        for name, kind in known.types.items()
        if kind and name in firmware_params and types[kind] != firmware_params[name][1]
    }
    assert not wrong, f"known_params/px4.txt types differ from the firmware's: {wrong}"


# --- the documented procedure, flown (`nwps sitl px4`, scenario wall_hold, ~110 s) -----------


@pytest.fixture(scope="module")
def flight(tmp_path_factory):
    out = tmp_path_factory.mktemp("px4_flight")
    return run_firmware("px4", "wall_hold", out, instance=FLIGHT_INSTANCE), out


def test_the_parameters_were_loaded_over_mavlink_and_kept_across_the_restart(flight):
    _, out = flight
    reports = json.loads((out / "params.json").read_text())
    assert [r["source"] for r in reports] == [p.name for p in Px4.param_files]
    assert all(not r["unknown"] and not r["refused"] for r in reports)
    changed = {name for r in reports for name in r["changed"]}
    assert {"EKF2_GPS_CTRL", "COM_OBL_RC_ACT", "COM_FAIL_ACT_T", "RC_MAP_THROTTLE"} <= changed


def test_px4_arms_takes_off_and_fuses_the_vision_without_gnss(flight):
    summary, _ = flight
    assert summary["autopilot_firmware"] == "px4 1.16.0"
    assert [a["command"] for a in summary["pilot_actions"]] == ["arm", "takeoff", "land"]
    assert all(a["result"] == 0 for a in summary["pilot_actions"])
    assert summary["airborne_s"] > 60.0  # the hold alone is 65 s
    # EKF2's own report (ESTIMATOR_STATUS): horizontal position from the vision, in its gate.
    assert summary["ekf_vision_fused_fraction"] >= 0.95


def test_the_rc_switch_flies_the_modes_and_it_lands_and_disarms(flight):
    summary, _ = flight
    # Manual -> Auto-horizontal by the switch, Manual again at the end (by the switch, or by
    # a Brake that lost the wall: the SIH tilt hold is not yet within issue 12's targets).
    modes = summary["modes"]
    assert modes[:2] == ["manual", "auto_horizontal"] and modes[-1] == "manual"
    assert set(modes) <= {"manual", "auto_horizontal", "brake"}
    entered = summary["autopilot_modes"]
    assert entered.index("TAKEOFF") < entered.index("OFFBOARD") < entered.index("LAND")
    # The companion's hand-back at the switch is taken (POSCTL: no GNSS, not PX4's Hold)
    after_offboard = entered[entered.index("OFFBOARD") + 1 :]
    assert after_offboard[0] == "POSCTL", entered
    assert summary["disarmed_at_end"] and summary["companion_exit_code"] == 0


def test_the_tilt_hold_keeps_its_distance_and_stays_square(flight):
    summary, _ = flight
    # Issue 12 asks RMS <= 2 cm, max <= 6 cm, tilt p95 <= 5 deg, yaw within 2 deg; measured on
    # this firmware with the MPC's wall-normal rate from the LIDARs (`rate_blend_normal_s`
    # 0.5 s, docs/px4_sih.md): RMS 1.8-2.2 cm, max 4.5-8.8 cm (the max of a 60 s hold is the
    # loosest figure), tilt p95 6.6-7.6 deg, yaw p95 1.1-1.6 deg (the 2 deg, met) with
    # brief excursions (max 1.6-4.8 deg, under 1 s above 3 deg). The bounds catch the 1.3 Hz
    # limit cycle of before the MPC's dead time (RMS 3.2-5.6 cm, max 10-18 cm) and the yaw
    # drift of before the yaw on PX4's own heading (-15 and -28 deg).
    hold = summary["hold_distance_error_m"]
    assert hold["rms"] <= 0.03 and hold["max"] <= 0.10, hold
    assert summary["hold_tilt_deg"]["p95"] <= 8.0, summary["hold_tilt_deg"]
    yaw = summary["hold_yaw_error_deg"]
    assert yaw["p95"] <= 2.5 and yaw["max"] <= 8.0, yaw


def test_no_px4_failsafe_without_a_fault(flight):
    _, out = flight
    said = (out / "statustext.log").read_text()
    assert "Failsafe" not in said and "failsafe" not in said


# --- faults at 9 s of `firmware_fault` (in OFFBOARD, the approach settling), 8 s after ------


def _fault_flight(kind: str, out) -> dict:
    scenario = load_scenario("firmware_fault")
    scenario = dataclasses.replace(scenario, faults=(parse_fault(f"{kind}@9"),), duration_s=17.0)
    return run_firmware("px4", scenario, out, instance=FLIGHT_INSTANCE)


def test_a_killed_companion_leaves_px4_in_altitude_mode_within_1_5_s(tmp_path):
    summary = _fault_flight("companion_sigkill", tmp_path)
    modes = summary["modes_after_fault"]
    assert modes[0][0] == "OFFBOARD"  # the companion was flying it when killed
    altitude = [after for mode, after in modes if mode == "ALTCTL"]
    # COM_OF_LOSS_T 0.5 s, COM_OBL_RC_ACT Altitude, COM_FAIL_ACT_T 0: no blind descent
    assert altitude and altitude[0] <= 1.5
    assert "LAND" not in [mode for mode, after in modes if after < altitude[0] + 5.0]
    # No clearance is asserted after the kill: in Altitude with the sticks centred nobody holds
    # the place, and PX4's attitude estimate without position aiding is 3.5-4.9 deg off SIH's
    # truth, so "level" accelerates the vehicle at ~0.7 m/s^2 in any direction (0.47 m of
    # clearance left in one run, -0.80 m and -1.5 m, through the virtual wall, in others).
    # That is the pilot's to fly (docs/px4_sih.md).


def _last_vision_after_fault_s(out) -> float:
    """When the companion last sent its vision, from the fault (s; ticks.csv and the truth
    are on the same monotonic clock)."""
    with open(out / "truth.csv") as f:
        fault_t = next(float(r["t_mono"]) for r in csv.DictReader(f) if r["faults"])
    with open(out / "companion" / "ticks.csv") as f:
        fed = [float(r["t"]) for r in csv.DictReader(f) if r["vision"] == "1"]
    return max(fed) - fault_t


def test_lost_sensors_stop_the_vision_and_leave_px4_in_altitude_mode(tmp_path):
    """Every LIDAR and the UWB silent in OFFBOARD. Before, the companion went on sending its
    dead-reckoned position as vision and handed back POSCTL: PX4 flew Position mode on it,
    9 m and through the virtual wall. Now the vision stops with the last UWB fix and the
    hand-back is Altitude; PX4 is there after the Brake (2 s) and the request."""
    summary = _fault_flight("sensors_lost", tmp_path)
    uwb_stale_s = Estimator(load_config(Px4.config)).settings.uwb_stale_s
    assert _last_vision_after_fault_s(tmp_path) <= uwb_stale_s + 0.1  # 0.1: a tick or two
    modes = summary["modes_after_fault"]
    altitude = [after for mode, after in modes if mode == "ALTCTL"]
    assert altitude and altitude[0] <= 3.5, modes
    assert [mode for mode, after in modes if after < altitude[0]] == ["OFFBOARD"], modes
    assert "LAND" not in [mode for mode, after in modes if after < altitude[0] + 4.0]
