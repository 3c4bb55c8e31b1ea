"""The real ArduCopter 4.7.0-dev SITL (../shared/sitl, sim.firmware.launch): what the mock
ArduCopter cannot prove. One SITL for the module (about 12 s to boot and load), configured as
`nwps sitl ardupilot` does it (sim.firmware.command.configure_firmware): the thruster script
in RUNDIR/scripts, the project's parameter files loaded over MAVLink, a restart, and a second
load for the names that exist only after it (VISO_*).

- every name of sitl_configs/ardupilot_nwps.parm exists in the firmware (an unknown one is a
  failure naming it);
- the thruster script: the companion's own link and backend (a subprocess, as component 191 of
  the vehicle's system) drive SERVO9-12; after its SIGKILL the outputs are back at 1500 us
  within the script's 200 ms plus a SERVO_OUTPUT_RAW period and scheduling slack, and the
  script hands GUIDED_NOGPS to the pilot (LOITER: disarmed, ArduCopter skips its position
  check; in flight it needs the EKF's position, else the script takes ALT_HOLD);
- RC loss without overrides: ArduPilot's radio failsafe acts, and SYS_STATUS's RC receiver bit
  (what the companion watches) drops, while RC_CHANNELS go on with the last values.

The flight end to end is tests/test_ardupilot_flight.py.

Skipped only when ../shared/sitl is absent. NWPS_SITL_INSTANCE moves the ports (default 2).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from companion.link import rc_receiver_health
from companion.param_files import load_param_file
from sim.firmware.autopilots import ArduPilot
from sim.firmware.command import configure_firmware
from sim.firmware.gcs import Gcs, mav
from sim.firmware.launch import Firmware, default_sitl_dir

pytestmark = pytest.mark.real_sitl

REPO = Path(__file__).resolve().parents[1]
CONFIG = REPO / "sitl_configs" / "x930_ardupilot.toml"
INSTANCE = int(os.environ.get("NWPS_SITL_INSTANCE", "2"))
GUIDED_NOGPS, LOITER, STABILIZE = 20, 5, 0
SCRIPT_TIMEOUT_S = 0.2  # nwps_thrusters.lua TIMEOUT_MS
COMPANION_TIMEOUT_S = 1.5  # nwps_thrusters.lua COMPANION_TIMEOUT_MS
SLACK_S = 0.1  # scheduling on a loaded 2-core machine
SERVO_RATE_HZ = 20.0
COMMANDS = (0.5, -0.5, 0.25, -1.0)
PULSES = [round(1500 + 500 * u) for u in COMMANDS]

# The companion's own link and thruster backend, streaming COMMANDS at 50 Hz until killed.
FEEDER = f"""
import asyncio, dataclasses, sys
from companion.config import load_config
from companion.link import AutopilotLink
from companion.outputs import make_thruster_output

async def main():
    config = load_config({str(CONFIG)!r})
    settings = dataclasses.replace(config.link, url=sys.argv[1])
    link = AutopilotLink(settings.url, settings=settings)
    await link.connect(20.0)
    output = make_thruster_output(config, link)
    while True:
        output.send({COMMANDS!r})
        await asyncio.sleep(0.02)

asyncio.run(main())
"""


@pytest.fixture(scope="module")
def sitl(tmp_path_factory):
    out = tmp_path_factory.mktemp("ardupilot")
    firmware = Firmware("ardupilot", default_sitl_dir(), out / "firmware", INSTANCE)
    gcs = None
    try:  # RunError naming every parameter the firmware lacks after the second load
        gcs, params, version = configure_firmware(firmware, ArduPilot(), out)
        yield firmware, gcs, params, version
    finally:
        if gcs is not None:
            gcs.close()
        firmware.stop()


def test_every_parameter_of_the_parm_files_is_in_the_firmware(sitl):
    firmware, gcs, params, version = sitl
    assert version == "ardupilot 4.7.0"
    for path in ArduPilot.param_files:
        for p in load_param_file(path):
            assert params[p.name][0] == pytest.approx(p.value, rel=1e-6), (path.name, p.name)
    assert "MAV_GCS_SYSID" in params and "SYSID_MYGCS" not in params  # 4.7's rename
    assert "MAV2_RAW_SENS" in params and "SR2_RAW_SENS" not in params
    assert firmware.alive


def _servos(gcs: Gcs):
    samples: list[tuple[float, list[int]]] = []
    gcs.listen(
        "SERVO_OUTPUT_RAW",
        lambda m, t: samples.append((t, [getattr(m, f"servo{i}_raw") for i in range(9, 13)])),
    )
    gcs.request_interval(mav.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW, SERVO_RATE_HZ)
    return samples


def _mode(gcs: Gcs) -> int:
    return gcs.newest("HEARTBEAT").custom_mode


def test_a_killed_companion_stops_the_thrusters_and_hands_back_to_the_pilot(sitl):
    firmware, gcs, _, _ = sitl
    samples = _servos(gcs)
    # the script runs: it holds the outputs' Script 1-4 functions at trim (else no pulse, 0)
    gcs.wait_for(lambda: samples and samples[-1][1] == [1500] * 4, 10, "the thruster script")
    # ArduCopter 4.7 takes GUIDED_NOGPS disarmed on the ground: why the companion must not ask
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, GUIDED_NOGPS) == mav.MAV_RESULT_ACCEPTED
    gcs.wait_for(lambda: _mode(gcs) == GUIDED_NOGPS, 3, "GUIDED_NOGPS")
    url = f"tcpout://127.0.0.1:{5763 + 10 * firmware.instance}"
    feeder = subprocess.Popen([sys.executable, "-c", FEEDER, url], cwd=REPO)
    try:
        gcs.wait_for(lambda: samples and samples[-1][1] == PULSES, 30, "thrusters driven")
        time.sleep(1.0)
        feeder.send_signal(signal.SIGKILL)
        killed = time.monotonic()
        feeder.wait(5)
        gcs.wait_for(lambda: samples[-1][0] > killed + 1.0, 5, "outputs after the kill")
        gcs.wait_for(lambda: _mode(gcs) != GUIDED_NOGPS, 3, "hand-back")
        handed_back = time.monotonic()
    finally:
        feeder.kill()
        feeder.wait(5)
    period = 1.0 / SERVO_RATE_HZ
    before = [s for t, s in samples if killed - 0.5 < t < killed]
    assert before and all(s == PULSES for s in before)
    stopped = next(t for t, s in samples if t > killed and s == [1500] * 4)
    assert stopped - killed <= SCRIPT_TIMEOUT_S + period + SLACK_S
    assert all(s == [1500] * 4 for t, s in samples if t >= stopped)
    assert _mode(gcs) == LOITER
    assert handed_back - killed <= COMPANION_TIMEOUT_S + 1.0 + SLACK_S  # 1 Hz heartbeat
    assert any("companion lost, LOITER" in text for _, _, text in gcs.statustexts)
    assert gcs.command(mav.MAV_CMD_DO_SET_MODE, 1, STABILIZE) == mav.MAV_RESULT_ACCEPTED


def test_rc_loss_shows_in_sys_status_while_rc_channels_go_on(sitl):
    _, gcs, _, _ = sitl
    rc: list[float] = []
    gcs.listen("RC_CHANNELS", lambda m, t: rc.append(t))
    gcs.request_interval(mav.MAVLINK_MSG_ID_RC_CHANNELS, 20.0)
    gcs.request_interval(mav.MAVLINK_MSG_ID_SYS_STATUS, 5.0)

    def receiver_ok():
        status = gcs.newest("SYS_STATUS", 0.5)
        return None if status is None else rc_receiver_health(status.to_dict())

    gcs.wait_for(lambda: receiver_ok() is True, 5, "RC receiver healthy")
    try:
        gcs.set_param("SIM_RC_FAIL", 1, mav.MAV_PARAM_TYPE_INT8)  # the receiver: no pulses
        lost = time.monotonic()
        gcs.wait_for(lambda: receiver_ok() is False, 5, "RC receiver reported lost")
        seen = time.monotonic()
        gcs.wait_for(lambda: any("Radio Failsafe" in x[2] for x in gcs.statustexts), 3, "FS")
    finally:
        gcs.set_param("SIM_RC_FAIL", 0, mav.MAV_PARAM_TYPE_INT8)
    assert seen - lost <= 1.0 + 1.0 + SLACK_S  # RC_FS_TIMEOUT 1 s, then one 5 Hz SYS_STATUS
    during = [t for t in rc if lost + 0.5 < t < seen]
    assert len(during) >= 0.5 * 20 * (seen - lost - 0.5)  # still streaming (stale values)
    gcs.wait_for(lambda: receiver_ok() is True, 5, "RC receiver back")
