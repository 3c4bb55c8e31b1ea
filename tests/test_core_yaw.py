"""The yaw the companion sends is on the autopilot's own heading estimate.

The modes work in the estimate's heading: the autopilot's, corrected by what the LIDAR wall
fit has learnt of its error (Estimator.heading_offset_rad). The autopilot holds a yaw
setpoint on its own estimate, so the setpoint must be converted back; on the real PX4 SIH
the autopilot's heading was 7-12 deg off the truth (docs/px4_sih.md), and an unconverted
setpoint left the vehicle off square by as much.
"""

from __future__ import annotations

import dataclasses
import math

import pytest

from companion.config import load_config, load_config_with
from companion.core import CompanionCore, LinkInputs
from sensors.readings import AttitudeSample


def _inputs(t: float) -> LinkInputs:
    return LinkInputs(
        t=t, flight_mode="POSCTL", armed=True, in_air=True, heartbeat_t=t,
        rc_channels=(1500,) * 8, rc_t=t, rc_receiver_ok=True,
    )  # fmt: skip


@pytest.mark.parametrize("autopilot_yaw", [0.3, -2.9, math.pi - 0.01])
def test_the_yaw_setpoint_is_the_autopilots_heading_whatever_the_estimates_frame(autopilot_yaw):
    core = CompanionCore(load_config())
    core.on_attitude(AttitudeSample(0.0, 0.0, 0.0, autopilot_yaw))
    result = core.tick(_inputs(0.02))
    # Before any wall fit the estimate keeps its own heading (0), offset from the autopilot's
    # by -autopilot_yaw; the setpoint streamed before OFFBOARD must not turn the vehicle.
    assert result.estimate.yaw_rad == pytest.approx(0.0, abs=1e-9)
    assert core.estimator.heading_offset_rad == pytest.approx(-autopilot_yaw, abs=1e-9)
    sent = result.attitude_setpoint[2]
    assert math.remainder(sent - autopilot_yaw, 2 * math.pi) == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize(
    "ekf_origin, after_takeoff, handed_back",
    [
        (None, "HOLD", "HOLD"),  # with GNSS: the pilot's mode as it was
        ([43.33, -8.41, 10.0], "HOLD", "POSCTL"),  # without: never PX4's Hold (blind descent)
        ([43.33, -8.41, 10.0], "ALTCTL", "ALTCTL"),
    ],
)
def test_without_gnss_an_auto_hold_is_handed_back_as_position_mode(
    ekf_origin, after_takeoff, handed_back
):
    config = load_config()
    if ekf_origin is not None:
        config = load_config_with(link={"ekf_origin": ekf_origin})
    core = CompanionCore(config)
    core.tick(dataclasses.replace(_inputs(0.02), flight_mode=after_takeoff))
    assert core.restore_mode_if_offboard("OFFBOARD") == handed_back
