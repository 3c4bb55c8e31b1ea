"""`nwps run --config FILE`: the companion on a vehicle (or on the simulator's ptys and port).

`--virtual-world SCENARIO` flies an autopilot's own SITL beside the scenario's virtual wall:
the LIDAR and Pozyx ports become pseudo-terminals fed, in this process, from the pose the
autopilot reports (sim/virtual_world.py, docs/virtual_world.md).
"""

from __future__ import annotations

import argparse
import asyncio
import faulthandler
import signal
import sys
import time
from pathlib import Path

from companion.app import Companion
from companion.config import load_config
from companion.link import LinkError
from companion.usage import UsageError


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nwps run", description=__doc__.splitlines()[0])
    parser.add_argument("--config", help="TOML file (default: sitl_configs/x930.toml)")
    parser.add_argument(
        "--log-dir", help="where ticks.csv and events.jsonl go (default: runs/DATE)"
    )
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    parser.add_argument(
        "--virtual-world",
        metavar="SCENARIO",
        help="synthesise the LIDARs and the UWB from this scenario's world and the pose the "
        'autopilot reports (an autopilot SITL; needs propulsion = "tilt")',
    )
    args = parser.parse_args(argv)
    # `kill -USR1` prints every thread's stack to stderr: what a hung companion is waiting on.
    faulthandler.register(signal.SIGUSR1, file=sys.__stderr__, all_threads=True)
    config = load_config(args.config)
    log_dir = Path(args.log_dir or f"runs/{time.strftime('%Y%m%d-%H%M%S')}")
    bridge = _virtual_world(args.virtual_world, config) if args.virtual_world else None
    companion = Companion(config if bridge is None else bridge.companion_config(config), log_dir)
    if bridge is not None:
        bridge.start(companion.link, log_dir)
    try:
        code = asyncio.run(companion.run(args.duration))
    except LinkError as e:
        raise UsageError(str(e)) from None
    finally:
        if bridge is not None:
            print(f"nwps run: {bridge.stop()}")
    print(f"nwps run: {companion.ticks.rows} ticks logged in {log_dir}")
    return code


def _virtual_world(name: str, config):
    """The bridge (imported only when asked for: a vehicle never loads the simulator)."""
    from sim.scenario import load_scenario
    from sim.virtual_world import VirtualWorld, VirtualWorldError

    try:
        return VirtualWorld(load_scenario(name, config), config)
    except VirtualWorldError as e:
        raise UsageError(str(e)) from None
