"""The autopilot's accelerometer on its way to the estimator: the link's conversion of
HIGHRES_IMU (PX4, m/s^2) and SCALED_IMU (ArduPilot, mG) into LinkState.accel_frd (m/s^2, body
FRD), the link against the mock autopilots over real MAVSDK in real time (it asks for the
stream, and does without one), and the app handing each new sample to the core after the
attitude.

Tolerances: the mocks' IMU bias (IMU_BIAS_MPS2, 1 sigma per axis) and the message noise
(HIGHRES_IMU_NOISE_MPS2, SCALED_IMU_NOISE_MPS2), 5 sigma each, plus 1 mG for ArduPilot's int16
cast.
"""

from __future__ import annotations

import asyncio
import math
import time
import tomllib
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from companion.app import Companion
from companion.config import DEFAULT_CONFIG, load_config, parse_config
from companion.link import IMU_RETRY_S, AutopilotLink, accel_frd
from companion.settings import FLAVOURS, LinkSettings
from sensors.geometry import GRAVITY_MPS2
from sensors.readings import ACCEL_WINDOW_S, AccelMean, AccelSample
from sim.mocks.ardupilot import SCALED_IMU_NOISE_MPS2, MockArduPilot
from sim.mocks.estimation import IMU_BIAS_MPS2
from sim.mocks.px4 import MockPx4
from sim.mocks.telemetry import DEFAULT_RATES_HZ, HIGHRES_IMU_NOISE_MPS2

ARDUPILOT_CONFIG = Path(__file__).resolve().parent.parent / "sitl_configs" / "x930_ardupilot.toml"
int16 = st.integers(-32768, 32767)


# ---------------------------------------------------------------------- the conversion


@given(int16, int16, int16, st.sampled_from(sorted(FLAVOURS)))
def test_the_flavours_units_become_metres_per_second_squared(x, y, z, flavour):
    scale = FLAVOURS[flavour].accel_to_mps2
    fields = {"xacc": x, "yacc": y, "zacc": z, "time_boot_ms": 0}
    assert accel_frd(fields, scale) == pytest.approx((x * scale, y * scale, z * scale))


def test_px4_sends_metres_per_second_squared_and_ardupilot_milli_g():
    at_rest = {
        "px4": -GRAVITY_MPS2,
        "ardupilot": -1000,
    }  # HIGHRES_IMU's and SCALED_IMU's zacc, level
    for name, zacc in at_rest.items():
        fields = {"xacc": 0, "yacc": 0, "zacc": zacc}
        assert accel_frd(fields, FLAVOURS[name].accel_to_mps2) == pytest.approx(
            (0, 0, -GRAVITY_MPS2)
        )


@given(
    st.sampled_from(["xacc", "yacc", "zacc"]),
    st.one_of(
        st.none(), st.just("x"), st.just(10**400), st.sampled_from([math.nan, math.inf, -math.inf])
    ),
)
def test_a_missing_or_not_finite_axis_is_dropped(axis, bad):
    fields = {"xacc": 0.1, "yacc": 0.2, "zacc": -9.8} | {axis: bad}
    assert accel_frd(fields, 1.0) is None
    assert accel_frd({k: v for k, v in fields.items() if k != axis}, 1.0) is None


# ---------------------------------------------------------------------- the link


def _link_session(run, mock: MockPx4, settings: LinkSettings, accel_wanted: int):
    """Connect the real AutopilotLink to the mock running in real time (run: the
    against_mock fixture); wait (at most 5 s) for accel_wanted accelerometer samples, or for
    2 s of attitude if 0; its LinkState."""

    async def session():
        link = AutopilotLink(f"udpout://127.0.0.1:{mock.port}", settings=settings)
        await link.connect(10.0)
        try:
            deadline = time.monotonic() + (5.0 if accel_wanted else 2.0)
            while time.monotonic() < deadline:
                if accel_wanted and link.state.counters["accel"] >= accel_wanted:
                    break
                await asyncio.sleep(0.05)
            return link.state
        finally:
            await link.close()

    return run(mock, session)


@pytest.mark.parametrize(
    "mock_class, settings, noise, rounding",
    [
        (MockPx4, LinkSettings(), HIGHRES_IMU_NOISE_MPS2, 0.0),
        (
            MockArduPilot,
            load_config(ARDUPILOT_CONFIG).link,
            SCALED_IMU_NOISE_MPS2,
            1e-3 * GRAVITY_MPS2,  # the int16 mG cast
        ),
    ],
    ids=["px4", "ardupilot"],
)
def test_the_link_asks_for_the_accelerometer_and_stores_it_in_si(
    against_mock, mock_class, settings, noise, rounding
):
    """ArduPilot's mock sends SCALED_IMU only when asked, so its samples show the request."""
    mock = mock_class(vehicle_step=None, listen_port=0)
    state = _link_session(against_mock, mock, settings, accel_wanted=10)
    imu = settings.flavour.imu_message
    rate_hz = settings.flavour.imu_rate_hz
    assert mock._stream_period[imu] == pytest.approx(1 / rate_hz)  # asked for, at its rate
    assert state.counters["accel"] >= 10 and state.counters["accel_dropped"] == 0
    bound = 5 * IMU_BIAS_MPS2 + 5 * noise + rounding  # one window's mean: at most one sample's
    assert state.accel_frd == pytest.approx((0.0, 0.0, -GRAVITY_MPS2), abs=bound)  # level, at rest
    assert state.accel_t > state.heartbeat_t - 5.0  # the companion's clock at arrival


class OldPx4(MockPx4):
    """A firmware without the IMU stream: SET_MESSAGE_INTERVAL for it is unsupported."""

    DEFAULT_RATES_HZ = {n: hz for n, hz in DEFAULT_RATES_HZ.items() if n != "HIGHRES_IMU"}


def test_without_an_imu_stream_the_link_works_and_has_no_accelerometer(against_mock):
    mock = OldPx4(vehicle_step=None, listen_port=0)
    state = _link_session(against_mock, mock, LinkSettings(), accel_wanted=0)
    assert state.attitude is not None and state.counters["heartbeat"] > 0
    assert state.accel_frd is None and state.counters["accel"] == 0
    assert (511, 3) in [(a[1], a[2]) for a in mock.acks]  # asked, and UNSUPPORTED


# ---------------------------------------------------------------------- the app


def test_the_app_hands_each_new_sample_to_the_estimator_after_the_attitude(tmp_path):
    data = tomllib.loads(DEFAULT_CONFIG.read_text())
    for i, lidar in enumerate(data["lidars"]):  # absent ports: the readers retry, never raise
        lidar["port"] = str(tmp_path / f"absent-lidar{i}")
    data["uwb"]["port"] = str(tmp_path / "absent-pozyx")
    companion = Companion(parse_config(data), tmp_path / "log")
    calls = []
    estimator = companion.core.estimator
    estimator.on_attitude = lambda sample: calls.append(("attitude", sample.t))
    estimator.on_accel = lambda sample: calls.append(("accel", sample))
    state = companion.link.state
    try:
        companion._read_sensors(0.5)  # no IMU message yet (or ever): nothing to hand on
        assert calls == []
        state.attitude, state.attitude_t = (0.0, 0.0, 0.1), 1.0
        state.accel_frd, state.accel_t = (0.1, 0.0, -9.8), 1.0
        companion._read_sensors(1.0)
        companion._read_sensors(1.01)  # the same sample: not again
        state.accel_frd, state.accel_t = (0.2, 0.0, -9.7), 1.02
        companion._read_sensors(1.02)
    finally:
        companion._close_logs()
    assert calls == [
        ("attitude", 1.0),
        ("accel", AccelSample(1.0, (0.1, 0.0, -9.8))),
        ("accel", AccelSample(1.02, (0.2, 0.0, -9.7))),
    ]


def test_a_silent_accelerometer_is_asked_for_again():
    link = AutopilotLink("udpout://127.0.0.1:9")  # never connected: requests are spied on
    asked = []
    link.request_stream = lambda message_id, rate_hz: asked.append((message_id, rate_hz))
    imu = (link.flavour.imu_message_id, link.flavour.imu_rate_hz)
    for now in (0.0, 1.0, 2.0):  # silent since ever: every IMU_RETRY_S
        link.keep_imu_stream(now)
    assert asked == [imu, imu]
    link.state.accel_t = 2.5  # streaming again ...
    for now in (3.0, 4.4):
        link.keep_imu_stream(now)
    assert len(asked) == 2
    link.keep_imu_stream(2.5 + IMU_RETRY_S + 0.1)  # ... then silent for IMU_RETRY_S
    assert asked == [imu, imu, imu]


@pytest.mark.parametrize("rate_hz, per_window", [(250.0, 5), (100.0, 2), (50.0, 1), (20.0, 1)])
def test_the_accelerometer_is_averaged_over_each_window(rate_hz, per_window):
    """Each window's mean is that of the samples the stream puts in it; a stream no faster
    than one sample per window passes through sample by sample."""
    mean = AccelMean(ACCEL_WINDOW_S, rate_hz)
    samples = [(k / rate_hz, (float(k), -float(k), -9.81)) for k in range(1, 21)]
    means = [(t, mean.value) for t, a in samples if mean.add(t, a)]
    assert len(means) == len(samples) // per_window
    for j, (t, value) in enumerate(means):
        ks = range(j * per_window + 1, (j + 1) * per_window + 1)
        assert t == samples[ks[-1] - 1][0]  # at its last sample
        assert value == pytest.approx((np.mean(ks), -np.mean(ks), -9.81))


def test_the_averaged_accelerometer_carries_less_noise():
    """250 Hz white noise in 20 ms means: 1 / sqrt(5) of it per window (the real PX4 SIH's,
    correlated between neighbours, 0.58: companion/settings.py)."""
    rng = np.random.default_rng(3)
    mean = AccelMean(ACCEL_WINDOW_S, 250.0)
    noise = rng.normal(0.0, 1.0, (5000, 3))
    means = np.array([mean.value for k, n in enumerate(noise) if mean.add(k / 250.0, tuple(n))])
    assert len(means) == 1000
    assert np.std(means, axis=0) == pytest.approx([1 / np.sqrt(5)] * 3, rel=0.1)  # 1000 draws
