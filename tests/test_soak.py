"""The soak (sim/soak.py): its generated flight, and a short one flown and judged in SITL.

The pure tests check the generated scenario against what the soak promises: the same seed
gives the same flight, every fault lies in a hold with room for its answer, the pilot's
moves cancel out, no fault the autopilot cannot survive in Manual is put there. The SITL
test (marked ``sitl``) flies 40 s, a UWB outage in the Auto-horizontal hold, and judges it;
then the same logs with the failsafe struck out must fail the judgement.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from companion.config import load_config
from sim import soak
from sim.pilot import STICKS

CONFIG = load_config()


def test_the_same_seed_gives_the_same_flight_and_another_seed_another():
    a, b = (soak.soak_scenario(600, 7, CONFIG) for _ in range(2))
    assert a.faults == b.faults and a.pilot.script.frames == b.pilot.script.frames
    assert soak.soak_scenario(600, 8, CONFIG).faults != a.faults


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_every_fault_lies_in_a_hold_with_room_for_its_answer(seed):
    scenario = soak.soak_scenario(900, seed, CONFIG)
    pilot = scenario.pilot
    assert scenario.faults
    for f in scenario.faults:
        end = f.t + f.duration_s + soak.ANSWER_S
        assert end <= scenario.duration_s
        # Sticks centred (throttle at its altitude-hold centre) and one switch position
        # from 1 s before the fault to its answer's end: a hold.
        samples = [pilot.inputs_at(t) for t in np.arange(f.t - 1.0, end, 0.05)]
        assert len({s.mode_switch for s in samples}) == 1, f
        assert all(s.roll == s.pitch == s.yaw == 0 and s.throttle == 0.5 for s in samples), f
        assert f.kind in soak.SOAK_KINDS
        if samples[0].mode_switch == "manual":
            assert f.kind in soak.MANUAL_KINDS
    starts = [f.t for f in scenario.faults]
    assert starts == sorted(starts)
    assert all(
        a.t + a.duration_s + soak.ANSWER_S <= b.t
        for a, b in zip(scenario.faults, scenario.faults[1:], strict=False)
    )


def test_the_pilots_moves_cancel_out_within_each_mode():
    """Each engagement of a horizontal mode moves the sticks as much one way as the other
    (stick-seconds), so an open-loop pilot brings the vehicle back; Auto-horizontal's pitch is
    the exception: the target is pulled back to its clamp, then set from there."""
    pilot = soak.soak_scenario(600, 4, CONFIG).pilot
    dt = 0.01
    totals: dict[tuple[int, str], float] = {}
    engagement = 0
    previous = "manual"
    for t in np.arange(0.0, 600.0, dt):
        inputs = pilot.inputs_at(t)
        engagement += inputs.mode_switch != previous
        previous = inputs.mode_switch
        for stick in STICKS:
            if stick == "pitch" and inputs.mode_switch == "auto_horizontal":
                continue
            centre = 0.5 if stick == "throttle" else 0.0
            key = (engagement, stick)
            totals[key] = totals.get(key, 0.0) + (getattr(inputs, stick) - centre) * dt
    complete = [v for (n, _), v in totals.items() if n < engagement]  # the last may be cut
    assert max(abs(v) for v in complete) < 0.04  # a sample's rounding at 4 edges


def test_no_fault_that_stops_the_vision_in_manual_where_the_autopilots_hold_would_land():
    scenario = soak.soak_scenario(3600, 5, CONFIG)
    for f in scenario.faults:
        if f.kind in ("uwb_outage", "link_lost"):
            assert scenario.pilot.inputs_at(f.t).mode_switch in soak.HORIZONTAL


def test_the_pilot_steers_back_to_the_middle_only_in_a_horizontal_hold_it_flies(tmp_path):
    scenario = soak.soak_scenario(300, 2, CONFIG)
    pilot = scenario.pilot
    auto = next(h for h in pilot.holds if h.mode == "auto_horizontal")
    manual = next(h for h in pilot.holds if h.mode == "manual")
    roll_channel = pilot.script.channel_map.roll - 1
    truth = tmp_path / "truth.csv"
    pilot.watch(truth)
    assert pilot.channels_at(auto.start + 1.0)[roll_channel] == 1500  # no log yet: the script
    # The simulator's log: 0.8 m right of the middle, the companion flying (OFFBOARD).
    truth.write_text("t,n,e,mode\n0.0,-1.2,0.8,OFFBOARD\n0.02,-1.2,0.8,OFF")  # a row half written
    left = pilot.channels_at(auto.start + 1.0)[roll_channel]
    # Roll stick -0.5 per m beyond the 0.2 m deadband: -0.3 (the cap), 150 us below centre.
    assert left == 1500 - 150
    assert pilot.channels_at(manual.start + 1.0)[roll_channel] == 1500  # Manual: the script's
    with open(truth, "a") as f:
        f.write("BOARD\n0.04,-1.2,0.8,POSCTL\n")  # the autopilot flies: hands off
    assert pilot.channels_at(auto.start + 1.0)[roll_channel] == 1500
    pilot.close()
    assert soak.towards_middle(0.1) == 0.0 and soak.towards_middle(-0.4) == pytest.approx(0.1)


# --- SITL: a short soak -----------------------------------------------------------------------


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    out = tmp_path_factory.mktemp("soak")
    return out, soak.soak(out, 40.0, seed=1, kinds=("uwb_outage",))


@pytest.mark.sitl
def test_a_short_soak_meets_every_target_and_answers_its_fault(short):
    out, result = short
    assert json.loads((out / "soak.json").read_text()) == json.loads(json.dumps(result))
    assert (out / "soak.md").read_text().startswith("# Soak: 40 s")
    if result["simulator_gaps"]:
        pytest.skip("the simulator fell behind real time: rerun on an idle machine")
    (fault,) = result["faults"]
    assert fault["kind"] == "uwb_outage" and fault["mode"] == "auto_horizontal"
    # The estimate needs the UWB: lost within its 0.5 s timeout (+ a tick), BRAKE, MANUAL.
    assert fault["reaction"] == "estimate_lost" and fault["after_s"] < 0.6
    assert result["checks"] == dict.fromkeys(result["checks"], True), result["checks"]
    # 50 Hz for the scenario's 40 s and the companion's start-up before it.
    assert result["log"]["rows"] > 40 * 50


@pytest.mark.sitl
def test_the_judgement_fails_a_fault_left_unanswered(short, tmp_path):
    out, _ = short
    copy = tmp_path / "run"
    shutil.copytree(out, copy)
    events = copy / "companion" / "events.jsonl"
    lines = events.read_text().splitlines()
    events.write_text("\n".join(line for line in lines if '"failsafe"' not in line) + "\n")
    scenario = soak.soak_scenario(40.0, 1, CONFIG, kinds=("uwb_outage",))
    figures = soak.assess_soak(copy, scenario, CONFIG)
    assert figures["faults"][0]["reaction"] == "handled"
    assert not figures["checks"]["faults_answered"] and not figures["passed"]
