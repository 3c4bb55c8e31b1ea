"""The companion's shell against the mock autopilot over real MAVSDK (no simulated vehicle):
an exception in the control loop still zeroes the thrusters and ends cleanly, and a bad
configuration or an absent autopilot gives one line, not a traceback."""

from __future__ import annotations

import asyncio
import json
import threading
import tomllib

import pytest

from companion import link as link_module
from companion.app import Companion
from companion.cli import main as nwps
from companion.config import DEFAULT_CONFIG, dump_toml, parse_config
from companion.link import LinkError
from sim.mocks.px4 import MockPx4

RC_MANUAL = (1500, 1500, 1500, 1500, 1100) + (65535,) * 13


@pytest.fixture
def autopilot():
    """The mock PX4 in real time, with a transmitter held at Manual."""
    mock = MockPx4(vehicle_step=None, listen_port=0)
    stop = threading.Event()

    def transmitter():
        while not stop.wait(0.05):
            mock.set_rc_channels(mock.t, RC_MANUAL)

    threads = [threading.Thread(target=f, daemon=True) for f in (transmitter,)]
    threads.append(threading.Thread(target=mock.run_realtime, args=(stop,), daemon=True))
    for thread in threads:
        thread.start()
    yield mock
    stop.set()
    for thread in threads:
        thread.join(timeout=2)
    mock.close()


def _vehicle_file(tmp_path, url: str, **link) -> dict:
    """The default vehicle with absent serial ports (the readers retry, never raise)."""
    data = tomllib.loads(DEFAULT_CONFIG.read_text())
    for i, lidar in enumerate(data["lidars"]):
        lidar["port"] = str(tmp_path / f"absent-lidar{i}")
    data["uwb"]["port"] = str(tmp_path / "absent-pozyx")
    data["link"].update(url=url, **link)
    return data


def test_an_exception_in_the_loop_zeroes_the_thrusters_and_exits_cleanly(tmp_path, autopilot):
    config = parse_config(_vehicle_file(tmp_path, f"udpout://127.0.0.1:{autopilot.port}"))
    companion = Companion(config, tmp_path / "log")
    ticks = []
    real_tick = companion.core.tick

    def failing_tick(inputs):
        ticks.append(inputs.t)
        if len(ticks) == 20:
            autopilot.actuator_commands = (0.7,) * 4  # what a last real command left there
            raise RuntimeError("boom")
        return real_tick(inputs)

    companion.core.tick = failing_tick
    code = asyncio.run(companion.run(duration_s=15.0))
    assert code == 1
    events = [
        json.loads(line) for line in (tmp_path / "log" / "events.jsonl").read_text().splitlines()
    ]
    kinds = [e["kind"] for e in events]
    assert "exception" in kinds and kinds[-1] == "stopped"
    assert "RuntimeError: boom" in events[kinds.index("exception")]["message"]
    counters = events[kinds.index("counters")]
    assert len(counters["lidars"]) == 4 and all(c["frames_ok"] == 0 for c in counters["lidars"])
    assert autopilot.actuator_commands == (0.0, 0.0, 0.0, 0.0)  # the safe stop's zeros arrived
    rows = (tmp_path / "log" / "ticks.csv").read_text().splitlines()
    assert len(rows) == 1 + 19 + 1  # header, 19 good ticks, the last tick of the safe stop
    assert nwps(["plot", str(tmp_path / "log"), "--out", str(tmp_path / "png")]) == 0
    assert sorted(p.name for p in (tmp_path / "png").iterdir()) == [
        "distance.png", "modes.png", "thrusters.png", "tilt.png",
    ]  # fmt: skip


def test_no_autopilot_is_one_line(tmp_path, capsys):
    path = tmp_path / "vehicle.toml"  # port 9 (discard): nothing answers there
    path.write_text(
        dump_toml(_vehicle_file(tmp_path, "udpout://127.0.0.1:9", connect_timeout_s=1.0))
    )
    assert nwps(["run", "--config", str(path), "--log-dir", str(tmp_path / "log")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no autopilot on udpout://127.0.0.1:9" in err[0]


def test_a_bad_configuration_is_refused_before_anything_starts(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(
        DEFAULT_CONFIG.read_text().replace("control_rate_hz = 50.0", "control_rate_hz = 0")
    )
    assert nwps(["run", "--config", str(path), "--log-dir", str(tmp_path / "log")]) == 2
    err = capsys.readouterr().err
    assert "[link].control_rate_hz" in err and "Traceback" not in err


def test_a_mavsdk_call_that_never_answers_is_given_up_and_does_not_hold_the_exit():
    """A command sent while the link was down has been seen to wait for ever inside MAVSDK:
    the request fails after its wait, and the event loop still closes (no executor join)."""
    never = threading.Event()

    def hung_call():
        never.wait()

    outcome = []

    def run_loop():
        try:
            asyncio.run(link_module._on_own_thread(hung_call, timeout_s=0.2))
        except LinkError as e:
            outcome.append(str(e))

    runner = threading.Thread(target=run_loop, daemon=True)
    runner.start()
    runner.join(timeout=5.0)
    exited = not runner.is_alive()
    never.set()
    assert exited
    assert len(outcome) == 1 and outcome[0].startswith("no answer within")


def test_a_mavsdk_call_answers_with_its_result_or_its_error():
    def refuse():
        raise ValueError("DENIED")

    assert asyncio.run(link_module._on_own_thread(lambda: 42)) == 42
    with pytest.raises(ValueError, match="DENIED"):
        asyncio.run(link_module._on_own_thread(refuse))
