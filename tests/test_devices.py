"""The simulator's pty devices read by the real pyserial drivers: frames arrive decoded,
corrupt bytes are dropped and counted, a port that vanishes and comes back is survived."""

from __future__ import annotations

import time

import numpy as np
import pytest

from companion.config import load_config
from sensors.pozyx import anchors_ned
from sensors.readings import UwbFix, UwbRanges
from sensors.serial_readers import PozyxReader, TfminiReader
from sensors.tfmini import encode_frame
from sim.devices import PozyxDevice, TfminiDevice, ranges_from_truth

UWB = load_config().uwb


def poll_until(reader, count: int, now: float = 0.0, wait_s: float = 2.0) -> list:
    """Poll until ``count`` readings arrived: the pty hands bytes over asynchronously. The
    wait is a hang guard, not a timing assertion."""
    got = []
    deadline = time.monotonic() + wait_s
    while len(got) < count and time.monotonic() < deadline:
        got += reader.poll(now)
        time.sleep(0.001)
    return got


def test_tfmini_frames_over_a_pty():
    with TfminiDevice("tfmini-s") as device:
        reader = TfminiReader(device.path, model="tfmini-s", index=3)
        assert reader.poll(0.0) == [] and reader.state == "connected"
        device.send(123, 500)
        device.send(0xFFFE, 0xFFFF)  # TFMini-S "-2": signal saturated
        (good, bad) = poll_until(reader, 2, now=7.25)
        assert (good.t, good.index, good.range_m, good.valid) == (7.25, 3, 1.23, True)
        assert not bad.valid and bad.reason == "saturated"
        reader.close()


def test_corrupt_and_truncated_frames_are_dropped_and_counted():
    with TfminiDevice() as device:
        reader = TfminiReader(device.path)
        reader.poll(0.0)
        corrupt = bytearray(encode_frame(250, 300))
        corrupt[2] ^= 0xFF
        device.send_raw(bytes(corrupt))
        device.send_raw(encode_frame(260, 300)[:5])  # truncated
        device.send(270, 300)
        (sample,) = poll_until(reader, 1)
        assert sample.range_m == 2.70
        assert reader.parser.frames_dropped >= 2 and reader.parser.bytes_skipped == 14
        reader.close()


def test_tfmini_port_vanishes_and_comes_back(tmp_path):
    link = tmp_path / "ttyTFMINI0"
    device = TfminiDevice(link=link)
    reader = TfminiReader(str(link))
    device.send(150, 400)
    device.close()  # unplugged before the reader ever polled
    assert poll_until(reader, 1, wait_s=0.2) == []
    # first poll opened nothing (the link is gone) or hit the dead pty: never an exception
    assert reader.state == "disconnected"

    device = TfminiDevice(link=link)
    reader.poll(0.5)  # reopen attempts are paced by the caller's clock: every 0.5 s
    assert reader.state == "connected"
    device.close()
    assert poll_until(reader, 1, now=0.6, wait_s=0.2) == []
    assert reader.state == "disconnected" and reader.disconnects == 1

    with TfminiDevice(link=link) as device:  # plugged back in
        assert reader.poll(1.0) == []  # too soon after the loss at 0.6
        assert reader.state == "disconnected"
        reader.poll(1.1)
        assert reader.state == "connected"
        device.send(180, 400)
        (sample,) = poll_until(reader, 1, now=1.2)
        assert sample.range_m == 1.80
        reader.close()


def test_missing_port_is_reported_not_raised():
    reader = TfminiReader("/nonexistent/ttyUSB9")
    assert reader.poll(0.0) == [] and reader.poll(1.0) == []
    assert reader.state == "disconnected" and reader.open_failures == 2


@pytest.fixture
def tag(tmp_path):
    device = PozyxDevice(UWB, link=tmp_path / "ttyACM0", polls_until_ready=2)
    yield device
    device.close()


def test_pozyx_position_round_trip_in_ned(tag):
    reader = PozyxReader(tag.path, 115200, UWB, "position")
    truth = np.array([-1.234, 0.567, -1.89])
    tag.set_position_ned(truth)
    (fix,) = reader.poll(3.0)
    assert isinstance(fix, UwbFix) and fix.t == 3.0 and fix.source == "pozyx"
    # the tag reports whole millimetres: 0.5 mm rounding per axis
    np.testing.assert_allclose(fix.position_ned, truth, atol=0.0005 + 1e-12)
    reader.close()


def test_pozyx_ranges_mode(tag):
    reader = PozyxReader(tag.path, 115200, UWB, "ranges")
    truth = ranges_from_truth((-1.0, 0.5, -1.5), anchors_ned(UWB))
    del truth[0x6003]  # one anchor shadowed: ranging to it fails
    tag.set_ranges(truth)
    (ranges,) = reader.poll(1.0)
    assert isinstance(ranges, UwbRanges)
    assert ranges.anchor_ids == (0x6001, 0x6002, 0x6004, 0x6005)
    np.testing.assert_allclose(ranges.ranges_m, [truth[i] for i in ranges.anchor_ids], atol=5e-4)
    assert len(ranges.rssi_dbm) == 4
    assert reader.errors == {"device": 1}
    reader.close()


def test_pozyx_faults_are_counted_and_port_loss_survived(tag):
    reader = PozyxReader(tag.path, 115200, UWB, "position")
    tag.set_position_ned((-1.0, 0.0, -1.5))
    assert len(reader.poll(0.0)) == 1
    tag.corrupt_replies(1)
    assert reader.poll(0.1) == []
    assert reader.errors == {"malformed": 1} and reader.failed_polls == 1
    path = tag.link
    tag.close()
    assert reader.poll(0.2) == []
    assert reader.state == "disconnected" and reader.disconnects == 1
    with PozyxDevice(UWB, link=path) as back:
        back.set_position_ned((-2.0, 1.0, -1.0))
        (fix,) = reader.poll(1.0)
        np.testing.assert_allclose(fix.position_ned, (-2.0, 1.0, -1.0), atol=1e-9)
        reader.close()


def test_not_a_pozyx_is_rejected(tmp_path):
    # A TFMini on the port the configuration says is the Pozyx: WHO_AM_I never answers.
    with TfminiDevice(link=tmp_path / "ttyACM0") as wrong:
        reader = PozyxReader(wrong.path, 115200, UWB, "position", timeout=0.02)
        assert reader.poll(0.0) == []
        assert reader.state == "disconnected" and reader.open_failures == 1
        assert reader.errors == {"timeout": 1}


def test_a_link_never_replaces_a_real_file(tmp_path):
    precious = tmp_path / "ttyUSB0"
    precious.write_text("not a device")
    with pytest.raises(FileExistsError, match="is not a device link"):
        TfminiDevice(link=precious)
    with pytest.raises(FileExistsError, match="is not a device link"):
        PozyxDevice(UWB, link=precious)
    assert precious.read_text() == "not a device"
