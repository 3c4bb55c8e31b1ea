"""`python -m sim.firmware.known_params ardupilot [--instance N]`: regenerate
sitl_configs/known_params/ardupilot.txt from the real firmware: every parameter name it has
once the project's parameter files are loaded the way `nwps sitl` loads them (for ArduPilot
two passes: VISO_* and SCR_* exist only after VISO_TYPE / SCR_ENABLE and a restart).

The list is what tests/test_param_files.py checks every .parm name against (offline); the
real-firmware test (tests/test_ardupilot_sitl.py) checks them against the firmware itself.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

from sim.firmware.autopilots import AUTOPILOTS
from sim.firmware.command import configure_firmware
from sim.firmware.launch import Firmware, default_sitl_dir

KNOWN = Path(__file__).resolve().parents[2] / "sitl_configs" / "known_params"


def known_params_text(names, version: str, build: str, files) -> str:
    header = [
        f"# Every parameter name of {version.replace('ardupilot', 'ArduCopter')} SITL "
        "(../shared/sitl), once",
        f"# {', '.join(Path(f).name for f in files)} are loaded (some names exist only then);",
        f"# the build reports {build}.",
        "# MAVLink carries ArduPilot's values as floats: no types here. 4.5/4.6 call two of",
        "# them differently (companion.param_files.ARDUPILOT_RENAMED: SYSID_MYGCS, SRn_).",
        "# Regenerate: python -m sim.firmware.known_params ardupilot",
    ]
    return "\n".join(header + [""] + sorted(names)) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.firmware.known_params")
    parser.add_argument("autopilot", choices=["ardupilot"])
    parser.add_argument("--instance", type=int, default=0)
    parser.add_argument("--sitl-dir", type=Path, default=None)
    args = parser.parse_args(argv)
    autopilot = AUTOPILOTS[args.autopilot]()
    with tempfile.TemporaryDirectory() as out:
        firmware = Firmware(autopilot.name, args.sitl_dir or default_sitl_dir(),
                            Path(out) / "firmware", args.instance)  # fmt: skip
        gcs = None
        try:
            gcs, params, version = configure_firmware(firmware, autopilot, Path(out))
            said = [text for _, _, text in gcs.statustexts if text.startswith("ArduCopter V")]
            build = said[0] if said else version
        finally:
            if gcs is not None:
                gcs.close()
            firmware.stop()
    path = KNOWN / f"{args.autopilot}.txt"
    path.write_text(known_params_text(params, version, build, autopilot.param_files))
    print(f"{path}: {len(params)} names from {version}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
