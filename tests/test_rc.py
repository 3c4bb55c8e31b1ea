"""RC decoding: stick shaping, invalid values, the debounced switch, RC loss."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from flight_modes.rc import (
    RcConfig,
    RcFrame,
    SwitchPosition,
    channel_us,
    contact_requested,
    debouncer,
    decode_sticks,
    normalise,
    rc_lost,
    shape,
)

CFG = RcConfig()
UNUSED = 65535


def frame(t=0.0, roll=1500, pitch=1500, throttle=1500, yaw=1500, mode=1000, chancount=8):
    channels = (roll, pitch, throttle, yaw, mode, 1000, 1000, 1000) + (UNUSED,) * 10
    return RcFrame(t, channels, chancount)


@given(st.floats(-1.0, 1.0), st.floats(0.0, 0.3), st.floats(0.0, 1.0))
def test_shape_is_odd_monotone_bounded_and_keeps_full_deflection(x, deadband, expo):
    y = shape(x, deadband, expo)
    assert -1.0 <= y <= 1.0 and shape(-x, deadband, expo) == -y
    assert shape(min(1.0, x + 0.01), deadband, expo) >= y
    if abs(x) <= deadband:
        assert y == 0.0
    assert shape(1.0, deadband, expo) == pytest.approx(1.0)


def test_expo_and_deadband_values():
    # Half-way past the deadband: linear part 0.5, cubic part 0.125, mixed by expo.
    assert shape(0.55, 0.1, 0.0) == pytest.approx(0.5)
    assert shape(0.55, 0.1, 1.0) == pytest.approx(0.125)
    assert shape(0.55, 0.1, 0.4) == pytest.approx(0.6 * 0.5 + 0.4 * 0.125)


def test_normalise_uses_the_trim_as_centre_and_each_side_its_end():
    assert normalise(1550, 1550, 1000, 2000) == 0.0
    assert normalise(2000, 1550, 1000, 2000) == 1.0
    assert normalise(1000, 1550, 1000, 2000) == -1.0
    assert normalise(1275, 1550, 1000, 2000) == pytest.approx(-0.5)
    assert normalise(2100, 1500, 1000, 2000) == 1.0  # clamped


def test_decode_sticks_maps_channels_and_marks_invalid_values():
    config = RcConfig(deadband=0.0, expo=0.0, reversed_axes=("pitch",))
    sticks = decode_sticks(config, frame(roll=2000, pitch=1250, throttle=0, yaw=UNUSED))
    assert sticks.roll == 1.0 and sticks.pitch == pytest.approx(0.5)
    assert sticks.throttle is None and sticks.yaw is None
    assert decode_sticks(config, frame(roll=799)).roll is None
    assert decode_sticks(config, frame(roll=2201)).roll is None
    remapped = RcConfig(roll_channel=6, deadband=0.0, expo=0.0)
    assert decode_sticks(remapped, frame(roll=2000)).roll == -1.0  # channel 6 holds 1000 us


def test_channels_beyond_chancount_are_absent():
    f = frame(chancount=4)
    assert channel_us(f, 4) == 1500 and channel_us(f, 5) is None and channel_us(f, 0) is None


def test_contact_switch_is_optional():
    assert not contact_requested(CFG, frame())
    config = RcConfig(contact_channel=6)
    high = RcFrame(0.0, (1500,) * 5 + (1900,), 6)
    assert contact_requested(config, high) and not contact_requested(config, frame())


def feed(samples):
    """samples: (t, us) pairs; returns the accepted position after each."""
    d = debouncer(CFG)
    out = []
    for t, us in samples:
        d = d.update(t, us)
        out.append(d.position)
    return out


def test_switch_thresholds():
    positions = feed([(0.02 * k, us) for k, us in enumerate([1100] * 5 + [1500] * 5 + [1900] * 5)])
    assert positions[4] == SwitchPosition.MANUAL
    assert positions[9] == SwitchPosition.MANUAL_HORIZONTAL
    assert positions[14] == SwitchPosition.AUTO_HORIZONTAL


def test_debounce_needs_both_samples_and_time():
    # 3 samples at 50 Hz span 0.04 s < 0.05 s: the 4th sample (0.06 s) accepts it.
    positions = feed([(0.02 * k, 1900) for k in range(5)])
    assert positions == [None, None, None, SwitchPosition.AUTO_HORIZONTAL] + [
        SwitchPosition.AUTO_HORIZONTAL
    ]
    # Fast samples (1 kHz): time is the limit, not the count.
    fast = feed([(0.001 * k, 1900) for k in range(60)])
    assert fast.index(SwitchPosition.AUTO_HORIZONTAL) == 50


def test_glitches_and_invalid_samples_do_not_change_the_position():
    t = [0.02 * k for k in range(40)]
    us = [1100] * 10 + [1900, 1900, 1100] + [1100] * 5 + [0, UNUSED, 2500] + [1100] * 20
    positions = feed(list(zip(t, us[:40], strict=True)))
    assert all(p == SwitchPosition.MANUAL for p in positions[3:])


def test_alternating_positions_never_settle():
    positions = feed([(0.02 * k, 1500 if k % 2 else 1900) for k in range(40)])
    assert set(positions) == {None}


def test_rc_lost():
    last = frame(t=10.0)
    assert rc_lost(CFG, None, 10.0)
    assert not rc_lost(CFG, last, 10.0 + CFG.timeout_s)
    assert rc_lost(CFG, last, 10.0 + CFG.timeout_s + 0.01)
    assert rc_lost(CFG, frame(t=10.0, chancount=0), 10.0)
    dead = frame(t=10.0, roll=0, pitch=0, throttle=0, yaw=0, mode=0)
    assert rc_lost(CFG, dead, 10.0)
    assert not rc_lost(CFG, frame(t=10.0, roll=0, pitch=0, throttle=0, yaw=0), 10.0)


@given(
    st.lists(st.integers(0, 65535), min_size=0, max_size=18),
    st.integers(0, 18),
    st.floats(0.0, 10.0),
)
def test_any_rc_channels_message_decodes_without_error(channels, chancount, now):
    f = RcFrame(0.0, tuple(channels), chancount)
    sticks = decode_sticks(CFG, f)
    for value in (sticks.roll, sticks.pitch, sticks.throttle, sticks.yaw):
        assert value is None or -1.0 <= value <= 1.0
    assert isinstance(rc_lost(CFG, f, now), bool)
    d = debouncer(CFG).update(0.0, channel_us(f, CFG.mode_channel))
    assert d.position is None or d.position in SwitchPosition
