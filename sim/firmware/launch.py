"""Start and stop a real autopilot SITL: PX4 (``px4-sitl RUNDIR INSTANCE``) or ArduCopter
(``arducopter-sitl RUNDIR INSTANCE EXTRA.parm``), the start scripts of ``../shared/sitl/``.

Each run has its own RUNDIR (parameters persist there across restarts: PX4's
``rootfs/parameters.bson``, ArduPilot's ``eeprom.bin``) and its own INSTANCE, which shifts
every port, so that two can fly at once. The ports follow the scripts' README.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from dataclasses import dataclass, field
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
SITL_DIR_ENV = "NWPS_SITL_DIR"
STOP_TIMEOUT_S = 10.0


class FirmwareError(Exception):
    """A SITL cannot be found, started or stopped; the message says which and why."""


def default_sitl_dir() -> Path:
    """``$NWPS_SITL_DIR``, else ``../shared/sitl`` beside the checkout."""
    return Path(os.environ.get(SITL_DIR_ENV) or REPO.parent / "shared" / "sitl")


def sitl_available(sitl_dir: Path | None = None) -> bool:
    d = sitl_dir or default_sitl_dir()
    return (d / "px4-sitl").exists() and (d / "arducopter-sitl").exists()


@dataclass
class Firmware:
    """One SITL process. ``start`` returns once its links listen; ``stop`` ends it."""

    name: str  # "px4" | "ardupilot"
    sitl_dir: Path
    rundir: Path
    instance: int = 0
    env: dict[str, str] = field(default_factory=dict)  # PX4_PARAM_*, PX4_SIM_MODEL, ...
    pid: int | None = None
    # the start script's arguments after INSTANCE when start() is given none (ArduPilot:
    # EXTRA.parm, then arducopter options such as --model JSON:127.0.0.1)
    args: tuple[str, ...] = ()

    # --- ports (the scripts' README) ------------------------------------------------------
    @property
    def companion_url(self) -> str:
        """The companion's MAVSDK URL: PX4's onboard link, ArduPilot's SERIAL2 (TELEM2)."""
        if self.name == "px4":
            return f"udpin://0.0.0.0:{14540 + self.instance}"
        return f"tcpout://127.0.0.1:{5763 + 10 * self.instance}"

    @property
    def gcs_url(self) -> str:
        """A ground station's pymavlink URL: PX4's GCS link (it answers the sender),
        ArduPilot's SERIAL0."""
        if self.name == "px4":
            return f"udpout:127.0.0.1:{18570 + self.instance}"
        return f"tcp:127.0.0.1:{5760 + 10 * self.instance}"

    @property
    def system_id(self) -> int:
        """PX4 SITL's rcS sets MAV_SYS_ID = INSTANCE + 1 at every boot; ArduPilot's is 1."""
        return self.instance + 1 if self.name == "px4" else 1

    @property
    def console(self) -> Path:
        return self.rundir / ("px4.log" if self.name == "px4" else "arducopter.out")

    @property
    def params_file(self) -> Path:
        """Where the firmware keeps its parameters across a restart (../shared/sitl/README.md)."""
        return self.rundir / ("rootfs/parameters.bson" if self.name == "px4" else "eeprom.bin")

    @property
    def script(self) -> Path:
        return self.sitl_dir / ("px4-sitl" if self.name == "px4" else "arducopter-sitl")

    def flight_logs(self) -> list[Path]:
        """The autopilot's own logs: PX4 ULog, ArduPilot DataFlash, oldest first."""
        pattern = "rootfs/log/*/*.ulg" if self.name == "px4" else "logs/*.BIN"
        return sorted(self.rundir.glob(pattern), key=lambda p: p.stat().st_mtime)

    # --- process --------------------------------------------------------------------------
    def start(self, *args: str) -> int:
        args = args or self.args
        if not self.script.exists():
            raise FirmwareError(f"no {self.script.name} in {self.sitl_dir} (--sitl-dir)")
        self.rundir.mkdir(parents=True, exist_ok=True)
        command = [str(self.script), str(self.rundir), str(self.instance), *args]
        result = subprocess.run(
            command,
            env={**os.environ, **self.env},
            capture_output=True,
            text=True,
            timeout=60,
            check=False,
        )
        if result.returncode != 0 or not result.stdout.strip().isdigit():
            tail = (result.stderr or result.stdout).strip().splitlines()[-3:]
            raise FirmwareError(f"{self.script.name} failed: {' | '.join(tail)}")
        self.pid = int(result.stdout.strip())
        return self.pid

    @property
    def alive(self) -> bool:
        if self.pid is None:
            return False
        try:
            os.kill(self.pid, 0)
        except ProcessLookupError:
            return False
        return _not_zombie(self.pid)

    def stop(self) -> None:
        """PX4: SIGINT, ArduPilot: SIGTERM (it ignores SIGINT); SIGKILL after STOP_TIMEOUT_S."""
        if self.pid is None:
            return
        sig = signal.SIGINT if self.name == "px4" else signal.SIGTERM
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, sig)
        deadline = time.monotonic() + STOP_TIMEOUT_S
        while self.alive and time.monotonic() < deadline:
            time.sleep(0.05)
        if self.alive:
            with contextlib.suppress(ProcessLookupError):
                os.kill(self.pid, signal.SIGKILL)
        self.pid = None

    def restart(self, *args: str) -> int:
        self.stop()
        return self.start(*args)


def _not_zombie(pid: int) -> bool:
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return True  # no procfs: trust kill(0)
    return stat.rsplit(")", 1)[1].split()[0] != "Z"


def px4(sitl_dir: Path, rundir: Path, instance: int = 0, **env: str) -> Firmware:
    return Firmware("px4", sitl_dir, rundir, instance, dict(env))


def ardupilot(sitl_dir: Path, rundir: Path, instance: int = 0, **env: str) -> Firmware:
    return Firmware("ardupilot", sitl_dir, rundir, instance, dict(env))
