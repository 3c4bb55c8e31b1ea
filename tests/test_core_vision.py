"""When the companion feeds its position to the autopilot as external vision.

The autopilot's position modes fly on whatever vision they get. A position that is dead
reckoning alone (the UWB silent) drifts faster than its covariance says (docs/px4_sih.md).
So the vision stops with the fix it rests on, and the autopilot falls to its no-position
mode.
"""

from __future__ import annotations

import dataclasses

import pytest

from companion.config import load_config, load_config_with
from companion.core import VISION_MAX_VARIANCE_M2, CompanionCore, LinkInputs
from flight_modes.modes import Request
from sensors.geometry import GRAVITY_MPS2
from sensors.readings import AccelSample, AttitudeSample, LidarSample, UwbFix

UWB_SILENT_FROM_S = 2.0


def _inputs(t: float) -> LinkInputs:
    return LinkInputs(
        t=t, flight_mode="POSCTL", armed=True, in_air=True, heartbeat_t=t,
        rc_channels=(1500,) * 8, rc_t=t, rc_receiver_ok=True,
    )  # fmt: skip


def _fly(core, until_s, uwb_until_s, lidar_until_s, inputs=_inputs, tick_every=2):
    """Hover 2 m from the default wall (north), level, the attitude, the accelerometer and the
    LIDARs at 100 Hz and the UWB at 25 Hz; a tick every tick_every samples (20 ms), on
    inputs(t). Yields each tick's (t, result)."""
    for k in range(round(until_s * 100)):
        t = k / 100
        core.on_attitude(AttitudeSample(t, 0.0, 0.0, 0.0))
        core.on_accel(AccelSample(t, (0.0, 0.0, -GRAVITY_MPS2)))
        if t < lidar_until_s:
            for i in range(4):
                core.on_lidar(LidarSample(t, i, 2.0 + 0.01 * (k % 3), 100, True))
        if t < uwb_until_s and k % 4 == 0:
            core.on_uwb(UwbFix(t, (-2.0, 0.0, -1.65)))
        if k % tick_every == 0:
            yield t, core.tick(inputs(t))


def test_the_vision_stops_within_the_uwb_stale_time_of_its_last_fix():
    core = CompanionCore(load_config())
    stale_s = core.estimator.settings.uwb_stale_s
    last_fix = max(k / 100 for k in range(0, 200, 4))
    ticks = list(_fly(core, 4.0, UWB_SILENT_FROM_S, lidar_until_s=4.0))
    fed = [t for t, result in ticks if t >= 1.0 and result.vision_ok]
    assert fed[0] == 1.0 and fed[-1] == pytest.approx(last_fix + stale_s, abs=0.021)
    assert len(fed) == len([t for t in ticks if 1.0 <= t[0] <= fed[-1]])  # none missing
    # The first tick without: the LIDARs still hold the wall and the covariance is still
    # small, so what stops the vision is the missing fix, not the variance bound.
    stopped = next(result for t, result in ticks if t > fed[-1]).estimate
    assert stopped.wall_valid and not stopped.position_measured
    assert max(stopped.covariance_ned[i][i] for i in range(3)) < VISION_MAX_VARIANCE_M2 / 2


def test_the_vision_goes_on_from_the_uwb_alone_with_the_wall_lost():
    core = CompanionCore(load_config())
    ticks = list(_fly(core, 4.0, uwb_until_s=4.0, lidar_until_s=UWB_SILENT_FROM_S))
    t, result = ticks[-1]
    assert not result.estimate.wall_valid
    assert result.vision_ok and result.estimate.position_measured


def test_every_sensor_lost_stops_the_vision():
    core = CompanionCore(load_config())
    *_, (t, result) = _fly(core, 4.0, UWB_SILENT_FROM_S, lidar_until_s=UWB_SILENT_FROM_S)
    assert not result.vision_ok
    assert result.estimate.position_ned[0] == pytest.approx(-2.0, abs=0.5)  # still finite


def _hand_back(lidar_until_s: float, uwb_until_s: float) -> set:
    """The modes asked for when the companion leaves OFFBOARD, flying Auto-horizontal without
    GNSS (an EKF origin set) when sensors go silent at 2 s."""
    core = CompanionCore(load_config_with(link={"ekf_origin": [43.33, -8.41, 10.0]}))
    auto = (1500,) * 4 + (2000,) + (1500,) * 3  # the mode switch (channel 5) high

    def offboard(t):
        return dataclasses.replace(_inputs(t), flight_mode="OFFBOARD", rc_channels=auto)

    asked = set()
    for _, result in _fly(core, 8.0, uwb_until_s, lidar_until_s, offboard, tick_every=1):
        if result.request is not None and result.request[0] == Request.LEAVE_OFFBOARD:
            asked.add(result.request[1])
    return asked


def test_with_the_vision_stopped_the_hand_back_is_altitude_not_position():
    # Every sensor silent: no position for PX4's Position mode to hold, so Altitude at once.
    assert _hand_back(lidar_until_s=UWB_SILENT_FROM_S, uwb_until_s=UWB_SILENT_FROM_S) == {"ALTCTL"}
    # The wall lost but the UWB on: the vision goes on and Position mode flies on it.
    assert _hand_back(lidar_until_s=UWB_SILENT_FROM_S, uwb_until_s=8.0) == {"POSCTL"}
