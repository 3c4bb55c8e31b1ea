"""TFMini frame encoding and the incremental parser: hand-worked frames, per-model invalid
codes, and property tests for resynchronisation and split invariance."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from sensors.tfmini import MODELS, TfminiParser, encode_frame

# 1.23 m, strength 500: 59 59 7B 00 F4 01 00 00, sum = 0x222 -> checksum 0x22 (worked by hand).
FRAME_123 = bytes.fromhex("59597B00F401000022")


def test_hand_worked_frame_encodes_and_parses():
    assert encode_frame(123, 500) == FRAME_123
    parser = TfminiParser("tfmini", index=2)
    (sample,) = parser.feed(FRAME_123, t=4.5)
    assert (sample.t, sample.index, sample.range_m, sample.strength) == (4.5, 2, 1.23, 500)
    assert sample.valid and sample.reason == ""
    assert (parser.frames_ok, parser.frames_dropped, parser.bytes_skipped) == (1, 0, 0)


def test_bytes_six_and_seven_enter_the_checksum():
    # Temperature bytes of a TFMini-S: 0x20 0x08 -> 2080/8 - 256 = 4 degC; checksum 0x22+0x28.
    assert encode_frame(123, 500, 0x20, 0x08)[-1] == 0x4A


@pytest.mark.parametrize(
    ("model", "distance_cm", "strength", "reason"),
    [
        # original TFMini: strength < 20 gives 0xFFFF; beyond 12 m the distance clamps to 1200
        ("tfmini", 0xFFFF, 12, "weak"),
        ("tfmini", 350, 19, "weak"),
        ("tfmini", 1200, 300, "out_of_range"),
        ("tfmini", 0xFFFF, 300, "no_target"),
        ("tfmini", 250, 0xFFFF, "saturated"),
        ("tfmini", 29, 800, "out_of_range"),
        # TFMini-S: -1 weak (strength <= 100), -2 signal saturated, -4 ambient light saturated
        ("tfmini-s", 0xFFFF, 80, "weak"),
        ("tfmini-s", 0xFFFE, 0xFFFF, "saturated"),
        ("tfmini-s", 0xFFFC, 500, "ambient"),
        ("tfmini-s", 350, 100, "weak"),
        ("tfmini-s", 1201, 500, "out_of_range"),
        # TFMini Plus: distance 0 when strength < 100 or = 65535
        ("tfmini-plus", 0, 40, "weak"),
        ("tfmini-plus", 0, 0xFFFF, "saturated"),
        ("tfmini-plus", 0, 900, "no_target"),
        ("tfmini-plus", 350, 99, "weak"),
        ("tfmini-plus", 12, 900, "out_of_range"),
    ],
)
def test_invalid_readings_per_model(model, distance_cm, strength, reason):
    parser = TfminiParser(model)
    (sample,) = parser.feed(encode_frame(distance_cm, strength), t=0.0)
    assert not sample.valid and sample.reason == reason and math.isnan(sample.range_m)
    assert parser.invalid_readings == {reason: 1}


@pytest.mark.parametrize(
    ("model", "distance_cm", "strength"),
    [
        ("tfmini", 30, 20),
        ("tfmini", 1199, 2000),
        ("tfmini-s", 1200, 101),
        ("tfmini-plus", 1200, 100),
        ("tfmini-plus", 30, 65534),
    ],
)
def test_valid_edges_per_model(model, distance_cm, strength):
    (sample,) = TfminiParser(model).feed(encode_frame(distance_cm, strength), t=0.0)
    assert sample.valid and sample.range_m == distance_cm / 100


def test_unknown_model_is_a_clear_error():
    with pytest.raises(ValueError, match="unknown TFMini model 'tf02'"):
        TfminiParser("tf02")


def test_bad_checksum_is_dropped_and_counted():
    corrupt = bytearray(FRAME_123)
    corrupt[3] ^= 0x10
    parser = TfminiParser()
    assert parser.feed(bytes(corrupt) + FRAME_123, t=0.0)[0].range_m == 1.23
    assert (parser.frames_ok, parser.frames_dropped, parser.bytes_skipped) == (1, 1, 9)


@pytest.mark.parametrize("cut", range(1, 9))
def test_truncated_frame_does_not_hide_the_next(cut):
    # The next frame starts inside the window of the truncated one: after the bad checksum the
    # parser must search again from the byte after the false header, not skip 9 bytes.
    # (Values where no window straddling the cut passes the checksum by chance: 1 in 256 would,
    # e.g. distances 200, 201, 202 at cut 1; the protocol itself cannot tell those apart.)
    parser = TfminiParser()
    frames = [encode_frame(150, 400), encode_frame(275, 380), encode_frame(390, 360)]
    samples = parser.feed(FRAME_123[:cut] + b"".join(frames), t=0.0)
    assert [s.range_m for s in samples] == [1.50, 2.75, 3.90]
    assert parser.bytes_skipped == cut and parser.pending == 0


def test_split_frame_waits_for_its_rest():
    parser = TfminiParser()
    assert parser.feed(FRAME_123[:5], t=1.0) == []
    assert parser.pending == 5
    (sample,) = parser.feed(FRAME_123[5:], t=1.01)
    assert sample.t == 1.01 and sample.range_m == 1.23


# --- property tests ---------------------------------------------------------------------

# Garbage rich in 0x59 so that false headers and bad-checksum windows are common.
garbage_st = st.lists(st.one_of(st.just(0x59), st.integers(0, 255)), max_size=30).map(bytes)
frames_st = st.lists(
    st.builds(encode_frame, st.integers(0, 0xFFFF), st.integers(0, 0xFFFF)), max_size=12
)


def _strip_headers(garbage: bytes) -> bytes:
    """Garbage that cannot join a real frame: no 59 59 inside, no trailing 59 (a trailing 59
    followed by a frame's 59 59 is a false header overlapping the real one; the protocol has no
    way to tell them apart, 1 in 256 such windows passes the checksum)."""
    while HEADER_BYTES in garbage:
        garbage = garbage.replace(HEADER_BYTES, b"\x59")
    return garbage.rstrip(b"\x59")


HEADER_BYTES = b"\x59\x59"


@given(st.one_of(st.binary(max_size=400), garbage_st), st.sampled_from(sorted(MODELS)))
def test_parser_never_crashes_and_accounts_for_every_byte(data, model):
    parser = TfminiParser(model)
    samples = parser.feed(data, t=0.0)
    assert len(samples) == parser.frames_ok
    assert 9 * parser.frames_ok + parser.bytes_skipped + parser.pending == len(data)
    assert sum(parser.invalid_readings.values()) == sum(not s.valid for s in samples)
    assert parser.pending < 9


@given(frames_st, st.lists(garbage_st, min_size=13, max_size=13))
def test_every_intact_frame_is_recovered_through_garbage(frames, garbages):
    garbages = [_strip_headers(g) for g in garbages[: len(frames)] + garbages[-1:]]
    stream = b"".join(g + f for g, f in zip(garbages, frames, strict=False)) + garbages[-1]
    parser = TfminiParser("tfmini")
    samples = parser.feed(stream, t=0.0)
    expected = [TfminiParser("tfmini").feed(f, t=0.0)[0] for f in frames]
    assert samples == expected
    assert parser.frames_ok == len(frames)
    assert parser.bytes_skipped + parser.pending == sum(map(len, garbages))


@given(garbage_st, frames_st, st.data())
def test_split_at_any_boundaries_gives_the_same_result(garbage, frames, data):
    stream = garbage + b"".join(frames) + garbage
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=10)))
    whole = TfminiParser("tfmini-s")
    expected = whole.feed(stream, t=0.0)
    parts = TfminiParser("tfmini-s")
    got = []
    for a, b in zip([0, *cuts], [*cuts, len(stream)], strict=True):
        got += parts.feed(stream[a:b], t=0.0)
    assert got == expected
    assert (parts.frames_ok, parts.frames_dropped, parts.bytes_skipped, parts.pending) == (
        whole.frames_ok,
        whole.frames_dropped,
        whole.bytes_skipped,
        whole.pending,
    )


def test_split_at_every_single_byte_boundary():
    stream = b"\x00\x59garbage\x59" + FRAME_123 + encode_frame(456, 70) + b"\x59\x59\x01"
    expected = TfminiParser().feed(stream, t=0.0)
    for cut in range(len(stream) + 1):
        parser = TfminiParser()
        assert parser.feed(stream[:cut], t=0.0) + parser.feed(stream[cut:], t=0.0) == expected
