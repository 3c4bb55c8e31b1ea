"""The pure parts of the real-firmware runner (sim/firmware/), without a firmware: parameter
encoding, the loader's report, the pilot's clock that waits for the autopilot, the fault
option, the hold figures of the summary."""

from __future__ import annotations

import dataclasses
import math
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.param_files import Param
from companion.usage import UsageError
from sim.firmware.command import RunError, _wait_until_settled, parse_fault, run_firmware
from sim.firmware.gcs import decode_param, encode_param
from sim.firmware.params import load_params
from sim.firmware.pilot import FirmwarePilot, PilotError
from sim.scenario import load_scenario
from sim.summary import hold_figures


def _quiet_or_number(value: int) -> bool:
    """Bytes that are a signalling NaN as a float32 come back quieted from any Python float
    (so from pymavlink too): no PX4 parameter has such a value (|v| >= 2**22 and negative)."""
    bits = value & 0xFFFFFFFF
    return (bits & 0x7F800000) != 0x7F800000 or bool(bits & 0x400000) or not bits & 0x7FFFFF


@given(st.integers(-(2**31), 2**31 - 1).filter(_quiet_or_number), st.sampled_from([1, 2, 4, 6]))
def test_px4_integer_parameters_travel_as_their_bytes(value, mav_type):
    raw = encode_param(value, mav_type, bytewise=True)
    assert decode_param(raw, mav_type, bytewise=True) == value
    assert encode_param(value, mav_type, bytewise=False) == float(value)  # ArduPilot


class FakeGcs:
    """Holds parameters; refuses to change the ones in ``stuck``."""

    def __init__(self, have, stuck=()):
        self.have, self.stuck, self.sets = dict(have), set(stuck), []

    def set_param(self, name, value, mav_type):
        self.sets.append(name)
        if name not in self.stuck:
            self.have[name] = (value, mav_type)
        return self.have[name][0]


def test_the_loader_sets_what_differs_and_reports_the_rest():
    have = {"EKF2_EV_CTRL": (0.0, 6), "EKF2_EVP_NOISE": (0.1, 9), "COM_RC_IN_MODE": (1.0, 6),
            "NAV_RCL_ACT": (3.0, 6)}  # fmt: skip
    gcs = FakeGcs(have, stuck={"COM_RC_IN_MODE"})
    params = [Param("EKF2_EV_CTRL", 1, 1, ""), Param("EKF2_EVP_NOISE", 0.1, 2, ""),
              Param("COM_RC_IN_MODE", 0, 3, ""), Param("NAV_RCL_ACT", 3, 4, ""),
              Param("SER_TEL2_BAUD", 921600, 5, ""), Param("NO_SUCH_PARAM", 1, 6, "")]  # fmt: skip
    report = load_params(gcs, params, autopilot="px4", source="f.params", have=have)
    assert report.changed == {"EKF2_EV_CTRL": (0.0, 1)}
    assert sorted(report.unchanged) == ["EKF2_EVP_NOISE", "NAV_RCL_ACT"]  # float32 or equal
    assert report.hardware_only == ["SER_TEL2_BAUD"]  # sitl_configs/known_params list
    assert report.unknown == ["NO_SUCH_PARAM"] and not report.ok
    assert report.refused == {"COM_RC_IN_MODE": (0, 1.0)}
    assert "NO_SUCH_PARAM" in report.problems() and "COM_RC_IN_MODE = 1" in report.problems()
    assert "SER_TEL2_BAUD" not in gcs.sets and "NO_SUCH_PARAM" not in gcs.sets


class FakeAutopilot:
    """Arms and finishes its take-off only after a delay, as a real one does."""

    name = "px4"
    throttle_centred_until_airborne = False

    def __init__(self, clock, arm_after_s=0.3, takeoff_s=0.6, refuse=()):
        self.clock, self.arm_after_s, self.takeoff_s = clock, arm_after_s, takeoff_s
        self.refuse, self.sent = set(refuse), []
        self._armed_at = self._took_off_at = math.inf

    def _do(self, what, then=None):
        self.sent.append((what, self.clock()))
        return 4 if what in self.refuse else 0

    def arm(self, gcs):
        self._armed_at = self.clock() + self.arm_after_s
        return self._do("arm")

    def armed(self, gcs):
        return self.clock() >= self._armed_at

    def takeoff(self, gcs, climb_m, param_types):
        self.climb_m = climb_m
        self._took_off_at = self.clock() + self.takeoff_s
        return self._do("takeoff")

    def takeoff_done(self, gcs):
        return self.clock() >= self._took_off_at

    def land(self, gcs):
        return self._do("land")

    def disarm(self, gcs):
        return self._do("disarm")


class RcGcs:
    def __init__(self, clock):
        self.clock, self.rc, self.statustexts = clock, [], [(0.0, 2, "Arming denied")]

    def rc_override(self, channels):
        self.rc.append((self.clock(), channels[4]))


def short_flight():
    scenario = load_scenario("firmware_fault")
    return scenario.__class__(**{**vars(scenario), "duration_s": 4.0})


def test_the_scenario_clock_waits_for_armed_and_for_the_take_off():
    import time

    gcs = RcGcs(time.monotonic)
    autopilot = FakeAutopilot(time.monotonic)
    pilot = FirmwarePilot(short_flight(), gcs, autopilot, {})
    start = time.monotonic()
    pilot.play()
    took = time.monotonic() - start
    assert [a["command"] for a in pilot.log] == ["arm", "takeoff"]
    assert pilot.log[0]["waited_s"] >= 0.3 and pilot.log[1]["waited_s"] >= 0.6
    assert took >= 4.0 + 0.3 + 0.6  # the scenario's 4 s plus the waits
    assert autopilot.climb_m == pytest.approx(1.5 - 0.3)  # above home: 0.3 m is the rest height
    during = [t for t, _ in gcs.rc if autopilot.sent[0][1] < t < autopilot.sent[1][1]]
    assert len(during) >= 4  # the transmitter went on while arming waited


class ThrottleGcs(RcGcs):
    def rc_override(self, channels):
        self.rc.append((self.clock(), channels[2]))  # RC 3: the throttle


@pytest.mark.parametrize("centred", [False, True])
def test_arducopters_pilot_keeps_the_throttle_centred_until_the_take_off_has_finished(centred):
    """The final test arms with the throttle at the bottom; on ArduCopter a NAV_TAKEOFF after
    that never leaves the ground (its motors had not spooled up: ArduPilot PR #34440), so the
    transmitter sends it centred until the take-off has finished; PX4 gets the scenario's."""
    import dataclasses
    import time

    scenario = dataclasses.replace(load_scenario("final_test"), duration_s=3.0)
    gcs, autopilot = ThrottleGcs(time.monotonic), FakeAutopilot(time.monotonic)
    autopilot.throttle_centred_until_airborne = centred
    FirmwarePilot(scenario, gcs, autopilot, {}).play()
    took_off = autopilot._took_off_at
    before = {us for t, us in gcs.rc if t < took_off - 0.06}
    after = [us for t, us in gcs.rc if t > took_off + 0.06]
    assert before == ({1500} if centred else {1000, 1800})  # the scenario: 0, then 0.8 at 1 s
    assert after and after[0] == 1800 and after[-1] == 1500  # 0.8 climbing, 0.5 from 2.4 s


def test_a_refused_action_ends_the_flight_naming_it_and_the_autopilots_words():
    import time

    pilot = FirmwarePilot(short_flight(), RcGcs(time.monotonic),
                          FakeAutopilot(time.monotonic, refuse={"arm"}), {})  # fmt: skip
    with pytest.raises(PilotError, match=r"arm at t=0\.5 s: arm refused .*Arming denied"):
        pilot.play()


def test_faults_parse_or_name_what_is_wrong():
    assert (parse_fault("companion_sigkill@14").kind, parse_fault("rc_lost@3.5").t) == (
        "companion_sigkill",
        3.5,
    )
    for bad in ("gust@3", "rc_lost", "rc_lost@x", "rc_lost@-1"):
        with pytest.raises(UsageError, match="KIND@T"):
            parse_fault(bad)


def test_sensor_faults_are_for_the_virtual_world_only(tmp_path):
    """Our physics makes the sensors in the runner, not in the companion's virtual world:
    refused before anything starts."""
    scenario = dataclasses.replace(
        load_scenario("firmware_fault"), faults=(parse_fault("sensors_lost@14"),)
    )
    with pytest.raises(UsageError, match="sensors_lost.*--physics builtin"):
        run_firmware("px4", scenario, tmp_path, physics="nwps")
    assert not (tmp_path / "firmware").exists()


def test_hold_figures_measure_along_wall_motion_yaw_and_tilt_from_each_holds_start():
    t = np.arange(0.0, 20.0, 0.1)
    truth = {"t_mono": t, "n": -1.0 + 0 * t, "e": 0.01 * t, "yaw": np.radians(1.0) + 0 * t,
             "roll": np.radians(3.0) + 0 * t, "pitch": 0 * t}  # fmt: skip
    hold = np.concatenate([t[(t >= 2) & (t < 6)], t[(t >= 10) & (t < 12)]])
    figures = hold_figures(hold, truth, (1.0, 0.0, 0.0))
    assert figures["along_wall_error_m"]["max"] == pytest.approx(0.04, abs=0.002)  # 4 s
    assert figures["hold_yaw_error_deg"]["max"] == pytest.approx(1.0)
    assert figures["hold_yaw_error_deg"]["p95"] == pytest.approx(1.0)
    assert figures["hold_tilt_deg"]["p95"] == pytest.approx(3.0)
    facing_east = hold_figures(hold, {**truth, "yaw": np.radians(91.0) + 0 * t}, (0, 1, 0))
    assert facing_east["hold_yaw_error_deg"]["max"] == pytest.approx(1.0)
    assert facing_east["along_wall_error_m"]["max"] == pytest.approx(0.0, abs=1e-9)  # north


def test_hold_figures_of_no_hold_are_nan():
    empty = hold_figures(np.array([]), {"t_mono": np.arange(3.0), **{
        k: np.zeros(3) for k in ("n", "e", "yaw", "roll", "pitch")}}, (1, 0, 0))  # fmt: skip
    assert math.isnan(empty["along_wall_error_m"]["rms"]) and math.isnan(
        empty["hold_tilt_deg"]["p95"]
    )


def test_an_exited_companion_is_seen_and_left_for_wait4_to_reap():
    import os
    import subprocess
    import time

    from sim.firmware.command import _exited

    process = subprocess.Popen(["sleep", "0.2"])
    assert not _exited(process)
    deadline = time.monotonic() + 5.0
    while not _exited(process) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert _exited(process)
    pid, status, _usage = os.wait4(process.pid, 0)  # still there to reap, with its usage
    assert pid == process.pid and os.waitstatus_to_exitcode(status) == 0


def test_the_companion_finds_the_scenario_by_name_or_by_file(tmp_path):
    from sim.firmware.command import _reference

    assert _reference(load_scenario("wall_hold")) == "wall_hold"
    own = tmp_path / "my_hold.toml"
    own.write_text(Path(load_scenario("wall_hold").source).read_text())
    assert _reference(load_scenario(str(own))) == str(own)


def test_only_companion_faults_go_to_the_runner_and_rc_lost_silences_the_transmitter():
    import dataclasses
    import time

    from sim.scenario import Fault

    faults = (Fault(1.0, "rc_lost", 1.0), Fault(2.5, "companion_sigkill"))
    scenario = dataclasses.replace(short_flight(), actions=(), faults=faults)
    gcs, told = RcGcs(time.monotonic), []
    pilot = FirmwarePilot(scenario, gcs, FakeAutopilot(time.monotonic), {}, on_fault=told.append)
    start = time.monotonic()
    pilot.play()
    assert told == ["companion_sigkill"]
    sent = [t - start for t, _ in gcs.rc]
    assert not [t for t in sent if 1.05 < t < 1.95]  # the transmitter fell silent
    assert [t for t in sent if t < 1.0] and [t for t in sent if t > 2.05]


def test_a_physics_without_wall_contact_summarises_as_nan_quietly():
    import warnings

    from sim.summary import _nanmax

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert math.isnan(_nanmax(np.array([math.nan, math.nan])))
        assert _nanmax(np.array([math.nan, 0.2, 0.1])) == 0.2


def test_the_restart_waits_until_the_parameter_file_has_settled(tmp_path):
    # PX4 saves again after a change: an empty file, then two writes 0.3 s apart. The wait
    # returns only once the file is non-empty and unchanged for the quiet time after the last.
    path = tmp_path / "parameters.bson"
    path.write_bytes(b"")

    def saves():
        for data in (b"x" * 10, b"y" * 328):
            time.sleep(0.3)
            path.write_bytes(data)

    writer = threading.Thread(target=saves)
    writer.start()
    _wait_until_settled(path, quiet_s=0.5, timeout_s=5.0)
    size_when_settled = path.stat().st_size  # before join: the last write had come
    writer.join()
    assert size_when_settled == 328


def test_a_parameter_file_left_empty_is_an_error_naming_it(tmp_path):
    path = tmp_path / "parameters.bson"
    path.write_bytes(b"")
    with pytest.raises(RunError, match="parameters.bson did not settle"):
        _wait_until_settled(path, quiet_s=0.2, timeout_s=0.6)
