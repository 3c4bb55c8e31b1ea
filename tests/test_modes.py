"""The flight-mode state machine: every switch position from every mode and health state."""

from __future__ import annotations

import itertools
import math
from dataclasses import replace

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from companion.config import DEFAULT_CONFIG, load_config, parse_config, read_toml
from flight_modes.modes import (
    HORIZONTAL,
    PLACE_LEAD_M,
    Mode,
    ModeInputs,
    ModesConfig,
    ModeState,
    Reference,
    ReferenceKind,
    Request,
    estimate_fields,
    step_modes,
)
from flight_modes.rc import Sticks, SwitchPosition
from sensors.config import ConfigError
from sensors.estimate import NwpsEstimate
from sensors.geometry import Frame

CFG = ModesConfig()
T = 100.0
FULL = Sticks(roll=1.0, pitch=-1.0, throttle=0.0, yaw=1.0)  # pitch back: away from the wall
TOWARDS = Sticks(roll=-1.0, pitch=1.0, throttle=None, yaw=None)


def inputs(**kw) -> ModeInputs:
    base = dict(
        t=T,
        switch=SwitchPosition.MANUAL,
        sticks=Sticks(),
        rc_ok=True,
        link_ok=True,
        offboard_active=False,
        pilot_mode="POSCTL",
        flying=True,
        pose_ok=True,
        wall_ok=True,
        velocity_ok=True,
        wall_distance_m=1.2,
        wall_yaw_rad=0.1,
        yaw_rad=0.3,
    )
    base.update(kw)
    return ModeInputs(**base)


def states() -> list[ModeState]:
    """Every reachable kind of state, each consistent with how the machine builds it."""
    flying = dict(own_offboard=True, restore_mode="POSCTL", yaw_target_rad=0.2, t_last=T - 0.02)
    out = [
        ModeState(t_last=T - 0.02),
        ModeState(t_last=T - 0.02, locked="rc_lost"),
        ModeState(t_last=T - 0.02, refused=SwitchPosition.AUTO_HORIZONTAL),
        ModeState(**flying),  # MANUAL, still leaving OFFBOARD
    ]
    for mode in HORIZONTAL:
        for confirmed, since in ((True, T - 5), (False, T - 0.1), (False, T - 10)):
            out.append(
                ModeState(
                    mode=mode,
                    mode_since=since,
                    offboard_confirmed=confirmed,
                    offboard_since=since,
                    hold_distance_m=1.0,
                    **flying,
                )
            )
    for since in (T - 0.1, T - 10):
        out.append(ModeState(mode=Mode.BRAKE, mode_since=since, offboard_confirmed=True, **flying))
    return out


SWITCHES = (None, *SwitchPosition)
FLAGS = (
    "rc_ok",
    "link_ok",
    "offboard_active",
    "flying",
    "pose_ok",
    "wall_ok",
    "velocity_ok",
    "deadline_ok",
    "contact",
    "stopping",
)


def combinations():
    for state, switch, sticks, *flags in itertools.product(
        states(), SWITCHES, (FULL, TOWARDS), *[(True, False)] * len(FLAGS)
    ):
        yield state, inputs(switch=switch, sticks=sticks, **dict(zip(FLAGS, flags, strict=True)))


CASES = list(combinations())


def test_enumeration_covers_every_mode_switch_and_health_combination():
    modes = {s.mode for s, _ in CASES}
    assert modes == set(Mode)
    assert len(CASES) == len(states()) * len(SWITCHES) * 2 * 2 ** len(FLAGS)


def check_step(s: ModeState, i: ModeInputs, new: ModeState, out) -> None:
    """The safety rules, for one tick from state s with inputs i."""
    why = f"{s} {i}"
    assert out.mode == new.mode, why
    # Thrusters only in an offboard mode with RC, link and OFFBOARD all there.
    if out.thrusters_enabled:
        assert out.mode != Mode.MANUAL and i.rc_ok and i.link_ok and i.offboard_active, why
        assert out.reference is not None, why
    else:
        assert out.reference is None, why
    if not (i.rc_ok and i.link_ok) or i.stopping:
        assert out.mode == Mode.MANUAL and not out.thrusters_enabled, why
    if i.stopping and s.own_offboard and i.offboard_active:
        assert out.request == Request.LEAVE_OFFBOARD, why
    # Auto-horizontal is never entered without a healthy wall estimate.
    if out.mode == Mode.AUTO_HORIZONTAL:
        assert i.wall_ok and i.pose_ok, why
    if out.mode == Mode.MANUAL_HORIZONTAL:
        assert i.pose_ok, why
    # Leaving an offboard mode: thrusters zero, OFFBOARD left (if it is on) with the mode
    # to restore, and setpoints keep flowing until the autopilot has switched.
    if s.mode != Mode.MANUAL and out.mode == Mode.MANUAL:
        assert not out.thrusters_enabled, why
        if i.offboard_active:
            assert out.request == Request.LEAVE_OFFBOARD and out.restore_mode == "POSCTL"
            assert out.stream_setpoints, why
    # The autopilot is asked into OFFBOARD only for an offboard mode, out only in MANUAL;
    # never on the ground or disarmed (ArduCopter takes GUIDED_NOGPS there).
    if out.request == Request.ENTER_OFFBOARD:
        assert out.mode != Mode.MANUAL and not i.offboard_active and i.flying, why
    if out.mode in HORIZONTAL:
        assert i.flying, why
    if out.request == Request.LEAVE_OFFBOARD:
        assert out.mode == Mode.MANUAL, why
    # The pilot took over (OFFBOARD left after we had it): never asked back in.
    if s.mode != Mode.MANUAL and s.offboard_confirmed and not i.offboard_active:
        assert out.mode == Mode.MANUAL and out.request == Request.NONE, why
    # Brake holds still, and only with a velocity to hold on.
    if out.mode == Mode.BRAKE and out.thrusters_enabled:
        assert i.velocity_ok and out.reference.velocity_mps == (0.0, 0.0), why
    # A hold never puts the tool tip inside the clearance unless contact is asked for.
    ref = out.reference
    if ref is not None and ref.kind == ReferenceKind.HOLD:
        if ref.contact:
            assert i.contact and ref.distance_m == CFG.tool_reach_m, why
        else:
            tip_gap = ref.distance_m - CFG.tool_reach_m
            assert tip_gap >= CFG.tool_clearance_m + CFG.clearance_margin_m - 1e-12, why
            assert ref.distance_m <= CFG.hold_max_m, why
    # Every mode change is announced; every text fits a STATUSTEXT.
    if out.mode != s.mode:
        assert any(out.mode.name in t.text for t in out.statustexts), why
    assert all(len(t.text) <= 50 for t in out.statustexts), why
    if out.stream_setpoints:
        assert math.isfinite(out.yaw_target_rad), why
    else:
        assert out.yaw_target_rad is None, why
    # The pilot can always get back to MANUAL with the switch.
    if i.switch == SwitchPosition.MANUAL:
        assert out.mode == Mode.MANUAL, why
    # The machine's own bookkeeping: a lock only in MANUAL, OFFBOARD owned in offboard modes.
    assert not new.locked or new.mode == Mode.MANUAL, why
    assert new.mode == Mode.MANUAL or new.own_offboard, why


@pytest.mark.parametrize("mode", list(Mode))
def test_invariants_hold_for_every_combination(mode):
    for s, i in CASES:
        if s.mode == mode:
            check_step(s, i, *step_modes(CFG, s, i))


def test_refusal_is_announced_and_keeps_the_previous_mode():
    for s, i in CASES:
        if s.mode == Mode.AUTO_HORIZONTAL or i.switch != SwitchPosition.AUTO_HORIZONTAL:
            continue
        if i.wall_ok and i.pose_ok:
            continue
        new, out = step_modes(CFG, s, i)
        assert out.mode != Mode.AUTO_HORIZONTAL
        announced = any("AUTO_HORIZONTAL refused" in t.text for t in out.statustexts)
        fresh = s.refused != i.switch and not s.locked and s.mode != Mode.BRAKE
        if i.rc_ok and i.link_ok and not i.stopping and fresh and out.mode == s.mode:
            assert announced, (s, i)


def test_failsafe_to_manual_locks_until_the_switch_is_cycled():
    for s, i in CASES:
        if s.mode not in HORIZONTAL or i.switch not in (SwitchPosition.MANUAL_HORIZONTAL,):
            continue
        new, out = step_modes(CFG, s, i)
        if out.mode != Mode.MANUAL:
            continue
        healthy = replace(
            i, t=T + 0.02, rc_ok=True, link_ok=True, flying=True, pose_ok=True, wall_ok=True,
            stopping=False,
        )  # fmt: skip
        again, out2 = step_modes(CFG, new, healthy)
        assert out2.mode == Mode.MANUAL and out2.request != Request.ENTER_OFFBOARD, (s, i)
        cycled, _ = step_modes(CFG, again, replace(healthy, switch=SwitchPosition.MANUAL))
        back, out3 = step_modes(CFG, cycled, replace(healthy, t=T + 0.06))
        assert out3.mode == Mode.MANUAL_HORIZONTAL, (s, i)


class Flight:
    """Drive the machine tick by tick like the shell would, with an obliging autopilot."""

    def __init__(self, **kw):
        self.state = ModeState()
        self.i = inputs(t=0.0, **kw)
        self.autopilot_offboard = False

    def tick(self, dt: float = 0.02, **kw):
        self.i = replace(self.i, t=self.i.t + dt, offboard_active=self.autopilot_offboard, **kw)
        self.state, out = step_modes(CFG, self.state, self.i)
        if out.request == Request.ENTER_OFFBOARD:
            self.autopilot_offboard = True
        elif out.request == Request.LEAVE_OFFBOARD:
            self.autopilot_offboard = False
        return out


def test_a_flight_through_every_mode_and_the_estimate_failsafe():
    f = Flight()
    out = f.tick(switch=SwitchPosition.MANUAL_HORIZONTAL, pilot_mode="ALTCTL")
    assert out.request == Request.ENTER_OFFBOARD and out.stream_setpoints
    assert not out.thrusters_enabled  # not level-controlled until OFFBOARD is confirmed
    out = f.tick(sticks=FULL)
    assert out.thrusters_enabled and out.reference.kind == ReferenceKind.VELOCITY
    assert out.reference.velocity_mps == (-CFG.max_speed_mps, CFG.max_speed_mps)
    yaw0 = out.yaw_target_rad
    out = f.tick()
    assert out.yaw_target_rad == pytest.approx(yaw0 + CFG.max_yaw_rate_rad_s * 0.02)

    out = f.tick(switch=SwitchPosition.AUTO_HORIZONTAL, sticks=Sticks(), wall_distance_m=1.4)
    assert out.mode == Mode.AUTO_HORIZONTAL and out.request == Request.NONE
    assert out.reference.kind == ReferenceKind.HOLD
    assert out.reference.distance_m == pytest.approx(1.4)
    assert out.yaw_target_rad == pytest.approx(0.3 + 0.1)  # yaw + relative wall yaw
    for _ in range(200):  # stick towards the wall for 4 s: stops at the clearance limit
        out = f.tick(sticks=TOWARDS)
    assert out.reference.distance_m == pytest.approx(CFG.min_hold_m)
    assert out.reference.velocity_mps == (0.0, -CFG.max_sideways_speed_mps)

    out = f.tick(wall_ok=False)
    t_brake = f.i.t
    assert out.mode == Mode.BRAKE and "wall_lost" in out.failsafes  # the pose is still there
    assert out.thrusters_enabled and out.reference.velocity_mps == (0.0, 0.0)
    out = f.tick(pose_ok=False, velocity_ok=False)
    assert out.mode == Mode.BRAKE and not out.thrusters_enabled  # no velocity: nothing to hold
    while out.mode == Mode.BRAKE:
        out = f.tick(pose_ok=True, velocity_ok=True)
    assert f.i.t - t_brake == pytest.approx(CFG.brake_time_s, abs=0.021)  # within one tick
    assert out.request == Request.LEAVE_OFFBOARD and out.restore_mode == "ALTCTL"
    out = f.tick(wall_ok=True)
    assert out.mode == Mode.MANUAL  # locked: the switch still reads AUTO_HORIZONTAL
    f.tick(switch=SwitchPosition.MANUAL)
    out = f.tick(switch=SwitchPosition.AUTO_HORIZONTAL)
    assert out.mode == Mode.AUTO_HORIZONTAL


def test_pilot_takeover_is_not_fought():
    f = Flight(switch=SwitchPosition.MANUAL_HORIZONTAL)
    f.tick()
    assert f.tick().thrusters_enabled
    f.autopilot_offboard = False  # the pilot flipped the autopilot's own mode switch
    out = f.tick()
    assert out.mode == Mode.MANUAL and "pilot_takeover" in out.failsafes
    assert not out.thrusters_enabled and out.request == Request.NONE
    assert all(f.tick().request == Request.NONE for _ in range(100))


def test_offboard_never_confirmed_gives_up():
    f = Flight(switch=SwitchPosition.MANUAL_HORIZONTAL)
    outs = []
    for _ in range(round(2 * CFG.offboard_timeout_s / 0.02)):
        f.autopilot_offboard = False  # the autopilot ignores every request
        outs.append(f.tick())
    assert outs[0].request == Request.ENTER_OFFBOARD and outs[-1].mode == Mode.MANUAL
    assert sum("offboard_refused" in o.failsafes for o in outs) == 1
    assert not any(o.thrusters_enabled for o in outs)


def test_refusal_is_announced_once_per_switch_movement():
    f = Flight(wall_ok=False)
    outs = [f.tick(switch=SwitchPosition.AUTO_HORIZONTAL) for _ in range(20)]
    assert sum(len(o.statustexts) for o in outs) == 1 and outs[-1].mode == Mode.MANUAL
    f.tick(wall_ok=True)
    assert f.tick().mode == Mode.MANUAL  # not retried by itself when the wall appears
    f.tick(switch=SwitchPosition.MANUAL)
    assert f.tick(switch=SwitchPosition.AUTO_HORIZONTAL).mode == Mode.AUTO_HORIZONTAL


def test_contact_request_targets_the_tool_reach():
    f = Flight(switch=SwitchPosition.AUTO_HORIZONTAL)
    f.tick()
    out = f.tick(contact=True)
    assert out.reference.contact and out.reference.distance_m == CFG.tool_reach_m
    out = f.tick(contact=False)
    assert not out.reference.contact and out.reference.distance_m >= CFG.min_hold_m


def test_deadline_misses_are_announced_on_the_edge():
    f = Flight(switch=SwitchPosition.MANUAL_HORIZONTAL)
    pattern = [True, False, False, True, False, True]
    outs = [f.tick(deadline_ok=ok) for ok in pattern]
    assert sum("deadline_missed" in o.failsafes for o in outs) == 2
    assert not f.state.deadline_missed  # the last tick made its deadline
    assert outs[-1].mode == Mode.MANUAL_HORIZONTAL  # a missed deadline is not a mode change


def test_rc_loss_leaves_offboard_and_zeroes_thrusters():
    f = Flight(switch=SwitchPosition.AUTO_HORIZONTAL)
    f.tick()
    assert f.tick().thrusters_enabled
    out = f.tick(rc_ok=False)
    assert out.mode == Mode.MANUAL and not out.thrusters_enabled
    assert out.request == Request.LEAVE_OFFBOARD and "rc_lost" in out.failsafes
    assert f.tick().request == Request.NONE  # the autopilot has left: nothing more to ask


def test_estimate_lost_before_offboard_is_confirmed_goes_straight_to_manual():
    f = Flight(switch=SwitchPosition.MANUAL_HORIZONTAL)
    assert f.tick().request == Request.ENTER_OFFBOARD
    f.autopilot_offboard = False  # the switch has not happened yet
    out = f.tick(pose_ok=False)
    assert out.mode == Mode.MANUAL and "estimate_lost" in out.failsafes  # nothing to brake


def test_default_configuration_parses_with_the_tool_reach_from_the_vehicle():
    config = load_config()
    parsed = config.modes
    assert parsed.modes.tool_reach_m == config.vehicle.tool_tip_m[0]
    # tool reach + the one tool clearance ([mpc].clearance_m) + the modes' margin
    clearance = config.mpc.clearance_m
    assert parsed.modes.tool_clearance_m == clearance
    assert parsed.modes.min_hold_m == pytest.approx(0.8 + clearance + 0.05)
    assert parsed.rc.mode_channel == 5 and parsed.rc.debounce_s == pytest.approx(0.05)


def test_configuration_errors_name_the_key():
    data = read_toml(DEFAULT_CONFIG)
    data["modes"] = {
        "hold_max_m": 0.9,
        "velocity_frame": "world",
        "typo": 1,
        "rc": {"mode_channel": 1, "yaw_channel": 19, "reversed_axes": ["elevator"]},
        "altitude": {"hover_thrust": 0.95},
    }
    with pytest.raises(ConfigError) as e:
        parse_config(data)
    text = str(e.value)
    for key in (
        "[modes].hold_max_m: must be >= 1.000",
        "[modes].velocity_frame",
        "[modes].typo: unknown key",
        "[modes.rc]: two functions share an RC channel",
        "[modes.rc].yaw_channel",
        "[modes.rc].reversed_axes",
        "[modes.altitude].hover_thrust",
    ):
        assert key in text, text


def estimate(t=10.0, healthy=True, velocity=(0.1, 0.0, 0.0), wall=(1.2, 0.1)):
    return NwpsEstimate(
        t=t,
        wall_distance_m=wall[0],
        wall_yaw_rad=wall[1],
        sigma_m=0.01,
        position_ned=(-1.2, 0.0, -1.5),
        velocity_ned=velocity,
        covariance_ned=((0.01, 0, 0), (0, 0.01, 0), (0, 0, 0.01)),
        yaw_rad=0.0,
        healthy=healthy,
        reset_counter=0,
        lidars_used=(True,) * 4,
        source="kalman",
    )


def test_estimate_fields_grade_the_estimate():
    def grade(est, now=10.1):
        f = estimate_fields(est, now, 0.2)
        return f["pose_ok"], f["wall_ok"], f["velocity_ok"]

    assert grade(estimate()) == (True, True, True)
    assert grade(estimate(), now=10.21) == (False, False, False)  # stale
    assert grade(None) == (False, False, False)
    assert grade(estimate(healthy=False)) == (False, False, True)  # Brake can still hold
    assert grade(estimate(wall=(math.nan, math.nan))) == (True, False, True)
    assert grade(estimate(velocity=(math.nan,) * 3)) == (False, False, False)
    assert estimate_fields(estimate(), 10.1, 0.2)["wall_distance_m"] == 1.2


MOSTLY_TRUE = st.sampled_from((True, True, True, True, False))  # failures are the exception
TICK = st.fixed_dictionaries(
    {
        "switch": st.sampled_from(SWITCHES),
        "sticks": st.sampled_from((FULL, TOWARDS, Sticks())),
        "autopilot": st.sampled_from(("obey", "obey", "obey", "ignore", "flip")),
        "dt": st.sampled_from((0.02, 0.02, 0.3, 3.0)),
        **{
            flag: MOSTLY_TRUE
            for flag in (
                "rc_ok",
                "link_ok",
                "flying",
                "pose_ok",
                "wall_ok",
                "velocity_ok",
                "deadline_ok",
            )  # fmt: skip
        },
        "contact": st.booleans(),
        "stopping": st.sampled_from((False,) * 19 + (True,)),
    }
)


@settings(max_examples=300, deadline=None)
@given(st.lists(TICK, min_size=1, max_size=60))
def test_invariants_hold_along_random_flights(ticks):
    """Reachable states, not only constructed ones: random inputs against a capricious
    autopilot that obeys, ignores requests or switches mode by itself."""
    s, offboard, t = ModeState(), False, 0.0
    for drawn in ticks:
        tick = dict(drawn)
        autopilot, dt = tick.pop("autopilot"), tick.pop("dt")
        t += dt
        i = inputs(t=t, offboard_active=offboard, **tick)
        new, out = step_modes(CFG, s, i)
        check_step(s, i, new, out)
        if autopilot == "flip":
            offboard = not offboard
        elif autopilot == "obey" and out.request != Request.NONE:
            offboard = out.request == Request.ENTER_OFFBOARD
        s = new


def test_no_horizontal_mode_on_the_ground():
    """ArduCopter accepts GUIDED_NOGPS disarmed on the ground: the companion must not ask."""
    f = Flight(switch=SwitchPosition.AUTO_HORIZONTAL, flying=False)
    out = f.tick()
    assert out.mode == Mode.MANUAL and out.request == Request.NONE
    assert any("refused, not flying" in t.text for t in out.statustexts)
    f.tick(switch=SwitchPosition.MANUAL)
    f.tick(switch=SwitchPosition.AUTO_HORIZONTAL, flying=True)
    assert f.tick().mode == Mode.AUTO_HORIZONTAL
    out = f.tick(flying=False)  # landed (or disarmed) in the mode: hand back
    assert out.mode == Mode.MANUAL and out.request == Request.LEAVE_OFFBOARD
    assert "landed" in out.failsafes


def test_stopping_the_companion_zeroes_thrusters_and_leaves_offboard():
    f = Flight(switch=SwitchPosition.AUTO_HORIZONTAL, pilot_mode="POSCTL")
    f.tick()
    assert f.tick().thrusters_enabled
    out = f.tick(stopping=True)
    assert out.mode == Mode.MANUAL and not out.thrusters_enabled
    assert out.request == Request.LEAVE_OFFBOARD and out.restore_mode == "POSCTL"
    assert any("stopping" in t.text for t in out.statustexts)


def auto_flight(**kw) -> Flight:
    """Auto-horizontal, OFFBOARD confirmed, holding 1.2 m at along_wall_m = 0."""
    f = Flight(switch=SwitchPosition.AUTO_HORIZONTAL, along_wall_m=0.0, **kw)
    f.tick()
    assert f.tick().mode == Mode.AUTO_HORIZONTAL
    return f


def test_wall_lost_in_auto_brakes_and_holds_the_place_along_the_wall():
    f = auto_flight()
    out = f.tick(wall_ok=False, along_wall_m=0.05)  # the beams left the wall; the pose is fine
    assert out.mode == Mode.BRAKE and out.failsafes == ("wall_lost",)
    assert out.statustexts[0].text == "NWPS: BRAKE, wall lost"
    assert out.reference.kind == ReferenceKind.HOLD
    assert out.reference.distance_m == pytest.approx(1.2)
    assert out.reference.velocity_mps == (0.0, 0.0)  # at the place where it was lost
    out = f.tick(along_wall_m=0.15)  # slid 0.1 m right on: back to the left
    assert out.reference.velocity_mps[1] == pytest.approx(-CFG.place_gain_per_s * 0.1)
    out = f.tick(along_wall_m=-2.0)
    assert out.reference.velocity_mps[1] == CFG.max_sideways_speed_mps  # bounded


def test_brake_without_a_position_holds_a_zero_velocity():
    f = auto_flight()
    out = f.tick(wall_ok=False, along_wall_m=math.nan)
    assert out.mode == Mode.BRAKE
    assert out.reference == Reference(ReferenceKind.VELOCITY, Frame.BODY, (0.0, 0.0))


@pytest.mark.parametrize(
    "along, expected",
    [
        (-0.5, 0.3),  # far from the end: the stick's speed
        (-3.0, 0.3),  # past the other end: back, at most at the stick's full speed
        (1.0 - 0.05, 0.05),  # 5 cm before it: place gain * room (< sqrt(2 a room))
        (1.0, 0.0),  # at it: stopped
        (1.1, -0.1),  # past it: back
    ],
)
def test_auto_horizontal_towards_the_wall_end_stops_before_it(along, expected):
    f = auto_flight(along_limits_m=(-1.0, 1.0))
    out = f.tick(sticks=Sticks(roll=1.0), along_wall_m=along)
    assert out.mode == Mode.AUTO_HORIZONTAL
    assert out.reference.velocity_mps[1] == pytest.approx(expected)
    # Away from the end the stick is free, unless past the other end.
    away = f.tick(sticks=Sticks(roll=-1.0)).reference.velocity_mps[1]
    assert away < 0.0 if along > -1.0 else away == pytest.approx(0.3)


def test_the_braking_curve_to_the_wall_end():
    # Full stick, 0.5 m before the end: no faster than stops there at edge_decel_mps2.
    f = auto_flight(along_limits_m=(-1.0, 1.0))
    out = f.tick(sticks=Sticks(roll=1.0), along_wall_m=0.9)
    assert out.reference.velocity_mps[1] == pytest.approx(0.1)
    out = f.tick(sticks=Sticks(roll=1.0), along_wall_m=0.85)
    room = 0.15
    assert out.reference.velocity_mps[1] == pytest.approx(
        min(math.sqrt(2 * CFG.edge_decel_mps2 * room), CFG.place_gain_per_s * room)
    )


@pytest.mark.parametrize("side", [1, -1])
def test_no_sideways_speed_towards_beams_that_left_the_wall(side):
    f = auto_flight(edge_side=side)
    out = f.tick(sticks=Sticks(roll=float(side)))
    assert out.mode == Mode.AUTO_HORIZONTAL and out.reference.velocity_mps[1] == 0.0
    away = f.tick(sticks=Sticks(roll=-float(side))).reference.velocity_mps[1]
    assert away == pytest.approx(-side * CFG.max_sideways_speed_mps)


def test_estimate_fields_carry_the_wall_edges():
    lost = replace(estimate(), wall_valid=False, wall_reason="x", along_wall_m=0.4)
    f = estimate_fields(lost, 10.1, 0.2)
    assert f["pose_ok"] and not f["wall_ok"] and f["along_wall_m"] == 0.4
    held = replace(estimate(), along_limits_m=(-1.0, 1.0), edge_side=1)
    f = estimate_fields(held, 10.1, 0.2)
    assert f["wall_ok"] and f["along_limits_m"] == (-1.0, 1.0) and f["edge_side"] == 1


def test_auto_horizontal_with_the_roll_stick_centred_holds_its_place_along_the_wall():
    f = auto_flight()  # entered at along_wall_m = 0
    out = f.tick(along_wall_m=0.05)  # slid 5 cm right with the stick centred: come back
    assert out.reference.velocity_mps[1] == pytest.approx(-CFG.place_gain_per_s * 0.05)
    out = f.tick(along_wall_m=0.4)  # a UWB burst says 0.4 m: no faster than place_speed_mps
    assert out.reference.velocity_mps[1] == pytest.approx(-CFG.place_speed_mps)
    for _ in range(50):  # 1 s of full stick right: the place moves with it, at its speed ...
        out = f.tick(sticks=Sticks(roll=1.0), along_wall_m=0.1)
    lead = ModesConfig().max_sideways_speed_mps * 1.0
    assert lead > PLACE_LEAD_M  # ... but no further ahead of the vehicle than PLACE_LEAD_M
    assert f.state.place_along_m == pytest.approx(0.1 + PLACE_LEAD_M)
    out = f.tick(sticks=Sticks(), along_wall_m=0.1 + PLACE_LEAD_M)  # released there: held
    assert out.reference.velocity_mps[1] == pytest.approx(0.0)
    assert f.tick(along_wall_m=math.nan).reference.velocity_mps[1] == 0.0  # no position: 0 m/s


def test_a_drift_along_the_wall_does_not_move_auto_horizontals_place():
    f = auto_flight()  # entered at along_wall_m = 0
    for along in (-0.02 * k for k in range(1, 51)):  # slid 1 m left, the stick centred ...
        f.tick(along_wall_m=float(along))
    assert f.state.place_along_m == 0.0  # ... the place stays where the stick left it
    out = f.tick(along_wall_m=-1.0)
    assert out.reference.velocity_mps[1] == pytest.approx(CFG.place_speed_mps)  # back, capped
    for _ in range(10):  # the stick right, the vehicle still 1 m left: the place does not wind
        f.tick(sticks=Sticks(roll=1.0), along_wall_m=-1.0)
    assert f.state.place_along_m == 0.0
    for _ in range(10):  # the stick left, towards the vehicle: the place follows the stick
        f.tick(sticks=Sticks(roll=-1.0), along_wall_m=-1.0)
    assert -1.0 - PLACE_LEAD_M <= f.state.place_along_m < 0.0
