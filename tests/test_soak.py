"""The soak (sim/campaigns/soak.py): its generated flight, and a short one flown and judged in SITL.

The pure tests check the generated scenario against what the soak promises: the same seed
gives the same flight, every fault lies in a hold with room for its answer, the pilot's
moves cancel out, no fault the autopilot cannot survive in Manual is put there, a sideways
traverse goes towards the middle of the wall from off it. The SITL
test (marked ``sitl``) flies 40 s, a UWB outage in the Auto-horizontal hold, and judges it;
then the same logs with the failsafe struck out must fail the judgement.
"""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from companion.config import load_config
from sim.campaigns import soak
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


def _traverse_scripted_right(pilot, mode: str):
    return next(t for t in pilot.traverses if t.mode == mode and t.side == 1.0)


def _roll_stick(pilot, t: float) -> int:
    """The roll channel's offset from centre (us) the pilot sends at t."""
    return pilot.channels_at(t)[pilot.script.channel_map.roll - 1] - 1500


@pytest.mark.parametrize("mode", soak.HORIZONTAL)
def test_a_traverse_off_the_middle_goes_towards_it_there_and_back(tmp_path, mode):
    pilot = soak.soak_scenario(600, 2, CONFIG).pilot
    traverse = _traverse_scripted_right(pilot, mode)
    truth = tmp_path / "truth.csv"
    pilot.watch(truth)
    # 1.5 m east of the middle (right, facing the wall), where the script goes further east.
    truth.write_text("t,n,e,mode\n0.0,-1.2,1.5,OFFBOARD\n")
    half = (traverse.end - traverse.start - 1.0) / 2  # each way, with 1 s centred between
    there = _roll_stick(pilot, traverse.start + 0.5 * half)
    with open(truth, "a") as f:  # on the way back the vehicle is somewhere else ...
        f.write("0.02,-1.2,-1.5,OFFBOARD\n")
    back = _roll_stick(pilot, traverse.start + 1.5 * half + 1.0)
    assert there < 0 < back and there == -back  # ... but it comes back as it went: west
    (flown,) = pilot.traverses_flown
    assert flown["flown"] == -1.0 and flown["flipped"] and flown["along_m"] == 1.5
    pilot.close()


@pytest.mark.parametrize("mode", soak.HORIZONTAL)
def test_a_traverse_near_the_middle_or_unseen_goes_to_the_scripts_side(tmp_path, mode):
    pilot = soak.soak_scenario(600, 2, CONFIG).pilot
    traverse = _traverse_scripted_right(pilot, mode)
    scripted = pilot.script.inputs_at(traverse.start + 0.5).roll
    assert _roll_stick(pilot, traverse.start + 0.5) > 0 and scripted > 0  # no truth: the script
    later = next(t for t in pilot.traverses if t.start > traverse.start and t.mode == mode)
    truth = tmp_path / "truth.csv"
    pilot.watch(truth)
    # Inside the deadband on the side the script goes to: not turned back towards the middle.
    truth.write_text(f"t,n,e,mode\n0.0,-1.2,{0.9 * soak.DEADBAND_M * later.side},MANUAL\n")
    assert np.sign(_roll_stick(pilot, later.start + 0.5)) == later.side
    assert [t["flipped"] for t in pilot.traverses_flown] == [False, False]
    pilot.close()
    assert soak.traverse_side(-1.0, 0.2) == -1.0 and soak.traverse_side(-1.0, -0.3) == 1.0


def test_soak_multipath_bursts_are_short_either_way_and_in_every_mode():
    scenario = soak.soak_scenario(1800, 3, CONFIG, kinds=("uwb_multipath",))
    faults = scenario.faults
    assert all(0.3 <= abs(f.magnitude) <= 0.5 and 0.2 <= f.duration_s <= 0.4 for f in faults)
    assert {np.sign(f.magnitude) for f in faults} == {-1.0, 1.0}
    modes = {scenario.pilot.inputs_at(f.t).mode_switch for f in faults}
    assert modes == {"manual", *soak.HORIZONTAL}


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
