"""The whole companion (`nwps run` as its own process) against the simulator over loopback
MAVLink and pseudo-terminals, in real time: the final test, the mode switch, each failsafe.

Each run's truth (truth.csv: the simulator, incl. the autopilot's mode and the thruster
commands the vehicle actually gets) and the companion's own logs (ticks.csv, events.jsonl)
are checked. Tolerances: the hold error against the issue's 2 cm RMS; the tool clearance
against [mpc].clearance_m minus 1 cm (the MPC's clearance constraint is soft, so a gust may
dent it by millimetres); "thrusters zero" as |command| < 1e-9 (the companion sends exact
zeros); reaction times from the configured timeouts plus a second of slack for the 1 Hz
heartbeat that carries the autopilot's mode.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from companion.config import DEFAULT_CONFIG, dump_toml, load_config
from sim.scenario import Fault, load_scenario
from sim.sitl_command import run_sitl
from sim.summary import read_csv

pytestmark = pytest.mark.sitl

CONFIG = load_config()
CLEARANCE_M = CONFIG.mpc.clearance_m
FAULT_T = 10.0  # hold_near_wall holds 1.5 m from the wall from about 8 s
SLACK_S = 1.0


@dataclasses.dataclass
class Run:
    summary: dict
    truth: dict
    ticks: dict
    events: list[dict]

    def truth_after(self, t: float) -> np.ndarray:
        return self.truth["t"] >= t

    def autopilot_modes(self, mask) -> set[str]:
        return {m for m, keep in zip(self.truth["mode"], mask, strict=True) if keep}

    def max_thruster_command(self, mask) -> float:
        u = np.column_stack([self.truth[f"u{i}"] for i in range(1, 5)])
        return float(np.max(np.abs(u[mask]))) if mask.any() else 0.0

    def failsafes(self) -> list[str]:
        return [e["reason"] for e in self.events if e["kind"] == "failsafe"]


def fly(tmp_path: Path, scenario: str, *, faults=(), config: dict | None = None) -> Run:
    config_path = None
    if config is not None:
        data = tomllib.loads(DEFAULT_CONFIG.read_text())
        for section, values in config.items():
            data.setdefault(section, {}).update(values)
        config_path = tmp_path / "vehicle.toml"
        config_path.write_text(dump_toml(data))
    base = load_scenario(scenario, load_config(config_path))
    summary = run_sitl(
        dataclasses.replace(base, faults=tuple(faults)), tmp_path, config_path=config_path
    )
    events = [
        json.loads(line)
        for line in (tmp_path / "companion" / "events.jsonl").read_text().splitlines()
    ]
    return Run(
        summary,
        read_csv(tmp_path / "truth.csv"),
        read_csv(tmp_path / "companion" / "ticks.csv"),
        events,
    )


def test_final_test_holds_at_the_wall_without_tilting(tmp_path):
    run = fly(tmp_path, "final_test")
    s = run.summary
    assert s["companion_exit_code"] == 0
    assert s["modes"][:3] == ["manual", "auto_horizontal", "manual"]
    # A solve that misses its deadline on a loaded machine is handled (the PD fallback for
    # that tick) and counted; nothing else may happen.
    assert set(run.failsafes()) <= {"deadline_missed"}
    assert s["hold_distance_error_m"]["rms"] <= 0.02
    assert s["hold_distance_error_m"]["samples"] > 500  # the 20 s hold at 50 Hz, settled
    held = np.nanmedian(run.ticks["ref_distance_m"])
    assert held == pytest.approx(1.0, abs=0.05)  # the paper: 1 m from the wall, tool 0.2 m
    assert 0 < CLEARANCE_M - 0.01 <= s["min_tool_clearance_m"]
    assert s["max_contact_speed_mps"] == 0.0
    assert s["max_tilt_deg"] <= 1.0
    assert s["wall_distance_error_nwps_m"]["p95"] <= 0.03  # issue 2's approach target
    assert s["wall_distance_error_uwb_m"]["mean"] > 3 * s["wall_distance_error_nwps_m"]["mean"]
    # PX4 wants 30-50 Hz of external vision: one estimate per 50 Hz tick while the estimate is
    # healthy. Counted, not timed (the rate itself is reported in the summary).
    healthy_ticks = int(np.nansum(run.ticks["healthy"]))
    assert healthy_ticks > 2000 and s["vision_messages"] >= 0.95 * healthy_ticks
    assert {"HOLD", "AUTO_LOITER"} & run.autopilot_modes(run.truth_after(39.0))  # handed back


def test_every_mode_change_from_the_switch(tmp_path):
    run = fly(tmp_path, "mode_cycle")
    modes = run.summary["modes"]
    assert modes[:7] == [
        "manual", "manual_horizontal", "auto_horizontal", "manual_horizontal",
        "manual", "auto_horizontal", "manual",
    ]  # fmt: skip
    assert set(run.failsafes()) <= {"deadline_missed"}
    t = run.truth["t"]
    for start, end, horizontal in [(0, 5, False), (5, 19, True), (19, 22, False), (22, 26, True)]:
        settled = (t >= start + SLACK_S) & (t < end)
        if horizontal:
            assert run.autopilot_modes(settled) == {"OFFBOARD"}, (start, end)
        else:
            assert "OFFBOARD" not in run.autopilot_modes(settled), (start, end)
            assert run.max_thruster_command(settled) < 1e-9, (start, end)
    moved = (
        run.truth["n"][(t > 7.5) & (t < 8.0)].mean() - run.truth["n"][(t > 5.5) & (t < 6.0)].mean()
    )
    assert moved > 0.2  # pitch stick forward in manual-horizontal: towards the wall
    assert run.summary["max_tilt_deg"] <= 1.0


def test_rc_lost_zeroes_the_thrusters_and_leaves_offboard(tmp_path):
    run = fly(tmp_path, "hold_near_wall", faults=[Fault(FAULT_T, "rc_lost")])
    assert "rc_lost" in run.failsafes()
    after = run.truth_after(FAULT_T + 0.5 + SLACK_S)  # RC timeout 0.5 s
    assert run.max_thruster_command(after) < 1e-9
    assert "OFFBOARD" not in run.autopilot_modes(after)
    assert run.summary["min_tool_clearance_m"] >= CLEARANCE_M - 0.01


def test_autopilot_link_lost_zeroes_the_thrusters(tmp_path):
    run = fly(tmp_path, "hold_near_wall", faults=[Fault(FAULT_T, "link_lost", duration_s=4.5)])
    assert run.summary["companion_exit_code"] == 0  # a dead link is a failsafe, not a crash
    # RC_CHANNELS come over the same link, so RC loss (0.5 s) is seen before the heartbeat's.
    assert {"rc_lost", "link_lost"} & set(run.failsafes())
    silent = run.truth_after(FAULT_T + 3.0 + SLACK_S) & ~run.truth_after(FAULT_T + 4.5)
    assert run.max_thruster_command(silent) < 1e-9  # heartbeat timeout 3 s
    # After the link comes back the vehicle stays with the autopilot until the pilot re-arms
    # the horizontal modes by cycling the switch: nothing re-engages by itself.
    assert run.max_thruster_command(run.truth_after(FAULT_T + 4.5)) < 1e-9


def test_estimate_lost_brakes_then_hands_back(tmp_path):
    dead = [Fault(FAULT_T, "lidar_dead", index=i) for i in range(4)]
    run = fly(tmp_path, "hold_near_wall", faults=dead)
    assert "estimate_lost" in run.failsafes()
    assert run.summary["modes"][:4] == ["manual", "auto_horizontal", "brake", "manual"]
    brake_s = CONFIG.modes.modes.brake_time_s
    after = run.truth_after(FAULT_T + brake_s + SLACK_S)
    assert "OFFBOARD" not in run.autopilot_modes(after)
    assert run.max_thruster_command(after) < 1e-9


def test_the_pilot_taking_over_is_not_fought(tmp_path):
    run = fly(tmp_path, "hold_near_wall", faults=[Fault(FAULT_T, "pilot_takeover")])
    assert "pilot_takeover" in run.failsafes()
    after = run.truth_after(FAULT_T + SLACK_S)
    assert run.autopilot_modes(after) == {"POSCTL"}  # never asked back into OFFBOARD
    assert run.max_thruster_command(after) < 1e-9


def test_sigterm_zeroes_the_thrusters_and_hands_back(tmp_path):
    run = fly(tmp_path, "hold_near_wall", faults=[Fault(FAULT_T, "companion_sigterm")])
    assert run.summary["companion_exit_code"] == 0
    kinds = [e["kind"] for e in run.events]
    signalled = kinds.index("signal")
    assert run.events[signalled]["name"] == "SIGTERM" and kinds[-1] == "stopped"
    handed_back = [
        e for e in run.events[signalled:]
        if e["kind"] == "left_offboard" or (e["kind"] == "request" and e["ok"])
    ]  # fmt: skip
    assert handed_back
    after = run.truth_after(FAULT_T + SLACK_S)
    assert run.max_thruster_command(after) < 1e-9
    assert "OFFBOARD" not in run.autopilot_modes(after)


def test_sigkill_is_caught_by_the_thruster_board_watchdog(tmp_path):
    run = fly(
        tmp_path,
        "hold_near_wall",
        faults=[Fault(FAULT_T, "companion_sigkill")],
        config={"thruster_output": {"backend": "board"}},
    )
    before = run.truth_after(FAULT_T - 2.0) & ~run.truth_after(FAULT_T)
    assert run.max_thruster_command(before) > 0.05  # the board was driving the thrusters
    watchdog_s = CONFIG.thruster_output.board_watchdog_s
    assert run.max_thruster_command(run.truth_after(FAULT_T + watchdog_s + 0.1)) < 1e-9
    # With no setpoints the autopilot's own offboard-loss failsafe takes the vehicle back.
    assert "OFFBOARD" not in run.autopilot_modes(run.truth_after(FAULT_T + 1.0 + SLACK_S))


def test_missed_deadlines_fall_back_to_the_pd_allocation(tmp_path):
    run = fly(tmp_path, "hold_near_wall", config={"mpc": {"deadline_s": 1e-7}})
    fallback = run.ticks["mpc_fallback"]
    controlled = np.isfinite(fallback)  # ticks the MPC ran (thrusters enabled)
    assert controlled.sum() > 200 and np.all(fallback[controlled] == 1)  # every one, logged
    assert "deadline_missed" in run.failsafes()
    assert run.summary["min_tool_clearance_m"] >= CLEARANCE_M - 0.01
    assert run.summary["hold_distance_error_m"]["max"] <= 0.1  # the PD still holds the wall


def test_tilt_propulsion_flies_the_same_modes_by_tilting(tmp_path):
    run = fly(tmp_path, "hold_near_wall", config={"vehicle": {"propulsion": "tilt"}})
    assert run.summary["modes"][:2] == ["manual", "auto_horizontal"]
    assert run.summary["hold_distance_error_m"]["rms"] <= 0.05
    max_tilt = math.degrees(CONFIG.modes.max_tilt_rad)
    assert 0.2 < run.summary["max_tilt_deg"] <= max_tilt + 0.5  # it moves by tilting, bounded
    assert run.max_thruster_command(run.truth_after(0.0)) < 1e-9


def test_auto_horizontal_is_refused_without_a_wall_estimate(tmp_path):
    blind = [Fault(0.0, "lidar_dead", index=i) for i in range(4)]  # no wall seen at all
    run = fly(tmp_path, "hold_near_wall", faults=blind)
    assert run.summary["modes"] == ["manual"]
    refusals = [e["text"] for e in run.events if e["kind"] == "statustext" and e["severity"] == 4]
    assert refusals and "AUTO" in refusals[0].upper()
    assert "OFFBOARD" not in run.autopilot_modes(run.truth_after(0.0))
    assert run.max_thruster_command(run.truth_after(0.0)) < 1e-9


# --- wall edges (issue 12, item 6) -------------------------------------------------------

BEAM_HALF_SPAN_M = 0.20  # the LIDARs' lateral offset (x930.toml): footprints at +/-0.2 m
PLACE_TOLERANCE_M = 0.15  # issue 12 item 4: the place along the wall held within +/-0.15 m
UWB_BIAS_M = 0.16  # sim/physics/sensor_models.py: the UWB's multipath bias to the wall, at most


def test_auto_horizontal_towards_the_wall_end_stops_before_it(tmp_path):
    run = fly(tmp_path, "wall_end")
    flying = run.truth_after(10.0)
    east = run.truth["e"][flying]
    wall_end = CONFIG.estimator.wall_extent_m[1]
    assert east.max() + BEAM_HALF_SPAN_M < wall_end  # every footprint stayed on the wall
    assert east.max() > 1.2  # it did go most of the way (0.8 m at 10 s)
    # No Brake: Auto-horizontal to the end of the run (the companion's stop gives Manual).
    assert "wall_lost" not in run.failsafes()
    assert run.summary["modes"] == ["manual", "auto_horizontal", "manual"]
    last = run.truth_after(run.truth["t"][-1] - 4.0)  # stopped at the limit, stick still full
    assert np.ptp(run.truth["e"][last]) <= PLACE_TOLERANCE_M
    assert np.min(run.truth["tool_clearance_m"][flying]) >= CLEARANCE_M - 0.01


def test_lidars_on_another_surface_brake_and_hold_the_place(tmp_path):
    # All four beams jump 1.5 m at once (as on the real PX4, where the LIDARs locked onto
    # another surface): the wall is lost; Brake holds the place along the wall and the
    # distance on the UWB + IMU, never the 3 m the LIDARs read; then Manual.
    opening = [Fault(FAULT_T, "lidar_opening", index=i, magnitude=1.5) for i in range(4)]
    run = fly(tmp_path, "hold_near_wall", faults=opening)
    assert "wall_lost" in run.failsafes()
    assert run.summary["modes"][:4] == ["manual", "auto_horizontal", "brake", "manual"]
    brake_s = CONFIG.modes.modes.brake_time_s
    braking = run.truth_after(FAULT_T) & ~run.truth_after(FAULT_T + brake_s)
    at_fault = run.truth["e"][run.truth_after(FAULT_T)][0]
    assert np.max(np.abs(run.truth["e"][braking] - at_fault)) <= PLACE_TOLERANCE_M
    # The distance is held on the UWB + IMU: never towards the wall the LIDARs put 1.5 m
    # further, and away from it by no more than the UWB's bias towards walls (docs/estimator,
    # sensor models: at most 0.16 m) with the place tolerance.
    distance = run.truth["wall_distance_m"][braking]
    at_fault_m = distance[0]
    assert np.min(distance) >= at_fault_m - PLACE_TOLERANCE_M
    assert np.max(distance) <= at_fault_m + UWB_BIAS_M + PLACE_TOLERANCE_M
    assert np.min(run.truth["tool_clearance_m"][run.truth_after(5.0)]) >= CLEARANCE_M - 0.01
