"""The thruster board protocol: round trips, a fuzzed stream, the watchdog, a real pty."""

from __future__ import annotations

import math
import time

import pytest
import serial
from hypothesis import given
from hypothesis import strategies as st

from companion.config import load_config, load_config_with
from companion.thruster_board import (
    Board,
    BoardState,
    CommandFrame,
    FrameParser,
    StatusFrame,
    crc16_ccitt_false,
    encode_command,
    encode_status,
)
from companion.thruster_output import (
    command_to_force,
    force_to_command,
    forces_to_commands,
    px4_actuator_command,
)
from sensors.config import ConfigError
from sim.thruster_board_device import SimulatedThrusterBoard

COUNTS = st.integers(-1000, 1000)
COMMANDS = st.tuples(COUNTS, COUNTS, COUNTS, COUNTS).map(lambda c: tuple(x / 1000 for x in c))
SEQ = st.integers(0, 0xFFFF)
FLUSH = bytes(64)  # idle bytes: completes any false header left pending at the end


def test_crc_check_value():
    assert crc16_ccitt_false(b"123456789") == 0x29B1  # the catalogue check value


def test_command_frame_layout():
    frame = encode_command(0x1234, (1.0, -1.0, 0.0, 0.5), armed=True)
    assert frame[:2] == b"\xa5\x5a" and frame[2:5] == bytes([1, 0x01, 9])
    assert frame[5:7] == b"\x34\x12"
    assert frame[7:15] == bytes.fromhex("e80318fc0000f401")
    assert frame[15] == 0x01 and len(frame) == 18
    assert int.from_bytes(frame[16:], "little") == crc16_ccitt_false(frame[2:16])
    assert frame.hex() == "a55a0101093412e80318fc0000f40101bfef"  # docs/thruster_board.md


@given(SEQ, COMMANDS, st.booleans())
def test_command_round_trip(seq, commands, armed):
    assert FrameParser().feed(encode_command(seq, commands, armed)) == [
        CommandFrame(seq, commands, armed)
    ]


@given(SEQ, SEQ, st.sampled_from(BoardState), st.integers(0, 0xFFFF), st.integers(0, 0xFFFF))
def test_status_round_trip(seq, ack, state, trips, crc_errors):
    for current in (None, 3.25):
        status = StatusFrame(seq, ack, state, trips, crc_errors, current)
        assert FrameParser().feed(encode_status(seq, status)) == [status]


def test_commands_are_clamped_and_nan_is_stop():
    [frame] = FrameParser().feed(encode_command(1, (1.7, -3.0, float("nan"), 0.0004), True))
    assert frame.commands == (1.0, -1.0, 0.0, 0.0)


def test_bad_frames_are_counted_and_the_next_good_one_found():
    good = encode_command(7, (0.1, 0.2, 0.3, 0.4), True)
    corrupt = bytearray(good)
    corrupt[9] ^= 0x40
    wrong_version = bytearray(good)
    wrong_version[2] = 9
    parser = FrameParser()
    frames = parser.feed(bytes(corrupt) + bytes(wrong_version) + b"\x00\xa5" + good)
    assert frames == [CommandFrame(7, (0.1, 0.2, 0.3, 0.4), True)]
    assert parser.counts["crc"] == 1 and parser.counts["header"] == 1
    assert parser.counts["frames"] == 1


def test_split_anywhere_gives_the_same_frames():
    stream = b"".join(encode_command(k, (k / 10, 0, 0, 0), k % 2 == 0) for k in range(5))
    whole = FrameParser().feed(stream)
    for cut in range(len(stream)):
        parser = FrameParser()
        assert parser.feed(stream[:cut]) + parser.feed(stream[cut:]) == whole


@given(
    st.lists(
        st.tuples(st.binary(max_size=40), SEQ, COMMANDS, st.booleans()), min_size=1, max_size=8
    ),
    st.integers(1, 64),
)
def test_fuzzed_stream_never_crashes_and_recovers_every_intact_frame(parts, chunk):
    stream = b""
    sent = []
    for garbage, seq, commands, armed in parts:
        stream += garbage + encode_command(seq, commands, armed)
        sent.append(CommandFrame(seq, commands, armed))
    stream += FLUSH
    parser = FrameParser()
    got = []
    for k in range(0, len(stream), chunk):
        got += parser.feed(stream[k : k + chunk])
    # Garbage may by chance hold a frame with a valid CRC (1 in 65536): the sent frames are
    # then still all there, in order, as a subsequence.
    it = iter(got)
    assert all(any(g == s for g in it) for s in sent)
    assert parser.counts["discarded"] + len(parser.buffer) + 18 * len(got) == len(stream)


@given(st.binary(max_size=300))
def test_random_bytes_never_crash(data):
    parser = FrameParser()
    parser.feed(data)
    assert parser.counts["discarded"] + len(parser.buffer) + 18 * parser.counts["frames"] == len(
        data
    )


def test_board_watchdog_and_arming():
    board = Board(watchdog_s=0.2)
    board = board.receive(0.0, CommandFrame(1, (0.5, 0, 0, 0), armed=False))
    assert board.commands == (0, 0, 0, 0) and board.state == BoardState.DISARMED
    board = board.receive(0.1, CommandFrame(2, (0.5, -0.5, 0, 0), armed=True))
    assert board.tick(0.3).commands == (0.5, -0.5, 0, 0)
    tripped = board.tick(0.31)
    assert tripped.commands == (0, 0, 0, 0) and tripped.state == BoardState.WATCHDOG
    assert tripped.watchdog_trips == 1 and tripped.tick(5.0).watchdog_trips == 1
    resumed = tripped.receive(5.0, CommandFrame(3, (0.2, 0, 0, 0), armed=True))
    assert resumed.state == BoardState.ARMED and resumed.ack_seq == 3


def wait_for(condition, seconds=3.0):
    """Poll generously: the machine is shared, so no timing is asserted, only the outcome."""
    deadline = time.monotonic() + seconds
    while not condition() and time.monotonic() < deadline:
        time.sleep(0.02)
    return condition()


RUN = (0.5, -0.25, 0.0, 1.0)
CORRUPT = b"\xa5\x5a\x01\x01\x09" + bytes(13)  # a whole COMMAND frame with a wrong CRC


def test_board_on_a_pty_applies_commands_replies_and_stops_when_frames_stop():
    changes = []
    with SimulatedThrusterBoard(watchdog_s=0.2, on_commands=changes.append) as board:
        port = serial.Serial(board.path, 115200, timeout=0.05)
        try:
            for seq in range(10):  # 50 Hz for 0.2 s, like the control loop
                port.write(encode_command(seq, RUN, armed=True))
                time.sleep(0.02)
            port.write(CORRUPT)
            # Stop writing: the watchdog must zero the thrusters (generous wait, no timing).
            assert wait_for(lambda: board.commands == (0.0,) * 4)
            assert board.board.state == BoardState.WATCHDOG
            assert wait_for(lambda: board.parser.counts["crc"] == 1)
            replies = FrameParser().feed(port.read(4096))
        finally:
            port.close()
    assert changes[0] == RUN and changes[-1] == (0.0,) * 4
    assert replies and all(isinstance(r, StatusFrame) for r in replies)
    assert replies[-1].ack_seq == 9 and replies[-1].state == BoardState.ARMED


class ManualClock:
    def __init__(self):
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_board_on_a_pty_holds_while_frames_flow_by_its_own_clock():
    """With the board's clock in the test's hands, 'frames keep flowing' is exact."""
    clock = ManualClock()
    with SimulatedThrusterBoard(watchdog_s=0.2, clock=clock) as board:
        port = serial.Serial(board.path, 115200, timeout=0.05)
        try:
            for seq in range(1, 21):  # 2 s of board time at 10 Hz: never 0.2 s without a frame
                port.write(encode_command(seq, RUN, armed=True))
                assert wait_for(lambda s=seq: board.board.ack_seq == s)
                assert board.commands == RUN
                clock.t += 0.1
            clock.t += 0.15  # 0.25 s since the last frame
            assert wait_for(lambda: board.commands == (0.0,) * 4)
            assert board.board.watchdog_trips == 1
            port.write(encode_command(99, RUN, armed=False))
            assert wait_for(lambda: board.board.state == BoardState.DISARMED)
        finally:
            port.close()


def test_encode_command_needs_four_values():
    with pytest.raises(ValueError, match="4 commands"):
        encode_command(0, (0.0, 0.0), True)


# --- thruster outputs: the curve and the PX4 command ------------------------------------

CONFIG = load_config()
THRUSTER = CONFIG.vehicle.thrusters[0]  # 2.5 N forward, 2.3 N reverse
OUTPUT = CONFIG.thruster_output


@given(st.floats(-2.3, 2.5))
def test_command_curve_inverts_the_static_thrust_curve(force):
    u = force_to_command(force, THRUSTER, OUTPUT)
    assert -1.0 <= u <= 1.0
    if abs(force) < OUTPUT.min_force_n:
        assert u == 0.0
    else:
        assert abs(u) > OUTPUT.deadband  # past the ESC's dead zone: the motor really turns
        assert command_to_force(u, THRUSTER, OUTPUT) == pytest.approx(force, rel=1e-9)


def test_curve_saturates_at_each_direction_maximum():
    assert force_to_command(10.0, THRUSTER, OUTPUT) == 1.0
    assert force_to_command(-10.0, THRUSTER, OUTPUT) == -1.0
    assert command_to_force(-1.0, THRUSTER, OUTPUT) == -THRUSTER.max_reverse_n
    assert command_to_force(OUTPUT.deadband, THRUSTER, OUTPUT) == 0.0
    # Quadratic: a quarter of the maximum force needs half of the live command range.
    u = force_to_command(THRUSTER.max_forward_n / 4, THRUSTER, OUTPUT)
    assert u == pytest.approx(OUTPUT.deadband + (1 - OUTPUT.deadband) * 0.5)
    assert force_to_command(float("nan"), THRUSTER, OUTPUT) == 0.0
    assert forces_to_commands((0.0,) * 4, CONFIG.vehicle.thrusters, OUTPUT) == (0.0,) * 4


def test_px4_actuator_command_fields():
    fields = px4_actuator_command((0.5, -0.5, float("nan"), 2.0))
    assert fields["command"] == 187 and fields["confirmation"] == 0
    assert [fields[f"param{k}"] for k in range(1, 5)] == [0.5, -0.5, 0.0, 1.0]
    assert math.isnan(fields["param5"]) and math.isnan(fields["param6"])
    assert fields["param7"] == 0.0
    shifted = px4_actuator_command((0.1, 0.2, 0.3, 0.4), first_actuator=3)
    assert math.isnan(shifted["param1"]) and math.isnan(shifted["param2"])
    assert [shifted[f"param{k}"] for k in range(3, 7)] == [0.1, 0.2, 0.3, 0.4]


def test_thruster_output_config_errors_name_the_key():
    bad = {"backend": "can", "deadband": 0.9, "px4_first_actuator": 5, "x": 1}
    with pytest.raises(ConfigError) as e:
        load_config_with(thruster_output=bad)
    text = str(e.value)
    for key in ("backend", "deadband", "px4_first_actuator", "x: unknown key"):
        assert f"[thruster_output].{key}" in text
