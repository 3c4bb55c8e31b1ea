"""The fault kinds of sim/faults.py, and the fault campaign (sim/campaigns/fault_campaign.py).

The pure tests check what each fault makes of a value against the driver or the mode logic
that must cope with it. The SITL tests (marked ``sitl``) run the campaign's --quick mode
once (three real-time runs of the companion, ~80 s) and check its files and, from the runs'
own logs, what the three faults did: a LIDAR port that vanishes and comes back, garbage on a
LIDAR line, a dead thruster; and fly the campaign's UWB multipath burst once (~25 s), which
the estimator rides out with the autopilot's accelerometer (unaided, the vehicle went along the
wall at 0.36-0.41 m/s).
"""

from __future__ import annotations

import csv
import json
import time

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.config import load_config
from flight_modes.rc import RcConfig, SwitchPosition, debouncer
from sensors.config import ConfigError
from sensors.geometry import GRAVITY_MPS2
from sensors.multilateration import multilaterate
from sensors.pozyx import anchors_ned
from sensors.readings import UwbRanges
from sensors.serial_readers import TfminiReader
from sensors.tfmini import TfminiParser, encode_frame
from sim.campaigns import fault_campaign
from sim.faults import (
    FLICKER_DWELL_S,
    FaultyTfmini,
    displaced_ranges,
    garbage_before,
    glitched_channels,
    gust_force_ned,
    lidar_reading,
    uwb_fix,
    uwb_ranges,
)
from sim.interfaces import RotorCommand
from sim.physics.vehicle import VehicleSim, rng_for
from sim.physics.world import along_wall, paper_lab
from sim.pilot import DEFAULT_CHANNELS, RcScript
from sim.scenario import Fault, load_scenario
from sim.summary import read_csv

CONFIG = load_config()
CLEARANCE_M = CONFIG.mpc.clearance_m
TOWARDS_WALL = np.array(paper_lab().wall().normal)

# --- pure: what each fault does -----------------------------------------------------------


def test_lidar_readings_under_each_fault():
    stuck, noisy = Fault(0, "lidar_stuck"), Fault(0, "lidar_noisy", magnitude=0.1)
    opening = Fault(0, "lidar_opening", magnitude=1.5)
    assert lidar_reading(stuck, 120, 900, (118, 800), 0.0) == (118, 800)
    assert lidar_reading(noisy, 120, 900, (0, 0), -2.0) == (100, 900)  # -2 sigma of 10 cm
    assert lidar_reading(opening, 120, 900, (0, 0), 0.0) == (270, 900)
    assert lidar_reading(opening, 1100, 900, (0, 0), 0.0) == (1200, 900)  # the sensor's limit
    assert lidar_reading(Fault(0, "lidar_dead"), 120, 900, (0, 0), 1.0) == (120, 900)


@given(
    frames=st.lists(st.tuples(st.integers(0, 1200), st.integers(0, 65535)), min_size=1),
    seed=st.integers(0, 2**16),
    cut=st.integers(1, 40),
)
def test_garbage_frames_are_all_dropped_and_counted_and_no_good_frame_lost(frames, seed, cut):
    rng = rng_for(seed, "garbage")
    stream = b""
    for distance, strength in frames:
        frame = encode_frame(distance, strength)
        stream += garbage_before(frame, rng) + frame
    parser = TfminiParser("tfmini")
    samples = []
    for start in range(0, len(stream), cut):  # any split of the bytes as a UART delivers them
        samples += parser.feed(stream[start : start + cut], 0.0)
    assert [s.strength for s in samples] == [strength for _, strength in frames]
    assert parser.frames_ok == len(frames)
    assert parser.frames_dropped == 2 * len(frames)  # a corrupt and a truncated one each


def test_switch_glitch_shows_both_other_positions_and_no_debounced_change():
    manual_h = RcScript([(0.0, {"mode_switch": "manual_horizontal"})]).channels_at(0.0)
    i = DEFAULT_CHANNELS.mode_switch - 1
    debounced = debouncer(RcConfig())
    for t in (0.0, 0.02, 0.04, 0.06):  # 3 samples over 50 ms accept a position
        debounced = debounced.update(t, manual_h[i])
    assert debounced.position == SwitchPosition.MANUAL_HORIZONTAL
    seen = set()
    for phase in (0.0, 0.007, 0.013):  # the companion samples RC at 50 Hz, at any phase
        state = debounced
        for k in range(150):  # 3 s of glitch
            t = phase + 0.02 * k
            us = glitched_channels(manual_h, t)[i]
            seen.add(us)
            state = state.update(0.08 + t, us)
            assert state.position == SwitchPosition.MANUAL_HORIZONTAL, (phase, t)
    assert seen == set(DEFAULT_CHANNELS.mode_us)
    assert FLICKER_DWELL_S < 3 * 0.02  # why: shorter than the 3-sample debounce at 50 Hz


def test_uwb_faults_move_fixes_and_ranges():
    fix = np.array([-1.2, 0.3, -1.5])
    bias = Fault(0, "uwb_bias_step", magnitude=0.3)
    spikes = Fault(0, "uwb_spikes", magnitude=1.0, rate_hz=2.0)
    moved = uwb_fix(fix, [bias], TOWARDS_WALL, None)
    assert np.allclose(moved, fix + [0.3, 0.0, 0.0])  # the wall is north of the room
    east = np.array([0.0, 1.0, 0.0])
    assert np.allclose(uwb_fix(fix, [spikes], TOWARDS_WALL, east), fix + east)
    assert np.allclose(uwb_fix(fix, [spikes], TOWARDS_WALL, None), fix)
    assert uwb_fix(None, [bias], TOWARDS_WALL, None) is None  # an outage stays one
    ranges = {1: 2.0, 2: 3.0}
    assert uwb_ranges(ranges, [bias], None) == {1: 2.3, 2: 3.3}
    assert uwb_ranges(ranges, [spikes], 2) == {1: 2.0, 2: 4.0}


def test_multipath_moves_every_fix_alike_along_the_wall_either_way():
    fix = np.array([-1.2, 0.3, -1.5])
    east, west = Fault(0, "uwb_multipath", magnitude=0.4), Fault(0, "uwb_multipath", magnitude=-0.4)
    # The wall is north of the room: to the right of a vehicle facing it is east.
    assert np.allclose(along_wall(TOWARDS_WALL), [0.0, 1.0, 0.0])
    assert np.allclose(uwb_fix(fix, [east], TOWARDS_WALL, None), fix + [0.0, 0.4, 0.0])
    assert np.allclose(uwb_fix(fix, [west], TOWARDS_WALL, None), fix - [0.0, 0.4, 0.0])
    bias = Fault(0, "uwb_bias_step", magnitude=0.3)
    assert np.allclose(uwb_fix(fix, [east, bias], TOWARDS_WALL, None), fix + [0.3, 0.4, 0.0])
    assert uwb_fix(None, [east], TOWARDS_WALL, None) is None


ANCHORS = anchors_ned(CONFIG.uwb)


@given(
    north=st.floats(-3.5, -0.8),
    east=st.floats(-1.5, 1.5),
    down=st.floats(-2.5, -0.5),
    shift=st.floats(-0.5, 0.5),
)
def test_multipath_ranges_agree_with_one_displaced_position(north, east, down, shift):
    """In ranges mode the burst must look like the tag elsewhere, not like one bad range the
    multilateration would reject: every anchor's range moves with the displaced tag."""
    tag = np.array([north, east, down])
    exact = {i: float(np.linalg.norm(tag - a)) for i, a in ANCHORS.items()}
    moved = displaced_ranges(exact, shift * along_wall(TOWARDS_WALL), tag, ANCHORS)
    ranges = UwbRanges(0.0, tuple(moved), tuple(moved.values()))
    fix = multilaterate(ranges, ANCHORS, initial_ned=tag)
    assert fix is not None and not fix.rejected_ids
    # Exact ranges: the solver's convergence (1 mm) is the tolerance.
    assert np.allclose(fix.position_ned, tag + [0.0, shift, 0.0], atol=1e-3)


def test_a_multipath_fault_is_signed_and_the_other_sizes_are_not(tmp_path):
    def load(kind: str):
        path = tmp_path / f"{kind}.toml"
        path.write_text(
            "duration_s = 5.0\n[pilot]\n[[pilot.keyframes]]\nt = 0.0\nthrottle = 0.5\n"
            f'[[faults]]\nt = 1.0\nkind = "{kind}"\nduration_s = 0.3\nmagnitude = -0.4\n'
        )
        return load_scenario(path, CONFIG)

    (fault,) = load("uwb_multipath").faults
    assert fault.magnitude == -0.4 and fault.duration_s == 0.3
    with pytest.raises(ConfigError, match="magnitude"):
        load("uwb_bias_step")


def test_a_gust_pushes_the_vehicle_towards_the_wall():
    vehicle = VehicleSim(CONFIG.vehicle, paper_lab(), seed=1, initial_position_ned=(-2, 0, -1.5))
    vehicle.external_force_ned = gust_force_ned([Fault(0, "gust", magnitude=3.0)], TOWARDS_WALL)
    hover = RotorCommand(0.0, 0.0, 0.0, vehicle.mass * GRAVITY_MPS2)
    for _ in range(500):  # 1 s
        truth = vehicle.step(hover, [0.0] * 4)
    # 3 N on 4.5 kg for 1 s: 0.33 m without drag; drag at < 0.7 m/s takes a few cm of it
    assert 0.25 < truth.position_ned[0] + 2.0 < 0.34


def test_a_lost_lidar_port_comes_back_on_its_path_and_the_reader_reconnects(tmp_path):
    device = FaultyTfmini("tfmini", tmp_path / "lidar0", rng_for(0, "t"))
    reader = TfminiReader(device.path)
    lost = (Fault(0, "lidar_port_lost", 1.0),)

    def frames_read(now: float) -> int:
        for k in range(20):  # the pty delivers asynchronously: send and poll a little
            device.send(120, 900)
            time.sleep(0.005)
            samples = reader.poll(now + 0.001 * k)
            if samples:
                return len(samples)
        return 0

    assert frames_read(0.0) == 1
    device.set_faults(lost)
    assert not (tmp_path / "lidar0").exists() and frames_read(1.0) == 0
    device.set_faults(())
    assert (tmp_path / "lidar0").is_symlink()
    assert frames_read(2.0) == 1  # reopened after reopen_interval_s (0.5 s of its clock)
    assert reader.disconnects == 1 and device.replugs == 1
    reader.close()
    device.close()


def test_the_campaign_finds_late_ticks_and_broken_rows(tmp_path):
    times = [4000.0 + 0.02 * k for k in range(50)] + [4001.2 + 0.02 * k for k in range(50)]
    lines = ["t,mode"] + [f"{t:.6g},manual" for t in times]
    lines.insert(30, "4000.59")  # a row cut short (a crash mid-write)
    path = tmp_path / "ticks.csv"
    path.write_text("\n".join(lines) + "\n")
    _, log = fault_campaign.tick_log(path, 0.02)
    assert log["unparsed_rows"] == 1 and log["rows"] == 101
    # 3 periods (60 ms) + the 10 ms resolution of its 2 decimals: only the 0.22 s step.
    assert [round(g["gap_s"], 2) for g in log["gaps"]] == [0.22]


@pytest.mark.parametrize(("waited_s", "whose"), [(0.2, "machine_gaps"), (0.1, "gaps")])
def test_a_late_tick_is_the_machines_only_if_the_companion_waited_for_a_cpu(
    tmp_path, waited_s, whose
):
    times = [4000.0 + 0.02 * k for k in range(50)] + [4001.2 + 0.02 * k for k in range(50)]
    ticks = tmp_path / "ticks.csv"
    ticks.write_text("t\n" + "".join(f"{t:.6g}\n" for t in times))
    # Run-queue samples every 10 ms; the 0.22 s gap (3.98 s .. 4.20 s) with waited_s of wait.
    samples = [(3999.0 + 0.01 * k, 0.0) for k in range(300)]
    waits = tmp_path / "waits.csv"
    waits.write_text(
        "t_mono,run_s,wait_s\n"
        + "".join(f"{t:.2f},0,{waited_s if t > 4001.1 else 0.0}\n" for t, _ in samples)
    )
    _, log = fault_campaign.tick_log(ticks, 0.02, waits)
    # 0.22 s less the wait against 3 periods + 10 ms: 0.02 s passes, 0.12 s does not.
    assert len(log[whose]) == 1 and log[whose][0]["run_queue_wait_s"] == pytest.approx(waited_s)
    other = "gaps" if whose == "machine_gaps" else "machine_gaps"
    assert log[other] == []


@pytest.mark.parametrize(("stall_s", "whose"), [(0.2, "machine_gaps"), (0.05, "gaps")])
def test_a_late_tick_is_the_machines_if_the_simulator_stood_still_too(tmp_path, stall_s, whose):
    times = [4000.0 + 0.02 * k for k in range(50)] + [4001.2 + 0.02 * k for k in range(50)]
    ticks = tmp_path / "ticks.csv"
    ticks.write_text("t\n" + "".join(f"{t:.6g}\n" for t in times))
    # The simulator's rows every 20 ms, none for stall_s inside the companion's 0.22 s gap
    # (4000.98 .. 4001.2): that much of it both processes were frozen.
    before = np.arange(4000.0, 4001.0, 0.02)
    sim = np.concatenate([before, np.arange(before[-1] + stall_s, 4002.0, 0.02)])
    _, log = fault_campaign.tick_log(ticks, 0.02, bystander=sim)
    # 0.22 s less the stall beyond the simulator's own 20 ms period (0.18 s or 0.03 s)
    # against 3 periods + 10 ms: 0.04 s passes, 0.19 s does not.
    assert len(log[whose]) == 1
    assert log[whose][0]["bystander_stall_s"] == pytest.approx(stall_s - 0.02, abs=1e-6)
    other = "gaps" if whose == "machine_gaps" else "machine_gaps"
    assert log[other] == []


# --- SITL: the campaign's quick mode ------------------------------------------------------


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("faults")
    fault_campaign.campaign(out, quick=True)
    return out


def ticks_of(quick, case: str) -> tuple[list[dict], float, float]:
    """A quick run's tick rows (strings) and the fault's onset and end on their clock."""
    run = quick / "auto_horizontal" / case
    truth = read_csv(run / "truth.csv")
    fault = next(c for c in fault_campaign.CASES if c.name == case).faults[0]
    onset, end = np.interp([fault.t, fault.t + fault.duration_s], truth["t"], truth["t_mono"])
    with open(run / "companion" / "ticks.csv", newline="") as f:
        return list(csv.DictReader(f)), float(onset), float(end)


@pytest.mark.sitl
def test_quick_campaign_writes_its_files_and_every_fault_is_survived(quick):
    report = json.loads((quick / "faults.json").read_text())
    assert report["quick"] is True
    results = report["results"]
    assert [r["case"] for r in results] == list(fault_campaign.QUICK)
    table = (quick / "faults.md").read_text().splitlines()
    for r in results:
        assert any(f"| {r['case']} |" in line for line in table)
        if not r["valid"]:
            continue  # skipped below: the simulator itself did not keep real time
        checks = r["checks"]  # the targets, each judged by the campaign
        assert checks["clearance"] and checks["contact_speed"] and checks["tilt"], r
        assert checks["no_crash"] and r["log"]["unparsed_rows"] == 0, r
        # A tick late by more than 3 periods on this shared 2-core machine is the scheduler's
        # doing (the campaign reports it); a hang, e.g. a blocking reconnect, would be longer.
        assert r["log"]["max_gap_s"] < 0.5, r["log"]
    _skip_invalid(results)


@pytest.mark.sitl
def test_lidar_port_lost_is_reconnected_and_the_estimate_kept(quick):
    _skip_invalid([_result(quick, "lidar_port_lost")])
    rows, onset, end = ticks_of(quick, "lidar_port_lost")
    during = [r for r in rows if onset + 0.1 < float(r["t"]) < end]
    # The reader reopens every 0.5 s; a second of slack for the estimator to take it back.
    after = [r for r in rows if end + 1.5 < float(r["t"]) < end + 4.0]
    assert during and after
    assert all(r["lidars_used"][0] == "0" for r in during)  # LIDAR 1 gone ...
    assert sum(r["lidars_used"][0] == "1" for r in after) > 0.9 * len(after)  # ... and back
    assert all(r["healthy"] == "1" and r["mode"] == "auto_horizontal" for r in during + after)


@pytest.mark.sitl
def test_lidar_garbage_is_dropped_and_the_hold_kept(quick):
    _skip_invalid([_result(quick, "lidar_garbage")])
    rows, onset, end = ticks_of(quick, "lidar_garbage")
    during = [r for r in rows if onset < float(r["t"]) < end]
    assert during
    assert all(r["mode"] == "auto_horizontal" and r["healthy"] == "1" for r in during)
    # Every garbage frame fails its checksum, so LIDAR 1 stays in use (the estimator may
    # leave out a single noisy reading, hence 90 %).
    assert sum(r["lidars_used"][0] == "1" for r in during) > 0.9 * len(during)
    result = _result(quick, "lidar_garbage")
    assert result["failsafes"] == [] or result["failsafes"] == ["deadline_missed"]


@pytest.mark.sitl
def test_a_stuck_thruster_degrades_the_hold_gracefully(quick):
    _skip_invalid([_result(quick, "thruster_stuck")])
    run = quick / "auto_horizontal" / "thruster_stuck"
    log, truth = read_csv(run / "log.csv"), read_csv(run / "truth.csv")
    start, end = fault_campaign.FAULT_T, fault_campaign.FAULT_T + 4.0
    # The force decays with the thruster's 0.05 s lag: after 0.5 s, e^-10 of at most 5 N.
    lagged = (truth["t"] >= start + 0.5) & (truth["t"] < end)
    assert np.max(np.abs(truth["u1"][lagged])) > 0.01  # x_left commanded ...
    assert np.max(np.abs(truth["f1"][lagged])) < 1e-3  # ... and giving nothing
    during = (log["truth_t"] >= start) & (log["truth_t"] < end)
    error = log["truth_wall_distance_m"][during] - log["ref_distance_m"][during]
    # One x thruster left (half the force along the wall normal, and a yaw moment): the hold
    # may sag, but stays within 10 cm (a quarter of the 0.4 m of tool gap at 1.2 m) ...
    assert np.all(np.isfinite(error)) and np.max(np.abs(error)) < 0.1
    # ... and the tool never comes closer than the clearance.
    assert np.min(truth["tool_clearance_m"]) >= CLEARANCE_M


# --- SITL: one UWB multipath burst ----------------------------------------------------------


@pytest.fixture(scope="module")
def multipath(tmp_path_factory):
    case = next(c for c in fault_campaign.CASES if c.name == "uwb_multipath")
    return fault_campaign.run_case(case, "auto_horizontal", tmp_path_factory.mktemp("multipath"))


@pytest.mark.sitl
def test_a_uwb_multipath_burst_does_not_fly_the_vehicle_along_the_wall(multipath):
    """The hour soak's failure: a burst of consistent UWB fixes 0.4 m off along the wall for
    0.3 s (~7 fixes at 25 Hz), each inside the Kalman gate, in the Auto-horizontal hold."""
    _skip_invalid([multipath])
    checks = multipath["checks"]
    assert checks["clearance"] and checks["contact_speed"] and checks["tilt"], multipath
    assert multipath["failsafes"] in ([], ["deadline_missed"]), multipath["failsafes"]
    # The campaign's target for the case (its comment says why): the vehicle along the wall
    # no faster than the pilot's full-stick traverse from the onset to 3 s after the end.
    assert multipath["max_along_wall_speed_mps"] <= 0.3, multipath["max_along_wall_speed_mps"]
    assert checks["along_wall_speed"]


def _result(quick, case: str) -> dict:
    results = json.loads((quick / "faults.json").read_text())["results"]
    return next(r for r in results if r["case"] == case)


def _skip_invalid(results: list[dict]) -> None:
    """A run whose simulator fell behind real time (an overloaded machine) tests nothing."""
    invalid = [f"{r['case']} ({r['simulator_max_gap_s']:.2f} s)" for r in results if not r["valid"]]
    if invalid:
        pytest.skip(f"simulator not real-time in {', '.join(invalid)}: rerun on an idle machine")


def test_standing_still_is_measured_up_to_the_last_row_whatever_the_window():
    from sim.campaigns.fault_campaign import BYSTANDER_PERIOD_S, _stood_still

    rows = np.array([0.0, 0.02, 0.04, 0.54, 0.56])  # one 0.5 s gap
    gap = 0.5 - BYSTANDER_PERIOD_S
    assert _stood_still(rows, 0.0, 0.6) == pytest.approx(gap)
    assert _stood_still(rows, 0.0, 9.0) == pytest.approx(gap)  # a window past the last row
    assert _stood_still(rows, 0.3, 9.0) == pytest.approx(0.54 - 0.3)
