"""Test-wide settings.

Hypothesis: no per-example deadline (a loaded 2-core CI machine must not turn a slow
example into a failure: speed is measured in bench/, never asserted), and in CI
(CI=true) a derandomised search, so that a submission's result does not depend on luck;
locally the search stays random and keeps finding new cases.
"""

import asyncio
import os
import threading

import pytest
from hypothesis import settings

from sim.firmware.launch import default_sitl_dir, sitl_available

settings.register_profile("nwps", deadline=None, derandomize=bool(os.environ.get("CI")))
settings.load_profile("nwps")


@pytest.fixture
def against_mock():
    """run(mock, session): session() (a coroutine function, e.g. a real AutopilotLink's
    session) against the mock autopilot running in real time on a thread; its result, the
    mock stopped and closed whatever happened."""

    def run(mock, session):
        stop = threading.Event()
        thread = threading.Thread(target=mock.run_realtime, args=(stop,), daemon=True)
        thread.start()
        try:
            return asyncio.run(session())
        finally:
            stop.set()
            thread.join(timeout=2.0)
            mock.close()

    return run


def pytest_collection_modifyitems(config, items):
    """`real_sitl` tests start the real firmware from ../shared/sitl beside the checkout (or
    $NWPS_SITL_DIR): skipped, saying so, only when that folder is absent."""
    if sitl_available():
        return
    skip = pytest.mark.skip(reason=f"no real autopilot SITL at {default_sitl_dir()}")
    for item in items:
        if "real_sitl" in item.keywords:
            item.add_marker(skip)
