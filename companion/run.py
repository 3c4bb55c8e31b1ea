"""`nwps run --config FILE`: the companion on a vehicle (or on the simulator's ptys and port)."""

from __future__ import annotations

import argparse
import asyncio
import time
from pathlib import Path

from companion.app import Companion
from companion.cli import UsageError
from companion.config import load_config
from companion.link import LinkError


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nwps run", description=__doc__)
    parser.add_argument("--config", help="TOML file (default: sitl_configs/x930.toml)")
    parser.add_argument(
        "--log-dir", help="where ticks.csv and events.jsonl go (default: runs/DATE)"
    )
    parser.add_argument("--duration", type=float, help="stop after this many seconds")
    args = parser.parse_args(argv)
    config = load_config(args.config)
    log_dir = Path(args.log_dir or f"runs/{time.strftime('%Y%m%d-%H%M%S')}")
    companion = Companion(config, log_dir)
    try:
        code = asyncio.run(companion.run(args.duration))
    except LinkError as e:
        raise UsageError(str(e)) from None
    print(f"nwps run: {companion.ticks.rows} ticks logged in {log_dir}")
    return code
