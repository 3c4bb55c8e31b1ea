"""Scenario files, the scripted transmitter, the conveyor, and closed-loop flights' determinism."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.config import load_config
from sensors.config import ConfigError
from sim.inprocess import IDLE, run_inprocess
from sim.pilot import (
    DEFAULT_CHANNELS,
    MODES,
    ChannelMap,
    PilotInputs,
    RcScript,
    from_channels,
    to_channels,
)
from sim.plots import plot_run, plot_sitl
from sim.scenario import load_scenario, scenario_names
from sim.simtime import run_simtime

CONFIG = load_config()


@pytest.mark.parametrize("name", scenario_names())
def test_every_scenario_loads(name):
    scenario = load_scenario(name)
    assert scenario.name == name
    assert (scenario.pilot is None) != (scenario.conveyor is None)
    assert [a.t for a in scenario.actions] == sorted(a.t for a in scenario.actions)


def test_the_paper_scenarios_are_all_there():
    names = set(scenario_names())
    assert {f"static_{d}m" for d in ("1", "1.5", "2", "2.5", "3")} <= names
    assert {"final_test", "traverse_thrusters", "traverse_tilt"} <= names
    assert sum(n.startswith("conveyor_square_") for n in names) == 5
    assert sum(n.startswith("conveyor_20deg_") for n in names) == 5


def write(tmp_path, text: str):
    path = tmp_path / "s.toml"
    path.write_text(text)
    return path


PILOT = "[pilot]\n[[pilot.keyframes]]\nt = 0.0\nthrottle = 0.5\n"


@pytest.mark.parametrize(
    ("text", "named"),
    [
        ("duration_s = -1\n" + PILOT, "duration_s: expected"),
        ("duration_s = 5\nspeed = 3\n" + PILOT, "speed: unknown key"),
        ("duration_s = 5\n[world]\nkind = 'moon'\n" + PILOT, "[world].kind"),
        (
            "duration_s = 5\n" + PILOT + "mode_switch = 'sport'\n",
            "[pilot.keyframes[0]].mode_switch",
        ),
        ("duration_s = 5\n" + PILOT + "roll = 2\n", "[pilot.keyframes[0]].roll"),
        ("duration_s = 5\n" + PILOT + "[[pilot.keyframes]]\nt = 0.0\n", "keyframes[1]].t: must"),
        ("duration_s = 5\n", "exactly one of [pilot]"),
        (
            "duration_s = 5\n[conveyor]\nstart_distance_m = 2\n",
            "[conveyor].end_distance_m: missing",
        ),
        ("duration_s = 5\n[initial]\nposition_ned_m = [1, 2]\n" + PILOT, "position_ned_m"),
        ("duration_s = 5\n[[actions]]\nt = 1\ncommand = 'takeoff'\n" + PILOT, "altitude_m: miss"),
        ("duration_s = 5\n[[actions]]\nt = 1\ncommand = 'flip'\n" + PILOT, "[actions[0]].command"),
    ],
)
def test_bad_scenario_files_name_the_key(tmp_path, text, named):
    with pytest.raises(ConfigError) as error:
        load_scenario(write(tmp_path, text))
    assert named in str(error.value)
    assert "Traceback" not in str(error.value)


def test_unknown_scenario_lists_the_known_ones():
    with pytest.raises(ConfigError, match="final_test"):
        load_scenario("no_such_scenario")


# --- the transmitter ----------------------------------------------------------------------


def test_rc_script_microseconds_by_hand():
    script = RcScript(
        [
            (0.0, {"mode_switch": "manual", "throttle": 0.0}),
            (2.0, {"throttle": 1.0, "roll": -1.0}),
            (4.0, {"mode_switch": "auto_horizontal", "pitch": 0.5, "yaw": 0.2}),
        ],
        interpolation="linear",
    )
    ch = script.channels_at(1.0)  # halfway through the ramp to t = 2
    assert len(ch) == 18 and set(ch[5:]) == {65535}
    assert ch[:5] == (1250, 1500, 1500, 1500, 1100)  # roll -0.5, throttle 0.5
    ch = script.channels_at(3.0)  # pitch and yaw ramp towards t = 4; the switch jumps at 4
    assert ch[:5] == (1000, 1625, 2000, 1550, 1100)
    assert script.channels_at(10.0)[:5] == (1000, 1750, 2000, 1600, 1900)
    assert script.channels_at(-1.0)[:5] == (1500, 1500, 1000, 1500, 1100)  # at rest


def test_rc_script_hold_and_channel_map():
    channel_map = ChannelMap(roll=2, pitch=3, throttle=1, yaw=4, mode_switch=7)
    script = RcScript(
        [(0.0, {"throttle": 0.2}), (5.0, {"mode_switch": "manual_horizontal", "pitch": -1.0})],
        interpolation="hold",
        channel_map=channel_map,
    )
    assert script.channels_at(4.99)[:7] == (1200, 1500, 1500, 1500, 65535, 65535, 1100)
    assert script.channels_at(5.0)[:7] == (1200, 1500, 1000, 1500, 65535, 65535, 1500)
    back = from_channels(script.channels_at(5.0), channel_map)
    assert (back.mode_switch, back.pitch, back.throttle) == ("manual_horizontal", -1.0, 0.2)


@pytest.mark.parametrize(
    "keyframes",
    [[(0.0, {"roll": 1.5})], [(0.0, {"flaps": 1.0})], [(1.0, {}), (1.0, {})]],
)
def test_rc_script_rejects_bad_keyframes(keyframes):
    with pytest.raises(ValueError):
        RcScript(keyframes)


# --- the conveyor -------------------------------------------------------------------------


@pytest.mark.parametrize("angle_deg", [0.0, 20.0])
def test_conveyor_moves_at_its_speed_towards_the_wall(angle_deg):
    label = "square" if angle_deg == 0 else "20deg"
    scenario = load_scenario(f"conveyor_{label}_0.5")
    run = run_inprocess(scenario, CONFIG, None)
    c = run.columns
    moving = (c["t"] > 2.5) & (c["t"] < 5.5)
    # The belt runs at 0.5 m/s at angle_deg off the normal: distance falls at 0.5 cos(angle).
    rate = np.polyfit(c["t"][moving], c["wall_distance_m"][moving], 1)[0]
    assert rate == pytest.approx(-0.5 * math.cos(math.radians(angle_deg)), rel=1e-6)
    assert c["wall_distance_m"][0] == pytest.approx(3.0)
    assert c["wall_distance_m"][-1] == pytest.approx(1.0)
    assert np.all(c["relative_yaw_deg"] == pytest.approx(angle_deg))


# --- closed-loop flights: the companion's core in simulated time ---------------------------
# (the figures of these flights are asserted in tests/test_evaluate.py and test_tilt_hold.py)


def test_simulated_time_flights_are_deterministic_per_seed():
    scenario = dataclasses.replace(load_scenario("final_test"), duration_s=2.5)

    def rows(seed):
        return run_simtime(dataclasses.replace(scenario, seed=seed), CONFIG).rows

    a, b, c = rows(5), rows(5), rows(6)
    assert len(a) == len(b) == len(c) == 125  # 50 Hz ticks
    assert repr(a) == repr(b)  # every field (NaN included) the same
    # The sensors' noise differs: so does the estimate (and the flight it closes the loop on).
    assert [r["estimate_distance_m"] for r in a] != [r["estimate_distance_m"] for r in c]


def test_run_writes_csv_and_json(tmp_path):
    run = run_inprocess(load_scenario("static_1m"), CONFIG, None)
    run.to_csv(tmp_path / "log.csv")
    run.to_json(tmp_path / "summary.json")
    header, first = (tmp_path / "log.csv").read_text().splitlines()[:2]
    assert header.startswith("t,north,east,down")
    assert len(first.split(",")) == len(header.split(","))
    assert '"min_wall_distance_m": 1.0' in (tmp_path / "summary.json").read_text()


def test_plots_of_a_run_with_an_estimate(tmp_path):
    scenario = load_scenario("conveyor_square_0.5")

    def estimator_only(truth, rc_channels, t):
        distance = -truth.position_ned[0] + 0.05  # a stand-in estimate 5 cm long
        return IDLE, (0.0,) * 4, {"est_uwb_distance_m": distance}

    run = run_inprocess(scenario, CONFIG, estimator_only)
    error = run.columns["est_uwb_distance_m"] - run.columns["wall_distance_m"]
    assert np.allclose(error, 0.05)
    paths = plot_run(run, tmp_path)
    assert {p.name for p in paths} == {"distance.png", "tilt.png", "thrusters.png", "modes.png"}
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)


def test_plots_of_a_sitl_run_directory(tmp_path):
    # The two logs of a SITL run (sim/sitl.py truth.csv, the companion's ticks.csv), in short.
    truth = ["t_mono,t,roll,pitch,wall_distance_m,uwb_wall_distance_m,f1,f2,f3,f4,mode"]
    truth += [f"{100 + i * 0.02},{i * 0.02},0.01,-0.02,{2 - i * 0.01},,0.1,0.1,0,0,POSCTL"
              for i in range(50)]  # fmt: skip
    (tmp_path / "truth.csv").write_text("\n".join(truth) + "\n")
    (tmp_path / "companion").mkdir()
    ticks = ["t,mode,wall_distance_m,ref_distance_m"]
    ticks += [f"{100 + i * 0.05},auto_horizontal,{2 - i * 0.025},1.0" for i in range(20)]
    (tmp_path / "companion" / "ticks.csv").write_text("\n".join(ticks) + "\n")
    paths = plot_sitl(tmp_path)
    assert {p.name for p in paths} == {"distance.png", "tilt.png", "thrusters.png", "modes.png"}
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in paths)


sticks = st.floats(-1.0, 1.0, allow_nan=False)


@given(
    mode=st.sampled_from(MODES),
    roll=sticks,
    pitch=sticks,
    yaw=sticks,
    throttle=st.floats(0.0, 1.0, allow_nan=False),
)
def test_channels_round_trip_to_the_microsecond(mode, roll, pitch, yaw, throttle):
    inputs = PilotInputs(mode, roll, pitch, throttle, yaw)
    channels = to_channels(inputs, DEFAULT_CHANNELS)
    assert all(1000 <= us <= 2000 for us in channels[:5]) and set(channels[5:]) == {65535}
    back = from_channels(channels, DEFAULT_CHANNELS)
    assert back.mode_switch == mode
    # One microsecond is 1/500 of a stick's half travel, 1/1000 of the throttle's; rounding
    # to the microsecond loses at most half of one (plus the float error of the arithmetic).
    assert (back.roll, back.pitch, back.yaw) == pytest.approx((roll, pitch, yaw), abs=1e-3 + 1e-12)
    assert back.throttle == pytest.approx(throttle, abs=5e-4 + 1e-12)
