"""Pozyx protocol encode/decode, the Pozyx frame <-> NED conversion, and the protocol client
against the simulated tag on a real pseudo-terminal."""

from __future__ import annotations

import dataclasses
import time

import numpy as np
import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from companion.config import load_config
from sensors import pozyx
from sim.devices import PozyxDevice

UWB = load_config().uwb  # heading 90 deg, origin (-4, -2, 0): Pozyx x = east, y = north


def test_request_lines_match_pypozyx_format():
    # pypozyx: 'R,%0.2x,%i\r' and 'F,%0.2x,%s,%i\r' with the reply length + 1
    assert pozyx.encode_read(0x30, 12) == b"R,30,12\r"
    assert pozyx.encode_function(0xB6, pozyx.encode_id(1), 0) == b"F,b6,0100,1\r"
    assert pozyx.encode_function(0xC7, pozyx.encode_id(0x6001), 10) == b"F,c7,0160,11\r"


def test_request_round_trip_and_garbage():
    line = pozyx.encode_function(0xB5, pozyx.encode_id(0x6002), 0)
    assert pozyx.decode_request(line) == pozyx.Request("F", 0xB5, b"\x02\x60", 1)
    for bad in (b"", b"R,30", b"R,zz,1", b"F,b5,xyz,1", b"Q,1,2", b"\xff\xfe"):
        assert pozyx.decode_request(bad) is None


def test_reply_decoding_checks_format_and_length():
    assert pozyx.decode_reply(b"D,43\r\n", 1) == b"\x43"
    assert pozyx.decode_reply(b"D,4300\r\n", 1) is None  # wrong length
    assert pozyx.decode_reply(b"X,43\r\n", 1) is None
    assert pozyx.decode_reply(b"D,4g\r\n", 1) is None
    assert pozyx.decode_reply(b"D,\xff\xff\r\n", 1) is None


def test_position_registers_are_int32_mm_little_endian():
    data = bytes.fromhex("d0070000b80b000018fcffff")  # 2000, 3000, -1000
    assert pozyx.decode_position(data) == (2000, 3000, -1000)
    assert pozyx.encode_position((2000, 3000, -1000)) == data


def test_device_range_layout():
    r = pozyx.DeviceRange(timestamp_ms=123456, distance_mm=3640, rss_dbm=-91)
    data = pozyx.encode_device_range(r)
    assert len(data) == 10 and data[4:8] == (3640).to_bytes(4, "little")
    assert pozyx.decode_device_range(data) == r


def test_worked_example_pozyx_to_ned():
    # heading 90: north = y, east = x, down = -z; plus the origin (-4, -2, 0)
    p = pozyx.pozyx_to_ned((2000, 3000, 1500), UWB)
    np.testing.assert_allclose(p, [-1.0, 0.0, -1.5], atol=1e-12)
    np.testing.assert_allclose(pozyx.ned_to_pozyx_mm(p, UWB), [2000, 3000, 1500], atol=1e-9)


def test_anchors_in_ned():
    anchors = pozyx.anchors_ned(UWB)
    np.testing.assert_allclose(anchors[0x6001], [-4.0, -2.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(anchors[0x6004], [-0.1, 2.0, -3.0], atol=1e-12)


coords = st.floats(-1e5, 1e5, allow_nan=False)


@given(st.tuples(coords, coords, coords), st.floats(-360, 360), st.tuples(coords, coords, coords))
def test_conversion_round_trip_and_is_an_isometry(p_mm, heading, origin):
    uwb = dataclasses.replace(UWB, frame_heading_deg=heading, frame_origin_ned_m=origin)
    p_ned = pozyx.pozyx_to_ned(p_mm, uwb)
    np.testing.assert_allclose(pozyx.ned_to_pozyx_mm(p_ned, uwb), p_mm, atol=1e-6)
    # distances are preserved: |p_ned - origin| = |p_mm| / 1000
    assert np.isclose(np.linalg.norm(p_ned - np.asarray(origin)), np.linalg.norm(p_mm) / 1000)


# --- client over a real pty ---------------------------------------------------------------


@pytest.fixture
def tag():
    device = PozyxDevice(UWB, polls_until_ready=3)
    port = serial.Serial(device.path, 115200, timeout=0.1)
    yield device, pozyx.PozyxClient(port)
    port.close()
    device.close()


def test_client_reads_who_am_i_and_position(tag):
    device, client = tag
    assert client.who_am_i_ok()
    device.set_position_ned((-1.0, 0.0, -1.5))
    assert client.position_mm() == (2000, 3000, 1500)
    assert not client.errors


def test_client_ranging(tag):
    device, client = tag
    device.set_ranges({0x6001: 3.6404, 0x6003: 4.5})
    r = client.range_to(0x6001)
    assert r.distance_mm == 3640 and -100 < r.rss_dbm < -60
    assert client.range_to(0x6002) is None  # no range to that anchor: the tag's error flag
    assert client.errors == {"device": 1}


def test_positioning_failure_is_counted_not_raised(tag):
    device, client = tag
    device.set_position_ned(None)
    assert client.position_mm() is None
    assert client.errors == {"device": 1}


def test_malformed_and_missing_replies_are_counted(tag):
    device, client = tag
    device.set_position_ned((-1.0, 0.0, -1.5))
    device.corrupt_replies(1)
    assert client.position_mm() is None
    device.drop_replies(1)
    assert client.position_mm() is None  # waits one port timeout (0.1 s)
    assert client.errors == {"malformed": 1, "timeout": 1}
    assert client.position_mm() == (2000, 3000, 1500)  # and the next call works again


def test_garbage_on_the_line_before_a_request_is_flushed(tag):
    device, client = tag
    device.set_position_ned((-1.0, 0.0, -1.5))
    garbage = b"D,0000\r\nnoise\r\n"
    device.send_raw(garbage)
    deadline = time.monotonic() + 2.0  # the pty delivers asynchronously: wait for the bytes
    while client.stream.in_waiting < len(garbage) and time.monotonic() < deadline:
        time.sleep(0.001)
    assert client.position_mm() == (2000, 3000, 1500)
