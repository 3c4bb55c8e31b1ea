"""The virtual-world bridge (`nwps run --virtual-world`): sensors synthesised in the companion's
process from the pose the autopilot reports.

The flight runs the companion (`nwps run --virtual-world hold_near_wall`, its own process)
against the mock PX4 and the simulated vehicle in real time, with NO simulated sensors on the
simulator's side (SitlWorld(sensors=False)): the only way the companion can see the wall is
through the bridge, from the mock's HIL_STATE_QUATERNION. Tolerances are said where asserted.

The real PX4 SIH flies it in tests/test_real_px4.py (`nwps sitl px4`).
"""

from __future__ import annotations

import asyncio
import math
import re
import signal
import socket
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st
from pymavlink import mavutil
from pymavlink.quaternion import Quaternion

from companion.config import DEFAULT_CONFIG, dump_toml, load_config
from companion.link import AutopilotLink, LinkState
from companion.logger import TickLog
from sim.mocks.link import EARTH_RADIUS_M, REF_ALT_M, REF_LAT_DEG, REF_LON_DEG
from sim.mocks.px4 import MockPx4
from sim.scenario import load_scenario
from sim.sitl_command import run_sitl
from sim.summary import read_csv
from sim.virtual_world import (
    FAULTS_FILE,
    FAULTS_POLL_S,
    HIL_REQUEST_S,
    HIL_STATE_QUATERNION_ID,
    HIL_WAIT_S,
    POSE_MAX_AGE_S,
    TRUTH_MESSAGES,
    GeoAnchor,
    Pose,
    PoseSource,
    VirtualWorld,
    read_faults,
    rpy_from_quaternion,
    write_faults,
)
from sim.virtual_world import LOG_COLUMNS as VW_LOG_COLUMNS

NWPS = str(Path(sys.executable).parent / "nwps")
MAX_TILT_DEG = math.degrees(load_config().modes.max_tilt_rad)


def tilt_config(tmp_path: Path, link: dict | None = None) -> Path:
    data = tomllib.loads(DEFAULT_CONFIG.read_text())
    data["vehicle"]["propulsion"] = "tilt"
    data.setdefault("link", {}).update(link or {})
    path = tmp_path / "tilt.toml"
    path.write_text(dump_toml(data))
    return path


# --- the pose: pure conversions -------------------------------------------------------------


@given(
    st.floats(-math.pi + 1e-3, math.pi - 1e-3),
    st.floats(-1.5, 1.5),
    st.floats(-math.pi + 1e-3, math.pi - 1e-3),
)
def test_quaternion_to_euler_inverts_pymavlinks_euler_to_quaternion(roll, pitch, yaw):
    back = rpy_from_quaternion(Quaternion([roll, pitch, yaw]).q)
    wrapped = [
        math.remainder(b - a, 2 * math.pi) for a, b in zip((roll, pitch, yaw), back, strict=True)
    ]
    assert np.allclose(wrapped, 0.0, atol=1e-6)


@given(st.tuples(*[st.floats(-50.0, 50.0)] * 3), st.tuples(*[st.floats(-50.0, 50.0)] * 3))
def test_hil_lat_lon_alt_come_back_as_world_ned(start, position):
    """Encoded as the mock PX4 (and PX4 SIH) encode HIL_STATE_QUATERNION: degE7 and mm,
    truncated. One degE7 of latitude is 1.1 cm and the anchor is truncated too: two of them,
    and 2 mm in height, are the tolerance."""

    def encode(ned):
        n, e, d = ned
        lat = REF_LAT_DEG + math.degrees(n / EARTH_RADIUS_M)
        lon = REF_LON_DEG + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(REF_LAT_DEG))))
        return int(lat * 1e7), int(lon * 1e7), int((REF_ALT_M - d) * 1000)

    anchor = GeoAnchor(*encode(start), start)
    got = anchor.to_ned(*encode(position))
    assert np.allclose(got[:2], position[:2], atol=0.023)
    assert got[2] == pytest.approx(position[2], abs=0.0021)


class FakeLink:
    def __init__(self):
        self.state = LinkState()
        self.subscriptions = {}
        self.requests = []

    def subscribe_raw(self, name, callback):
        self.subscriptions[name] = callback

    def request_stream(self, message_id, rate_hz):
        self.requests.append((message_id, rate_hz))


def test_the_pose_is_the_ground_truth_asked_until_it_streams():
    link = FakeLink()
    source = PoseSource(link, start_ned=(-2.5, 0.0, -0.3))
    link.state.local_ned, link.state.local_t = (-2.0, 0.5, -1.0, 0.0, 0.0, 0.0), 10.0
    link.state.attitude, link.state.attitude_t = (0.0, 0.1, 0.2), 10.0
    assert source.pose(10.0) is None  # no truth yet: silent, not the EKF's own position
    assert link.requests == [(115, 50.0)]  # HIL_STATE_QUATERNION asked for (PX4: on request)
    assert source.pose(10.0 + HIL_REQUEST_S) is None
    assert len(link.requests) == 2  # asked again: the first request may have been lost
    hil = {"lat": 433336000, "lon": -84115000, "alt": 300, "attitude_quaternion": [1, 0, 0, 0]}
    link.subscriptions["HIL_STATE_QUATERNION"](hil, 10.6)
    truth = source.pose(10.61)
    assert truth.source == "hil" and truth.position_ned == (-2.5, 0.0, -0.3)  # the anchor
    higher = {**hil, "alt": 1300}
    link.subscriptions["HIL_STATE_QUATERNION"](higher, 10.62)
    assert source.pose(10.63).position_ned == pytest.approx((-2.5, 0.0, -1.3))
    stale = 10.62 + POSE_MAX_AGE_S + 0.01
    link.state.local_t = link.state.attitude_t = stale
    assert source.pose(stale) is None  # the truth went silent: so do the sensors
    assert source.pose(10.0 + 2 * HIL_REQUEST_S) is None
    assert len(link.requests) == 3  # and asked for again while silent


def test_an_autopilot_without_ground_truth_gives_its_local_position_after_a_wait():
    link = FakeLink()
    source = PoseSource(link, start_ned=(-2.5, 0.0, -0.3))
    link.state.local_ned = (-2.0, 0.5, -1.0, 0.0, 0.0, 0.0)
    link.state.attitude = (0.0, 0.1, 0.2)
    for t in (10.0, 10.0 + HIL_WAIT_S - 0.01):
        link.state.local_t = link.state.attitude_t = t
        assert source.pose(t) is None
    t = 10.0 + HIL_WAIT_S
    link.state.local_t = link.state.attitude_t = t
    local = source.pose(t)
    assert local.source == "local"
    assert local.position_ned == (-2.0, 0.5, -1.0) and local.attitude_rpy == (0.0, 0.1, 0.2)
    assert source.pose(t + POSE_MAX_AGE_S + 0.01) is None  # and only while it is fresh


def test_on_ardupilot_the_truth_is_sim_state_from_boot():
    """ArduPilot has no HIL_STATE_QUATERNION and no LOCAL_POSITION_NED before its EKF has a
    position (which needs these very sensors): SIM_STATE, its SITL's physics, starts them."""
    link = FakeLink()
    source = PoseSource(link, start_ned=(-2.5, 0.0, -0.3), truth=TRUTH_MESSAGES["ardupilot"])
    assert source.pose(10.0) is None
    assert link.requests == [(108, 50.0)]  # SIM_STATE
    level = {"q1": 1.0, "q2": 0.0, "q3": 0.0, "q4": 0.0, "alt": 0.3}
    first = {**level, "lat": 43.3336, "lon": -8.4115, "lat_int": 433336000, "lon_int": -84115000}
    link.subscriptions["SIM_STATE"](first, 10.01)
    assert source.pose(10.02).position_ned == (-2.5, 0.0, -0.3)  # the anchor
    yawed = math.radians(30)
    north = {**first, "lat_int": 433336000 + 90, "alt": 1.3, "q1": math.cos(yawed / 2),
             "q4": math.sin(yawed / 2)}  # fmt: skip
    link.subscriptions["SIM_STATE"](north, 10.03)
    pose = source.pose(10.04)
    assert pose.source == "hil"
    # 90e-7 deg of latitude = 1.0007 m on EARTH_RADIUS_M
    assert pose.position_ned == pytest.approx((-2.5 + 1.0007, 0.0, -1.3), abs=1e-4)
    assert pose.attitude_rpy == pytest.approx((0.0, 0.0, yawed))
    floats = {**level, "lat": 43.3336, "lon": -8.4115, "lat_int": 0, "lon_int": 0}  # older
    link.subscriptions["SIM_STATE"](floats, 10.05)
    assert source.pose(10.06).position_ned == pytest.approx((-2.5, 0.0, -0.3), abs=1e-6)


SCALARS = st.one_of(st.none(), st.booleans(), st.integers(), st.floats(), st.text(max_size=3))
HIL_FIELDS = st.dictionaries(
    st.sampled_from(["lat", "lon", "alt", "attitude_quaternion"]),
    st.one_of(SCALARS, st.lists(SCALARS, max_size=5)),
)


@given(HIL_FIELDS)
@example({"lat": 433336000, "lon": -84115000, "alt": 300, "attitude_quaternion": [1, 0, 0, 0]})
@example({"lat": 433336000, "lon": -84115000, "alt": 300, "attitude_quaternion": [0, 0, 0, 0]})
def test_corrupt_hil_messages_are_dropped_and_counted(fields):
    link = FakeLink()
    source = PoseSource(link, start_ned=(-2.5, 0.0, -0.3))
    link.subscriptions["HIL_STATE_QUATERNION"](fields, 1.0)
    pose = source.pose(1.0)  # never raises: a pose from sound fields, or none and a count
    assert (pose is None) == (source.dropped == 1)
    if pose is not None:
        assert all(math.isfinite(v) for v in (*pose.position_ned, *pose.attitude_rpy))


def test_the_bridge_reads_which_sensors_to_silence(tmp_path):
    assert read_faults(tmp_path / FAULTS_FILE) == frozenset()  # no file: every sensor on
    write_faults(tmp_path, ["uwb_outage", "lidar_dead"])
    assert read_faults(tmp_path / FAULTS_FILE) == {"uwb_outage", "lidar_dead"}
    (tmp_path / FAULTS_FILE).write_text("uwb_outage\nnot_a_fault\n")
    assert read_faults(tmp_path / FAULTS_FILE) == {"uwb_outage"}
    with pytest.raises(ValueError, match="not_a_fault"):
        write_faults(tmp_path, ["not_a_fault"])


class CountingRig:
    """The sensor rig's emits, counted (the bridge's thread calls them)."""

    uwb_period_s = 0.04

    def __init__(self):
        self.lidar_frames = self.uwb_fixes = self.uwb_failures = 0

    def emit_lidars(self, position, attitude):
        self.lidar_frames += 1

    def emit_uwb(self, position, attitude, now, outage=False):
        if outage:
            self.uwb_failures += 1
        else:
            self.uwb_fixes += 1

    def close(self):
        pass


class StillPose:
    def pose(self, now):
        return Pose((-1.0, 0.0, -1.5), (0.0, 0.0, 0.0), "hil")


def test_silenced_sensors_stop_and_the_others_go_on(tmp_path):
    config = load_config(tilt_config(tmp_path))
    world = VirtualWorld(load_scenario("hold_near_wall", config), config)
    real = world.rig
    real.close()
    world.rig, world.source, world._faults_path = CountingRig(), StillPose(), tmp_path / FAULTS_FILE
    world.rig.wall = real.wall
    world._log = TickLog(tmp_path / "virtual_world.csv", VW_LOG_COLUMNS)
    thread = threading.Thread(target=world._run, daemon=True)
    thread.start()
    try:
        counts = []
        for kinds in ([], ["uwb_outage"], ["uwb_outage", "lidar_dead"]):
            write_faults(tmp_path, kinds)
            time.sleep(FAULTS_POLL_S + 0.05)  # read within one poll
            rig = world.rig
            before = (rig.lidar_frames, rig.uwb_fixes, rig.uwb_failures)
            time.sleep(0.3)
            after = (rig.lidar_frames, rig.uwb_fixes, rig.uwb_failures)
            counts.append(tuple(a - b for a, b in zip(after, before, strict=True)))
    finally:
        world._stop.set()
        thread.join(1.0)
        world._log.close()
    (lidar_on, uwb_on, failed_on), (lidar_1, uwb_1, failed_1), (lidar_2, uwb_2, _) = counts
    assert lidar_on > 10 and uwb_on > 2 and failed_on == 0  # 0.3 s at 100 Hz and 25 Hz
    # The UWB alone silenced: its positioning fails (the Pozyx would otherwise go on
    # answering its last solution, a frozen fix the estimator takes as fresh).
    assert lidar_1 > 10 and uwb_1 == 0 and failed_1 > 2
    assert lidar_2 == 0 and uwb_2 == 0


@pytest.mark.sitl
def test_hil_is_asked_for_when_the_autopilot_does_not_stream_it():
    """PX4 streams HIL_STATE_QUATERNION only on request: the mock with that stream turned off
    (SET_MESSAGE_INTERVAL -1, from a ground station) must be asked for it over the link."""
    mock = MockPx4(vehicle_step=None, listen_port=0)
    stop = threading.Event()
    thread = threading.Thread(target=mock.run_realtime, args=(stop,), daemon=True)
    thread.start()
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{mock.port}", source_system=255)
    off = [HIL_STATE_QUATERNION_ID, -1, 0, 0, 0, 0, 0]
    gcs.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, *off)

    async def first_hil_pose():
        link = AutopilotLink(f"udpout://127.0.0.1:{mock.port}")
        source = PoseSource(link, start_ned=(-2.5, 0.0, -0.3))
        await link.connect(10.0)
        try:
            for _ in range(100):
                pose = source.pose(time.monotonic())
                if pose is not None:
                    return pose
                await asyncio.sleep(0.05)
        finally:
            await link.close()

    try:
        pose = asyncio.run(first_hil_pose())
    finally:
        stop.set()
        thread.join(timeout=2.0)
        gcs.close()
        mock.close()
    # turned off by the ground station before the bridge connected, streaming again after
    assert math.isfinite(mock._stream_period["HIL_STATE_QUATERNION"])
    assert pose is not None and pose.source == "hil"
    assert pose.position_ned == (-2.5, 0.0, -0.3)  # the first sample is the scenario's start


# --- the command line -------------------------------------------------------------------------


@pytest.mark.parametrize(
    "command",
    [["run", "--virtual-world", "hold_near_wall"], ["sim", "hold_near_wall", "--virtual-world"]],
)
def test_thruster_propulsion_is_refused_in_one_line(tmp_path, command):
    out = ["--log-dir" if command[0] == "run" else "--out", str(tmp_path)]
    done = subprocess.run([NWPS, *command, *out], capture_output=True, text=True, timeout=30)
    assert done.returncode == 2
    assert done.stderr.count("\n") == 1 and 'propulsion = "tilt"' in done.stderr


# --- a flight against the mock PX4 ------------------------------------------------------------


def interpolate(t, source_t, values):
    return np.interp(t, source_t, values, left=np.nan, right=np.nan)


@pytest.mark.sitl
def test_flies_the_mock_px4_from_its_reported_pose(tmp_path):
    summary = run_sitl(
        "hold_near_wall", tmp_path, config_path=tilt_config(tmp_path), virtual_world=True
    )
    out = (tmp_path / "companion.out").read_text()
    assert summary["companion_exit_code"] == 0, out
    hil, local = map(
        int, re.search(r"(\d+) LIDAR frames from HIL.*, (\d+) from LOCAL", out).groups()
    )
    assert local == 0 and hil > 1000  # a 15 s flight at 100 Hz, all of it from the truth

    # The bridge's pose against the simulator's truth: HIL positions are whole degE7 (1.1 cm,
    # the anchor's and the sample's: 2.2 cm) and up to 20 ms old (50 Hz) at up to 0.5 m/s
    # (1 cm): 3.5 cm bounds them.
    truth = read_csv(tmp_path / "truth.csv")
    bridge = read_csv(tmp_path / "companion" / "virtual_world.csv")
    truth_distance = interpolate(bridge["t_mono"], truth["t_mono"], truth["wall_distance_m"])
    seen = np.isfinite(truth_distance)
    assert seen.sum() > 500
    assert np.max(np.abs(bridge["wall_distance_m"][seen] - truth_distance[seen])) < 0.035

    # The companion's logged estimate follows the truth as with the simulator's own sensors:
    # p95 within issue 2's 3 cm approach target (TFMini sigma 2 cm per beam, four beams fused).
    assert summary["wall_distance_error_nwps_m"]["p95"] <= 0.03
    assert summary["wall_distance_error_nwps_m"]["samples"] > 300
    assert summary["modes"][:2] == ["manual", "auto_horizontal"]
    hold = truth["t"] >= 10.0  # hold_near_wall holds 1.5 m from the wall from about 8 s
    assert {m for m, keep in zip(truth["mode"], hold, strict=True) if keep} == {"OFFBOARD"}
    assert summary["hold_distance_error_m"]["rms"] <= 0.05  # as the tilt SITL test
    assert 0.2 < summary["max_tilt_deg"] <= MAX_TILT_DEG + 0.5  # it holds by tilting, bounded
    commands = np.column_stack([truth[f"u{i}"] for i in range(1, 5)])
    assert np.max(np.abs(commands[truth["t"] >= 0])) < 1e-9  # no thrusters are driven


# --- as a user flies a SITL: autopilot, `nwps run --virtual-world`, `nwps pilot` -----------------


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def fly_beside(tmp_path: Path, url: str, gcs_url: str, scenario: str = "hold_near_wall"):
    """The companion with the bridge on ``url``; once its estimate is healthy (so vision
    reaches the autopilot, which arms only with a position), `nwps pilot`'s ``play`` flies the
    scenario over ``gcs_url``. Returns the bridge's pose log and the companion's ticks."""
    logs = tmp_path / "companion"
    config = tilt_config(tmp_path, {"url": url, "connect_timeout_s": 30.0})
    command = [NWPS, "run", "--config", str(config), "--virtual-world", scenario]
    with open(tmp_path / "companion.out", "w") as out:
        companion = subprocess.Popen(command + ["--log-dir", str(logs)], stdout=out, stderr=out)
        try:
            wait_for_healthy(logs / "ticks.csv", companion)
            pilot = subprocess.run(
                [NWPS, "pilot", scenario, "--url", gcs_url],
                capture_output=True, text=True, timeout=120, check=False,
            )  # fmt: skip
            assert pilot.returncode == 0, pilot.stderr
            assert "disarmed" in pilot.stdout  # it landed and PX4 disarmed
        finally:
            companion.send_signal(signal.SIGINT)
            companion.wait(timeout=15)
    assert companion.returncode == 0, (tmp_path / "companion.out").read_text()
    return read_csv(logs / "virtual_world.csv"), read_csv(logs / "ticks.csv")


def wait_for_healthy(ticks: Path, companion: subprocess.Popen, timeout_s: float = 30.0) -> None:
    """Half a second of healthy ticks (the last row may be half written: it is left out)."""
    deadline = time.monotonic() + timeout_s
    while not ticks.exists() or not all(h in (1, "1") for h in read_csv(ticks)["healthy"][-26:-1]):
        assert companion.poll() is None and time.monotonic() < deadline, "never healthy"
        time.sleep(0.2)


def assert_flew_the_virtual_wall(bridge: dict, ticks: dict) -> None:
    assert len(bridge["source"]) > 500 and set(bridge["source"]) == {"hil"}  # ground truth
    truth = interpolate(ticks["t"], bridge["t_mono"], bridge["wall_distance_m"])  # one clock
    estimate = ticks["wall_distance_m"]
    ok = np.isfinite(truth) & np.isfinite(estimate)
    assert ok.sum() > 300
    # The companion against the pose the bridge fed it (the autopilot's truth): issue 2's 3 cm
    # approach target, as in the flight above.
    assert np.percentile(np.abs(estimate[ok] - truth[ok]), 95) <= 0.03
    assert "auto_horizontal" in set(ticks["mode"]) and "OFFBOARD" in set(ticks["px4_mode"])


@pytest.mark.sitl
def test_a_user_flies_the_mock_px4_over_the_network_with_nwps_pilot(tmp_path):
    """The PX4 SIH procedure of docs/virtual_world.md with the mock PX4 in PX4's place: it
    sends to the companion's port as PX4 sends to 14540, and gets the RC as overrides."""
    port, companion_port = free_udp_port(), free_udp_port()
    mock = subprocess.Popen(
        [NWPS, "mock-autopilot", "--port", str(port), "--companion-port", str(companion_port)]
        + ["--config", str(tilt_config(tmp_path))],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        bridge, ticks = fly_beside(
            tmp_path, f"udpin://0.0.0.0:{companion_port}", f"udpout:127.0.0.1:{port}"
        )
    finally:
        mock.send_signal(signal.SIGINT)
        mock.wait(timeout=10)
    assert_flew_the_virtual_wall(bridge, ticks)
