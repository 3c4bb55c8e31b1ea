"""The real PX4 v1.16 SITL (SIH) from ../shared/sitl: the project's parameter names checked
against the firmware, and the documented procedure flown end to end with `nwps sitl px4`
(sim/firmware/command.py): parameters loaded over MAVLink, the companion's vision fused by
EKF2, arming and take-off from the scripted ground station, Manual -> Auto-horizontal ->
hold -> Manual by the RC switch, landing, disarm, clean exit.

Each test module starts its own PX4 in a temporary RUNDIR, on its own INSTANCE.
"""

from __future__ import annotations

import pytest

from companion.param_files import load_param_file, parse_name_list
from sim.firmware.autopilots import Px4
from sim.firmware.gcs import Gcs
from sim.firmware.launch import default_sitl_dir, px4
from sim.firmware.params import KNOWN_PARAMS, hardware_only_names

pytestmark = pytest.mark.real_sitl
PARAMS_INSTANCE = 1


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
