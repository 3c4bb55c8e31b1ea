"""`python -m bench.px4_attitude_steps --out DIR`: identify the real PX4's attitude response.

Starts the real PX4 v1.16 SIH (``../shared/sitl``, INSTANCE 5 by default) with its default
parameters (SIH's simulated GNSS on, so it arms and flies without the project's vision), takes
off (NAV_TAKEOFF with NaN position and altitude: here, to MIS_TAKEOFF_ALT), enters OFFBOARD
through the companion's own link (companion.link.AutopilotLink: MAVSDK's set_attitude, the
SET_ATTITUDE_TARGET the companion sends) and flies ``PROGRAM``: roll and pitch steps of 2, 5
and 8 deg, a yaw step and holds, and open-loop thrust steps, the height held between them by
the companion's own altitude loop (flight_modes.altitude). It records every setpoint sent and
the truth that followed (HIL_STATE_QUATERNION, asked for until it streams), PX4's ATTITUDE and
its ATTITUDE_TARGET (the setpoint as PX4 took it), then fits per axis a dead time + second
order (sim.attitude_response) and thrust -> climb rate as a dead time + lag + integrator.

The same program is then flown against the mock PX4 (sim.mocks.px4.MockPx4 flying
sim.physics.vehicle.VehicleSim) over MAVLink in simulated time, and fitted the same way.
DIR gets px4_attitude_steps.json (figures, both), the recordings (*.csv) and a PNG.
``--mock-only`` skips the real firmware.
"""

from __future__ import annotations

import argparse
import asyncio
import csv
import dataclasses
import json
import math
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from flight_modes.altitude import AltitudeConfig, start_altitude, step_altitude
from sensors.geometry import GRAVITY_MPS2, wrap_angle
from sim.attitude_response import ResponseFit, fit_integrating, fit_second_order, simulate

mav = mavutil.mavlink
TICK_S = 0.02  # the companion's 50 Hz control tick
INSTANCE = 5
HIL_STATE_QUATERNION, ATTITUDE, ATTITUDE_TARGET, LOCAL_POSITION_NED = 115, 30, 83, 32
HIGHRES_IMU = 105  # the companion's accelerometer (companion/link.py), at its 50 Hz
STREAM_RATES_HZ = {HIL_STATE_QUATERNION: 100.0, ATTITUDE: 100.0, ATTITUDE_TARGET: 50.0,
                   LOCAL_POSITION_NED: 50.0, HIGHRES_IMU: 50.0}  # fmt: skip
AUTO_LOITER = (4, 3)
TAKEOFF_DONE_M = 2.0  # PX4's MIS_TAKEOFF_ALT is 2.5 m: Loiter above this is the take-off done


@dataclass(frozen=True)
class Segment:
    """duration_s of a constant setpoint: roll, pitch (deg), yaw (deg from the start heading),
    thrust above hover (0..1 units; then open loop: the altitude hold is off)."""

    duration_s: float
    roll_deg: float = 0.0
    pitch_deg: float = 0.0
    yaw_deg: float = 0.0
    thrust: float | None = None


def step_program(amplitudes_deg=(2.0, 5.0, 8.0), hold_s: float = 0.8) -> list[Segment]:
    """Level 2 s; per axis and amplitude a doublet 0 -> +A -> 0 -> -A -> 0 (the velocity it
    gains is taken back); a 10 deg yaw step and back; thrust +-0.04 open loop; level 1.5 s."""
    program = [Segment(2.0)]
    for axis in ("roll_deg", "pitch_deg"):
        for a in amplitudes_deg:
            for value in (a, 0.0, -a, 0.0):
                program.append(Segment(hold_s, **{axis: value}))
    program += [Segment(2.0, yaw_deg=10.0), Segment(2.5)]
    program += [Segment(0.5, thrust=0.04), Segment(0.5, thrust=-0.04), Segment(0.5, thrust=0.0)]
    program += [Segment(1.5)]
    return program


def segment_at(program: list[Segment], t: float) -> Segment | None:
    """The segment flown t s after the program's start; None once it has ended."""
    for segment in program:
        if t < segment.duration_s:
            return segment
        t -= segment.duration_s
    return None


HEADERS = {
    "setpoints": "t,roll,pitch,yaw,thrust,open_loop",
    "truth": "t,roll,pitch,yaw,height",
    "attitude": "t,roll,pitch,yaw",
    "target": "t,roll,pitch,yaw,thrust",
    "local": "t,x,y,z,vx,vy,vz",
    "imu": "t,xacc,yacc,zacc",
}


@dataclass
class Recording:
    """Time series on one clock (s): setpoints sent, truth, ATTITUDE, ATTITUDE_TARGET.
    Angles rad (FRD w.r.t. NED), climb m/s (up)."""

    setpoints: list[tuple] = field(default_factory=list)  # t, roll, pitch, yaw, thrust, open
    truth: list[tuple] = field(default_factory=list)  # t, roll, pitch, yaw, height (up)
    local: list[tuple] = field(default_factory=list)  # t, x, y, z, vx, vy, vz: the EKF's NED
    attitude: list[tuple] = field(default_factory=list)  # t, roll, pitch, yaw
    target: list[tuple] = field(default_factory=list)  # t, roll, pitch, yaw, thrust
    imu: list[tuple] = field(default_factory=list)  # t, specific force body FRD (m/s^2)
    hover_thrust: float = math.nan
    start_t: float = math.nan  # the program's start
    notes: list[str] = field(default_factory=list)

    def arrays(self, name: str) -> np.ndarray:
        return np.array(getattr(self, name), float).reshape(-1, len(HEADERS[name].split(",")))

    def write_csv(self, out: Path, prefix: str) -> None:
        for name, header in HEADERS.items():
            with open(out / f"{prefix}_{name}.csv", "w", newline="") as f:
                w = csv.writer(f)
                w.writerow(header.split(","))
                w.writerows(getattr(self, name))


def rpy(q) -> tuple[float, float, float]:
    w, x, y, z = q
    return (
        math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y)),
        math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x)))),
        math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z)),
    )


def setpoint_for(segment: Segment, yaw0: float, hover: float, altitude_thrust: float):
    """(roll, pitch, yaw rad, thrust, open loop) for a segment: the altitude loop's thrust
    tilt-compensated, or hover + the segment's open-loop thrust."""
    roll, pitch = math.radians(segment.roll_deg), math.radians(segment.pitch_deg)
    yaw = yaw0 + math.radians(segment.yaw_deg)
    if segment.thrust is not None:
        return roll, pitch, yaw, hover + segment.thrust, True
    return roll, pitch, yaw, altitude_thrust / (math.cos(roll) * math.cos(pitch)), False


# --- the real PX4 -------------------------------------------------------------------------


def fly_real_px4(program, rundir: Path, instance: int, sitl_dir: Path | None, log) -> Recording:
    from sim.firmware.launch import default_sitl_dir, px4

    firmware = px4(sitl_dir or default_sitl_dir(), rundir, instance=instance)
    firmware.start()
    log(f"PX4 SIH up (pid {firmware.pid}, instance {instance})")
    try:
        return asyncio.run(_fly_real(program, firmware, log))
    finally:
        firmware.stop()


async def _fly_real(program, firmware, log) -> Recording:
    from companion.link import PX4_DEFAULT, AutopilotLink
    from sim.firmware.gcs import Gcs

    rec = Recording()
    gcs = Gcs(firmware.gcs_url, bytewise_params=True, target_system=firmware.instance + 1)
    local: dict = {}

    # Arrival times (this clock) for every stream: SIH leaves HIL_STATE_QUATERNION.time_usec
    # constant, and PX4's own stamps drift against the host's clock when the host is loaded.
    def on_hil(m, t):
        rec.truth.append((t, *rpy(m.attitude_quaternion), m.alt / 1000.0))

    def on_att(m, t):
        rec.attitude.append((t, m.roll, m.pitch, m.yaw))

    def on_target(m, t):
        rec.target.append((t, *rpy(m.q), m.thrust))

    def on_local(m, t):
        local.update(height=-m.z, climb=-m.vz, t=t)
        rec.local.append((t, m.x, m.y, m.z, m.vx, m.vy, m.vz))

    gcs.listen("HIL_STATE_QUATERNION", on_hil)
    gcs.listen("ATTITUDE", on_att)
    gcs.listen("ATTITUDE_TARGET", on_target)
    gcs.listen("LOCAL_POSITION_NED", on_local)
    gcs.listen("HIGHRES_IMU", lambda m, t: rec.imu.append((t, m.xacc, m.yacc, m.zacc)))
    settings = dataclasses.replace(PX4_DEFAULT, autopilot_system_id=firmware.instance + 1)
    link = AutopilotLink(firmware.companion_url, settings=settings)
    try:
        gcs.wait_for(lambda: gcs.newest("HEARTBEAT") is not None, 20, "PX4 heartbeat")
        _request_streams(gcs)
        await _arm_and_take_off(gcs, log)
        rec.hover_thrust = _hover_thrust(rec)
        log(f"hovering in Loiter, hover thrust {rec.hover_thrust:.3f}")
        await link.connect(timeout_s=15)
        await _fly_program(program, rec, link, gcs, local, log)
    finally:
        await link.close()
        gcs.close()
    return rec


def _request_streams(gcs) -> None:
    """SET_MESSAGE_INTERVAL for every stream, again until each streams (a request sent before
    the link is up is lost)."""
    names = {i: mav.mavlink_map[i].msgname for i in STREAM_RATES_HZ}
    deadline = time.monotonic() + 20
    while time.monotonic() < deadline:
        missing = [i for i, n in names.items() if gcs.newest(n, max_age_s=0.5) is None]
        if not missing:
            return
        for message_id in missing:
            gcs.request_interval(message_id, STREAM_RATES_HZ[message_id])
        time.sleep(0.5)
    raise RuntimeError(f"streams not coming: {missing}")


def _mode(gcs) -> tuple[int, int]:
    hb = gcs.newest("HEARTBEAT")
    return (hb.custom_mode >> 16) & 0xFF, (hb.custom_mode >> 24) & 0xFF


def _height(gcs) -> float:
    local = gcs.newest("LOCAL_POSITION_NED")
    return -local.z if local is not None else math.nan


def _armed(gcs) -> bool:
    hb = gcs.newest("HEARTBEAT")
    return bool(hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED)


async def _arm_and_take_off(gcs, log) -> None:
    """Arm (again until PX4's checks pass: GNSS and EKF settle) and NAV_TAKEOFF here to
    MIS_TAKEOFF_ALT; return once PX4 hovers in Loiter at that height."""
    deadline = time.monotonic() + 60
    while not _armed(gcs):
        if time.monotonic() > deadline:
            raise RuntimeError(
                "PX4 never armed: " + "; ".join(t for _, _, t in gcs.statustexts[-3:])
            )
        gcs.command(mav.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        await asyncio.sleep(1.0)
    log("armed")
    nan = math.nan
    result = gcs.command(mav.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, nan)
    if result != mav.MAV_RESULT_ACCEPTED:
        raise RuntimeError(f"NAV_TAKEOFF refused ({result})")
    deadline = time.monotonic() + 40
    while not (_mode(gcs) == AUTO_LOITER and _height(gcs) > TAKEOFF_DONE_M):
        if time.monotonic() > deadline:
            raise RuntimeError(f"take-off never ended in Loiter (height {_height(gcs):.2f} m)")
        await asyncio.sleep(0.2)
    await asyncio.sleep(1.2)  # Loiter settles; its thrust over the last second is the hover's


def _hover_thrust(rec: Recording) -> float:
    target = np.array(rec.target[-50:], float)
    return float(np.median(target[:, 4]))


async def _fly_program(program, rec: Recording, link, gcs, local, log) -> None:
    """Stream setpoints at 50 Hz (the companion's tick), OFFBOARD after 1 s, then the program;
    the height held by flight_modes.altitude outside the open-loop thrust segments."""
    yaw0 = gcs.newest("ATTITUDE").yaw
    altitude_config = AltitudeConfig(hover_thrust=rec.hover_thrust)
    altitude = start_altitude(time.monotonic(), local["height"])
    start = time.monotonic()
    next_tick = start
    offboard_t = start + 1.0
    entered = False
    while True:
        now = time.monotonic()
        altitude, thrust = step_altitude(
            altitude_config, altitude, now, local["height"], local["climb"], 0.0
        )
        if not entered and now >= offboard_t:
            await link.start_offboard()
            entered, rec.start_t = True, time.monotonic() + 0.5  # settled in it
            log("OFFBOARD")
        segment = Segment(1.0) if not entered or now < rec.start_t else None
        if segment is None:
            segment = segment_at(program, now - rec.start_t)
            if segment is None:
                break
        roll, pitch, yaw, thrust, open_loop = setpoint_for(segment, yaw0, rec.hover_thrust, thrust)
        link.send_attitude_setpoint(roll, pitch, yaw, thrust)
        rec.setpoints.append((time.monotonic(), roll, pitch, yaw, thrust, float(open_loop)))
        if entered and _mode(gcs) != (6, 0) and now > offboard_t + 2:
            raise RuntimeError(f"PX4 left OFFBOARD: {gcs.statustexts[-3:]}")
        next_tick += TICK_S
        await asyncio.sleep(max(0.0, next_tick - time.monotonic()))
    log("program flown")


# --- the mock PX4 -------------------------------------------------------------------------


def fly_mock_px4(program, config_path=None, hover_height_m: float = 2.5) -> Recording:
    """The program against MockPx4 over MAVLink on loopback, in simulated time: the mock
    armed in Stabilized at hover_height_m (hovering), OFFBOARD after a second of setpoints, each
    SET_ATTITUDE_TARGET (type_mask 7, as MAVSDK sends it) read by the mock's tick."""
    from companion.config import load_config
    from sim.mocks.attitude_error import PX4_SIH_ATTITUDE_ERROR
    from sim.mocks.link import euler_to_quaternion
    from sim.mocks.px4 import for_vehicle
    from sim.mocks.px4_modes import Px4Mode
    from sim.physics.vehicle import VehicleSim
    from sim.physics.world import World

    config = load_config(config_path)
    vehicle = VehicleSim(config.vehicle, World(()), seed=0,
                         initial_position_ned=(0.0, 0.0, -hover_height_m))  # fmt: skip
    mock = for_vehicle(vehicle, listen_port=0, initial_mode=Px4Mode.STABILIZED,
                       attitude_error=PX4_SIH_ATTITUDE_ERROR)  # fmt: skip
    sender = mavutil.mavlink_connection(f"udpout:127.0.0.1:{mock.port}", source_system=1,
                                        source_component=195)  # fmt: skip
    rec = Recording(hover_thrust=float(mock.params["MPC_THR_HOVER"]))
    altitude_config = AltitudeConfig(hover_thrust=rec.hover_thrust)
    t, altitude = 0.0, start_altitude(0.0, hover_height_m)
    sample_every = 0.01  # HIL_STATE_QUATERNION's 100 Hz
    next_sample = 0.0
    rec.start_t = 2.0
    try:
        while True:
            truth = mock.truth
            height, climb = -truth.position_ned[2], -truth.velocity_ned[2]
            altitude, thrust = step_altitude(altitude_config, altitude, t, height, climb, 0.0)
            segment = Segment(1.0) if t < rec.start_t else segment_at(program, t - rec.start_t)
            if segment is None:
                break
            roll, pitch, yaw, thrust, open_loop = setpoint_for(segment, 0.0, rec.hover_thrust,
                                                               thrust)  # fmt: skip
            q = euler_to_quaternion(roll, pitch, yaw)
            sender.mav.set_attitude_target_send(int(t * 1e3), 1, 1, 7, q, 0, 0, 0, thrust)
            rec.setpoints.append((t, roll, pitch, yaw, thrust, float(open_loop)))
            if not mock.armed:  # Stabilized, sticks centred: it hovers until OFFBOARD
                sender.mav.command_long_send(1, 1, mav.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1,
                                             21196, 0, 0, 0, 0, 0)  # fmt: skip
            if t >= 1.2 and mock.mode != Px4Mode.OFFBOARD:
                sender.mav.command_long_send(1, 1, mav.MAV_CMD_DO_SET_MODE, 0, 1, 6, 0, 0, 0, 0, 0)
            mock.wait(0.05)  # the datagrams are on their way over loopback
            end = t + TICK_S
            while t < end - 1e-9:
                t = min(end, next_sample)
                mock.tick(t)
                if t >= next_sample - 1e-9:
                    s = mock.truth
                    rec.truth.append((t, *s.attitude_rpy, -s.position_ned[2]))
                    rec.attitude.append((t, *mock.attitude_estimate))
                    rec.local.append((t, *s.position_ned, *s.velocity_ned))
                    next_sample += sample_every
    finally:
        sender.close()
        mock.close()
    return rec


# --- analysis -----------------------------------------------------------------------------

AXES = {"roll": 1, "pitch": 2, "yaw": 3}


def identify(rec: Recording, program) -> dict:
    """The figures of one recording: per axis (roll, pitch, yaw) a second-order fit of the
    truth to the setpoints sent; thrust -> climb; yaw drift; what PX4 took (ATTITUDE_TARGET)."""
    sp, truth = rec.arrays("setpoints"), rec.arrays("truth")
    estimate = rec.arrays("attitude")
    out: dict = {"hover_thrust": rec.hover_thrust, "axes": {}, "axes_estimate": {}}
    windows = _windows(program, rec.start_t)
    for axis, col in AXES.items():
        if axis not in windows:
            continue
        t0, t1 = windows[axis]
        fit = _fit_window(sp[:, 0], sp[:, col], truth[:, 0], truth[:, col], t0, t1, axis == "yaw")
        out["axes"][axis] = fit.figures()
        fit = _fit_window(sp[:, 0], sp[:, col], estimate[:, 0], estimate[:, col], t0, t1,
                          axis == "yaw")  # fmt: skip
        out["axes_estimate"][axis] = fit.figures()
    out["estimate_error"] = _estimate_error(truth, estimate, rec.start_t)
    out["lateral_accel_check"] = _lateral_check(truth, estimate, rec.arrays("local"), rec.start_t)
    if "thrust" in windows:
        climb_fit = _fit_climb(sp, rec.arrays("local"), *windows["thrust"])
        out["thrust_to_climb"] = climb_fit.figures() | {
            "accel_per_thrust_mps2": climb_fit.gain,
            "accel_per_thrust_over_hover_g": climb_fit.gain * rec.hover_thrust / GRAVITY_MPS2,
        }
    if "yaw" in windows:
        out["yaw_hold"] = _yaw_hold(sp, truth, rec.start_t, windows["yaw"][0])
    out["tilt_tracking"] = _tilt_tracking(sp, truth, windows)
    if rec.imu:
        out["accelerometer_noise_mps2"] = _accel_noise(rec.arrays("imu"), rec.start_t)
    if rec.target and "roll" in windows:
        out["px4_setpoint_delay_s"] = _target_delay(sp, rec.arrays("target"), windows["roll"])
    return out


def _accel_noise(imu: np.ndarray, start_t: float) -> dict:
    """The white noise of the companion's accelerometer stream per body axis (m/s^2, 1
    sigma per message): the spread of differences between consecutive messages / sqrt 2,
    over the program (the flight's own accelerations change little in 20 ms)."""
    flown = imu[imu[:, 0] >= start_t, 1:4]
    sigma = np.std(np.diff(flown, axis=0), axis=0) / math.sqrt(2.0)
    return {"x": float(sigma[0]), "y": float(sigma[1]), "z": float(sigma[2]),
            "period_s": float(np.median(np.diff(imu[:, 0])))}  # fmt: skip


def _windows(program, start_t: float) -> dict:
    """(start, end) on the recording's clock of each test in the program: roll, pitch, yaw,
    thrust. A test runs from its first segment to the next test's (level segments belong to
    the test before them), and starts 0.5 s early (settled on the level setpoint before)."""
    t, spans, current = start_t, {}, None
    for segment in program:
        kind = ("thrust" if segment.thrust is not None else "yaw" if segment.yaw_deg else
                "roll" if segment.roll_deg else "pitch" if segment.pitch_deg else None)  # fmt: skip
        current = kind or current
        if current:
            first, _ = spans.get(current, (t, t))
            spans[current] = (first, t + segment.duration_s)
        t += segment.duration_s
    return {k: (a - 0.5, b) for k, (a, b) in spans.items()}


def _fit_window(t_sp, u_sp, t_y, y, t0, t1, unwrap: bool) -> ResponseFit:
    s = (t_sp >= t0) & (t_sp <= t1)
    m = (t_y >= t0 + 0.1) & (t_y <= t1)
    u, yy = u_sp[s], y[m]
    if unwrap:  # yaw: continuous around the first setpoint
        u = u[0] + np.angle(np.exp(1j * (u - u[0])))
        yy = u[0] + np.angle(np.exp(1j * (yy - u[0])))
    return fit_second_order(t_sp[s], u, t_y[m], yy)


def _fit_climb(sp, local, t0, t1) -> ResponseFit:
    """Thrust's vertical part -> climb rate (the autopilot's EKF velocity, up)."""
    s = (sp[:, 0] >= t0) & (sp[:, 0] <= t1)
    m = (local[:, 0] >= t0) & (local[:, 0] <= t1)
    vertical = sp[s, 4] * np.cos(sp[s, 1]) * np.cos(sp[s, 2])
    return fit_integrating(sp[s, 0], vertical, local[m, 0], -local[m, 6])


def _estimate_error(truth, estimate, start_t) -> dict:
    """The autopilot's attitude (ATTITUDE: its EKF, what it controls) minus the truth, deg,
    over the program: what a setpoint held on the estimate leaves as a true attitude error."""
    m = truth[:, 0] >= start_t
    out = {}
    for axis, col in AXES.items():
        est = np.interp(truth[m, 0], estimate[:, 0], np.unwrap(estimate[:, col]))
        error = np.degrees(wrap_angle(est - truth[m, col]))
        out[axis] = {"mean_deg": float(np.mean(error)), "std_deg": float(np.std(error)),
                     "max_abs_deg": float(np.max(np.abs(error)))}  # fmt: skip
    return out


def _lateral_check(truth, estimate, local, start_t) -> dict:
    """Which attitude explains the horizontal acceleration (the EKF's GNSS-aided velocity,
    differentiated over 0.2 s, in the heading frame): the truth's or the estimate's? RMS of
    a - g tan(tilt) (m/s^2) for each; the smaller one is the attitude the vehicle had."""
    m = local[:, 0] >= start_t
    t = local[m, 0]
    grid = np.arange(t[0] + 0.2, t[-1] - 0.2, 0.05)
    vn, ve = (np.interp(grid, t, local[m, i]) for i in (4, 5))
    an, ae = np.gradient(vn, grid), np.gradient(ve, grid)
    out = {}
    for name, att in (("truth", truth), ("estimate", estimate)):
        roll, pitch = (np.interp(grid, att[:, 0], att[:, i]) for i in (1, 2))
        yaw = np.interp(grid, att[:, 0], np.unwrap(att[:, 3]))
        forward = an * np.cos(yaw) + ae * np.sin(yaw)
        right = -an * np.sin(yaw) + ae * np.cos(yaw)
        g = GRAVITY_MPS2
        residual = np.hypot(forward + g * np.tan(pitch), right - g * np.tan(roll) / np.cos(pitch))
        out[f"rms_residual_{name}_mps2"] = float(np.sqrt(np.mean(residual**2)))
    return out


def _yaw_hold(sp, truth, start_t, yaw_test_t) -> dict:
    """The truth's yaw minus the yaw setpoint through the roll and pitch steps (before the yaw
    test): does PX4 hold the yaw that SET_ATTITUDE_TARGET's quaternion carries?"""
    m = (truth[:, 0] >= start_t) & (truth[:, 0] < yaw_test_t)
    wanted = np.interp(truth[m, 0], sp[:, 0], np.unwrap(sp[:, 3]))
    error = np.degrees(np.angle(np.exp(1j * (truth[m, 3] - wanted))))
    return {
        "yaw_error_mean_deg": float(np.mean(error)),
        "yaw_error_max_abs_deg": float(np.max(np.abs(error))),
        "yaw_error_end_deg": float(error[-1]),
        "duration_s": float(yaw_test_t - start_t),
    }


def _tilt_tracking(sp, truth, windows) -> dict:
    """Steady-state roll and pitch error (deg): the last 0.2 s of each 0.8 s step."""
    out = {}
    for axis in ("roll", "pitch"):
        col = AXES[axis]
        t0, t1 = windows[axis]
        times = sp[(sp[:, 0] >= t0) & (sp[:, 0] <= t1), 0]
        values = np.interp(truth[:, 0], sp[:, 0], sp[:, col])
        errors = []
        for t in times[::40]:  # one per 0.8 s segment (40 ticks)
            m = (truth[:, 0] > t + 0.6) & (truth[:, 0] < t + 0.79)
            if m.any():
                errors.append(float(np.mean(np.degrees(truth[m, col] - values[m]))))
        out[f"{axis}_steady_error_deg_max_abs"] = max(map(abs, errors), default=math.nan)
    return out


def _target_delay(sp, target, window) -> float:
    """Median time from a roll step sent to PX4's ATTITUDE_TARGET showing it (s)."""
    t0, t1 = window
    steps = np.flatnonzero(np.abs(np.diff(sp[:, 1])) > math.radians(1))
    delays = []
    for i in steps:
        t, value = sp[i + 1, 0], sp[i + 1, 1]
        after = target[(target[:, 0] >= t - 0.05) & (np.abs(target[:, 1] - value) < 1e-3)]
        if t0 <= t <= t1 and len(after):
            delays.append(after[0, 0] - t)
    return float(np.median(delays)) if delays else math.nan


def model_residual(fit_figures: dict, rec: Recording, program, axis: str,
                   series: str = "attitude") -> float:  # fmt: skip
    """RMS (rad) of a fitted model flown on another recording's setpoints, against that
    recording's ``series`` ("attitude": the autopilot's estimate, or "truth"), over the axis's
    test window; its mean (a trim, not dynamics) taken out."""
    sp, measured = rec.arrays("setpoints"), rec.arrays(series)
    col = AXES[axis]
    t0, t1 = _windows(program, rec.start_t)[axis]
    s = (sp[:, 0] >= t0) & (sp[:, 0] <= t1)
    m = (measured[:, 0] >= t0 + 0.1) & (measured[:, 0] <= t1)
    keys = ("model", "delay_s", "gain", "wn_rad_s", "zeta", "offset")
    y = simulate(ResponseFit(**{k: fit_figures[k] for k in keys}), sp[s, 0], sp[s, col],
                 measured[m, 0])  # fmt: skip
    residual = y - measured[m, col]
    return float(np.sqrt(np.mean((residual - residual.mean()) ** 2)))


# --- report -------------------------------------------------------------------------------


def table(results: dict) -> str:
    """README-ready markdown: one row per figure, a column per autopilot. The responses are
    fitted on the attitude each autopilot controls (ATTITUDE, its estimate); how far that
    estimate is from the truth is given beside them."""
    names = [n for n in ("real_px4", "mock_px4") if n in results]
    head = "| | " + " | ".join({"real_px4": "real PX4 v1.16 SIH", "mock_px4": "mock PX4"}[n]
                                 for n in names) + " |"  # fmt: skip
    rows = [head, "|---|" + "---|" * len(names)]

    def row(label, get, fmt):
        cells = []
        for n in names:
            try:
                cells.append(fmt.format(get(results[n])))
            except (KeyError, TypeError):
                cells.append("-")
        rows.append(f"| {label} | " + " | ".join(cells) + " |")

    for axis in ("roll", "pitch", "yaw"):
        a = lambda r, axis=axis: r["axes_estimate"][axis]  # noqa: E731
        row(f"{axis}: dead time (ms)", lambda r, a=a: a(r)["delay_s"] * 1e3, "{:.0f}")
        row(f"{axis}: natural frequency (rad/s)", lambda r, a=a: a(r)["wn_rad_s"], "{:.1f}")
        row(f"{axis}: damping", lambda r, a=a: a(r)["zeta"], "{:.2f}")
        row(f"{axis}: gain", lambda r, a=a: a(r)["gain"], "{:.3f}")
        row(f"{axis}: time to 63 % (ms)", lambda r, a=a: a(r)["t63_s"] * 1e3, "{:.0f}")
        row(f"{axis}: overshoot (%)", lambda r, a=a: a(r)["overshoot_pct"], "{:.1f}")
        row(f"{axis}: fit RMS residual (deg)",
            lambda r, a=a: math.degrees(a(r)["rms_residual"]), "{:.2f}")  # fmt: skip
    for axis in ("roll", "pitch", "yaw"):
        e = lambda r, axis=axis: r["estimate_error"][axis]  # noqa: E731
        row(f"{axis} estimate - truth: mean (deg)", lambda r, e=e: e(r)["mean_deg"], "{:+.1f}")
        row(f"{axis} estimate - truth: std (deg)", lambda r, e=e: e(r)["std_deg"], "{:.1f}")
    c = lambda r: r["thrust_to_climb"]  # noqa: E731
    row("hover thrust", lambda r: r["hover_thrust"], "{:.3f}")
    row("thrust -> climb: accel per thrust x hover / g",
        lambda r: c(r)["accel_per_thrust_over_hover_g"], "{:.2f}")  # fmt: skip
    row("thrust -> climb: lag (ms)", lambda r: c(r)["lag_s"] * 1e3, "{:.0f}")
    row("true yaw - yaw setpoint: mean (deg)", lambda r: r["yaw_hold"]["yaw_error_mean_deg"],
        "{:+.1f}")  # fmt: skip
    row("true yaw - yaw setpoint: max (deg)",
        lambda r: r["yaw_hold"]["yaw_error_max_abs_deg"], "{:.1f}")  # fmt: skip
    return "\n".join(rows)


def plot(results_recs: dict, out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(4, 1, figsize=(11, 11), sharex=True)
    for name, rec in results_recs.items():
        sp, truth = rec.arrays("setpoints"), rec.arrays("truth")
        t_sp, t_y = sp[:, 0] - rec.start_t, truth[:, 0] - rec.start_t
        for ax, col, label in zip(axes[:3], (1, 2, 3), ("roll", "pitch", "yaw"), strict=True):
            if name == "real_px4" or len(results_recs) == 1:
                ax.step(t_sp, np.degrees(sp[:, col]), where="post", color="k", lw=0.8,
                        label="setpoint")  # fmt: skip
            ax.plot(t_y, np.degrees(truth[:, col]), lw=1.0, label=name)
            ax.set_ylabel(f"{label} (deg)")
        local = rec.arrays("local")
        axes[3].plot(local[:, 0] - rec.start_t, -local[:, 6], lw=1.0, label=f"{name} climb (m/s)")
    axes[3].set_ylabel("climb (m/s)")
    axes[3].set_xlabel("time from the program's start (s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "px4_attitude_steps.png", dpi=110)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.px4_attitude_steps",
                                     description=__doc__.splitlines()[0])  # fmt: skip
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--json", type=Path, help="also write the figures here (nwps bench)")
    parser.add_argument("--instance", type=int, default=INSTANCE)
    parser.add_argument("--sitl-dir", type=Path, default=None)
    parser.add_argument("--mock-only", action="store_true")
    args = parser.parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    program = step_program()
    started = time.monotonic()

    def log(text: str) -> None:
        print(f"[{time.monotonic() - started:6.1f} s] {text}", flush=True)

    recordings: dict[str, Recording] = {}
    if not args.mock_only:
        with tempfile.TemporaryDirectory(prefix="px4_att_") as rundir:
            recordings["real_px4"] = fly_real_px4(program, Path(rundir), args.instance,
                                                  args.sitl_dir, log)  # fmt: skip
    recordings["mock_px4"] = fly_mock_px4(program)
    log("mock flown")
    results = {}
    for name, rec in recordings.items():
        rec.write_csv(args.out, name)
        results[name] = identify(rec, program)
    if "real_px4" in results:
        mock, real = results["mock_px4"], recordings["real_px4"]
        results["mock_model_on_real_rms_deg"] = {  # the mock's response flown on the real's
            axis: math.degrees(model_residual(mock["axes_estimate"][axis], real, program, axis))
            for axis in AXES
        }
    results["program"] = [s.__dict__ for s in program]
    results["command"] = "python -m bench.px4_attitude_steps --out " + str(args.out)
    text = json.dumps(results, indent=2, default=float)
    (args.out / "px4_attitude_steps.json").write_text(text)
    if args.json:
        args.json.write_text(text)
    (args.out / "table.md").write_text(table(results) + "\n")
    plot(recordings, args.out)
    print(table(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())
