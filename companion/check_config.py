"""`nwps check-config FILE`: validate a configuration and report every problem at once,
in every section, each naming its key."""

from __future__ import annotations

import argparse

from companion.config import CompanionConfig, load_config
from sensors.config import ConfigError


def problems_in(path: str | None) -> tuple[CompanionConfig | None, list[str]]:
    """Every problem of a file, of every section and of the rules that join two, in one
    pass (companion.config.parse_config); the configuration when there are none."""
    try:
        return load_config(path), []
    except ConfigError as e:
        return None, str(e).splitlines()


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nwps check-config", description=__doc__)
    parser.add_argument("file", nargs="?", help="TOML file (default: sitl_configs/x930.toml)")
    args = parser.parse_args(argv)
    config, problems = problems_in(args.file)
    if problems:
        print("\n".join(problems))
        print(f"{len(problems)} problem(s)")
        return 1
    print(
        f"{config.source}: ok ({config.vehicle.name}, {len(config.lidars)} lidars, "
        f"{len(config.uwb.anchors)} UWB anchors)"
    )
    return 0
