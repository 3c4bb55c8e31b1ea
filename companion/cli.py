"""The `nwps` command: one entry point, a subcommand per job.

Each subcommand lives in its own module as ``main(argv) -> int`` and is imported only when
used, so `nwps replay` does not pay for CasADi or MAVSDK. Bad input ends in one clear line
on stderr and a non-zero exit, never a traceback.
"""

from __future__ import annotations

import importlib
import sys

from companion.usage import UsageError
from sensors.config import ConfigError

# name -> ("module" or "module:function" taking argv, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "check-config": (
        "companion.check_config",
        "validate a configuration file, listing every problem",
    ),
    "replay": ("companion.replay", "run the NWPS estimator over a recorded or generated log"),
    "bench": ("bench.cli", "run benchmarks: nwps bench mpc|estimator|parsers|all [--json FILE]"),
    "run": ("companion.run", "run the companion on a vehicle (--config FILE)"),
    "sim": ("sim.sitl_command", "run the companion against the simulator in real time"),
    "demo": ("sim.sitl_command:demo", "the paper's final test in SITL, with a summary"),
    "plot": ("sim.plots", "PNG plots of a run directory or a companion ticks.csv"),
    "mock-autopilot": ("sim.mocks.px4", "the mock PX4 with the simulated vehicle on UDP"),
    "mock-ardupilot": (
        "sim.mocks.ardupilot",
        "the mock ArduCopter with the simulated vehicle on UDP",
    ),
    "sitl": (
        "sim.firmware.command",
        "fly a scenario on a real PX4 / ArduCopter SITL: nwps sitl px4|ardupilot --out DIR",
    ),
    "pilot": ("sim.firmware.pilot", "fly a scenario's RC and GCS actions against a SITL"),
    "faults": (
        "sim.campaigns.fault_campaign",
        "the fault campaign in SITL: nwps faults --out DIR [--quick]",
    ),
    "soak": ("sim.campaigns.soak", "an hour of SITL flight with random faults, its logs checked"),
    "evaluate": (
        "sim.campaigns.evaluate_command",
        "reproduce the paper's section 5: nwps evaluate paper --out DIR",
    ),
}


def _usage() -> str:
    width = max(len(n) for n in COMMANDS)
    lines = ["usage: nwps COMMAND [ARGS]  (nwps COMMAND --help for its options)", "", "commands:"]
    lines += [f"  {name:<{width}}  {text}" for name, (_, text) in sorted(COMMANDS.items())]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"nwps: unknown command {name!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    module_name, _, function = COMMANDS[name][0].partition(":")
    entry = getattr(importlib.import_module(module_name), function or "main")
    try:
        return int(entry(rest) or 0)
    except (ConfigError, UsageError) as e:
        print(f"nwps {name}: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"nwps {name}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
