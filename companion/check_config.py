"""`nwps check-config FILE`: validate a configuration and report every problem at once,
in every section, each naming its key."""

from __future__ import annotations

import argparse

from companion.config import load_config
from companion.settings import parse_link_settings
from companion.thruster_output import parse_thruster_output
from flight_modes.settings import parse_flight_modes
from mpc.settings import MpcSettings
from mpc.settings import load_settings as load_mpc_settings
from sensors.config import Config, ConfigError
from sensors.estimator import parse_estimator_settings


def _flight_modes(config: Config) -> None:
    try:
        mpc = load_mpc_settings(config)
    except ConfigError:
        mpc = MpcSettings()  # [mpc]'s own problems are its parser's to report
    parse_flight_modes(config, mpc)


def _estimator(config: Config) -> None:
    problems: list[str] = []
    parse_estimator_settings(config.extra.get("estimator", {}), problems)
    if problems:
        raise ConfigError(config.source, problems)


SECTION_PARSERS = (
    _estimator,
    load_mpc_settings,
    _flight_modes,
    parse_thruster_output,
    parse_link_settings,
)


def problems_in(path: str | None) -> tuple[Config | None, list[str]]:
    """Every problem of a file: the core schema first, then each later section's own."""
    try:
        config = load_config(path)
    except ConfigError as e:
        return None, str(e).splitlines()
    problems: list[str] = []
    for parse in SECTION_PARSERS:
        try:
            parse(config)
        except ConfigError as e:
            problems += [line for line in str(e).splitlines() if line not in problems]
    return config, problems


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
