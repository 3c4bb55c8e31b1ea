"""`nwps check-config FILE`: validate a configuration and report every problem at once."""

from __future__ import annotations

import argparse

from companion.config import ConfigError, load_config


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nwps check-config", description=__doc__)
    parser.add_argument("file", nargs="?", help="TOML file (default: sitl_configs/x930.toml)")
    args = parser.parse_args(argv)
    try:
        config = load_config(args.file)
    except ConfigError as e:
        print(e)
        print(f"{len(e.problems)} problem(s)")
        return 1
    print(
        f"{config.source}: ok ({config.vehicle.name}, {len(config.lidars)} lidars, "
        f"{len(config.uwb.anchors)} UWB anchors)"
    )
    return 0
