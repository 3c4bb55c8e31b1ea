"""A scenario flown by the real companion with its thrusters on the real PX4, the project's
simulator being PX4's physics (sim/firmware/px4_physics.py).

    python -m sim.firmware.physics_flight SCENARIO --out DIR [--instance N] [--config FILE]

1. ``Px4Physics`` listens on TCP 4560+N with the scenario's vehicle and world (its walls, wall
   aerodynamics, the thrusters) and the companion's four TFMinis and Pozyx tag on
   pseudo-terminals; PX4 (``px4-sitl`` from ``../shared/sitl``, airframe none_iris) starts
   with the project's ``sitl_configs/px4_nwps.params``, the airframe's mixer and the RC map
   as PX4_PARAM_* (``firmware_env``), GNSS off.
2. The companion (`nwps run`) starts with the vehicle's configuration, the ptys swapped in,
   and the EKF origin at the simulator's home ([link].ekf_origin: it sets it on PX4).
3. Once PX4's pre-arm checks pass on the companion's vision, the scenario's clock starts: its
   transmitter goes to PX4 as its RC receiver (RC_CHANNELS on the simulator link), its
   actions (arm, take-off, land) as commands; then land, disarm, SIGINT to the companion.

DIR gets what `nwps sim` writes: truth.csv (the simulator's truth), companion/, summary.json
(with the lockstep's figures) and the PNGs; and firmware/ (PX4's console and ULog).
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import time
import tomllib
from pathlib import Path

from companion.config import DEFAULT_CONFIG, Config, dump_toml, load_config
from companion.logger import TickLog
from companion.param_files import load_param_file
from flight_modes.rc import RcConfig
from sim.firmware import launch
from sim.firmware.gcs import Gcs, GcsError, mav
from sim.firmware.px4_physics import HOME, Px4Physics, airframe_params, x930_quad
from sim.plots import plot_sitl
from sim.px4_modes import Px4Mode
from sim.scenario import Scenario, load_scenario
from sim.sensor_rig import SensorRig
from sim.sitl import TRUTH_COLUMNS, TRUTH_LOG_PERIOD_S, runtime_config, truth_row
from sim.sitl_command import _events, _stop_companion
from sim.summary import summarise
from sim.vehicle import VehicleSim

REPO = Path(__file__).resolve().parents[2]
PX4_PARAMS = REPO / "sitl_configs" / "px4_nwps.params"
PHYSICS_DT_S = 0.004  # one vehicle step per HIL_SENSOR: the 500 Hz step costs ~0.4 ms of Python
READY_TIMEOUT_S = 60.0
DISARM_TIMEOUT_S = 30.0
INTEGER_TYPES = {1, 2, 3, 4, 5, 6, 7, 8}


class FlightError(Exception):
    """The flight could not go on; the message says where."""


def firmware_env(config: Config, layout, *, gnss: bool = False) -> dict[str, str]:
    """PX4's start-up: airframe none_iris (simulator_mavlink), the project's parameter file,
    then the simulated airframe's mixer and outputs, and the RC map of [modes.rc] (SITL has
    no radio calibration; the receiver is the simulator's RC_CHANNELS)."""
    env = {"PX4_SIM_MODEL": "none_iris"}
    for p in load_param_file(PX4_PARAMS):
        value = int(p.value) if p.mav_type in INTEGER_TYPES else p.value
        env[f"PX4_PARAM_{p.name}"] = str(value)
    env |= airframe_params(layout, config.vehicle.mass_kg, (4, 5, 6, 7), gnss=gnss)
    rc = config.extra.get("modes", {}).get("rc", {})
    for stick in ("roll", "pitch", "throttle", "yaw"):
        channel = rc.get(f"{stick}_channel", getattr(RcConfig, f"{stick}_channel"))
        env[f"PX4_PARAM_RC_MAP_{stick.upper()}"] = str(channel)
    return env


class PhysicsFlight:
    """The vehicle, its sensors, PX4's physics link and the truth log of one flight."""

    def __init__(self, scenario: Scenario, config: Config, out: Path, instance: int):
        self.scenario, self.config, self.out = scenario, config, out
        self.wall = scenario.world.wall()
        self.vehicle = VehicleSim(
            config.vehicle, scenario.world, seed=scenario.seed, dt=PHYSICS_DT_S,
            initial_position_ned=scenario.initial_position_ned,
            initial_yaw=scenario.initial_yaw_rad, wind=scenario.wind,
        )  # fmt: skip
        self.layout = x930_quad()
        self.sensors = SensorRig(config, scenario.world, scenario.seed)
        self.truth_log = TickLog(out / "truth.csv", TRUTH_COLUMNS)
        self.scenario_start: float | None = None
        self.mode = ""
        self._next_log = 0.0
        self.physics = Px4Physics(
            self.vehicle, self.layout, instance=instance, seed=scenario.seed, gnss=False,
            sensors=self.sensors, on_step=self._on_step,
        )  # fmt: skip

    def scenario_time(self) -> float:
        return -1.0 if self.scenario_start is None else time.monotonic() - self.scenario_start

    def _on_step(self, truth) -> None:
        if truth.t < self._next_log:
            return
        self._next_log += TRUTH_LOG_PERIOD_S
        row = truth_row(truth, self.wall, time.monotonic(), self.scenario_time(),
                        self.physics.thrusters)  # fmt: skip
        row |= {"mode": self.mode, "uwb_wall_distance_m": self.physics.uwb_wall_distance}
        self.truth_log.write(row)

    def close(self) -> None:
        self.physics.stop()
        self.sensors.close()
        self.truth_log.close()


def fly(
    scenario_ref: str,
    out: Path,
    *,
    config_path: Path | None = None,
    instance: int = 0,
    sitl_dir: Path | None = None,
) -> dict:
    """One flight; returns the summary (also DIR/summary.json)."""
    config_path = Path(config_path or DEFAULT_CONFIG)
    config = load_config(config_path)
    scenario = load_scenario(scenario_ref, config)
    out.mkdir(parents=True, exist_ok=True)
    flight = PhysicsFlight(scenario, config, out, instance)
    env = firmware_env(config, flight.layout)
    firmware = launch.px4(sitl_dir or launch.default_sitl_dir(), out / "firmware", instance, **env)
    gcs = companion = None
    extra: dict = {"autopilot_firmware": "PX4 v1.16.0 SITL, physics: nwps (simulator_mavlink)"}
    try:
        flight.physics.start()
        firmware.start()
        gcs = Gcs(firmware.gcs_url, bytewise_params=True, target_system=instance + 1)
        gcs.listen("HEARTBEAT", lambda m, t: setattr(flight, "mode", _mode_name(m)))
        runtime = out / "companion.toml"
        url = firmware.companion_url
        hover = round(config.vehicle.mass_kg * 9.80665 / (4 * flight.layout.max_thrust_n), 3)
        link = {"autopilot_system_id": instance + 1, "ekf_origin": list(HOME),
                "connect_timeout_s": 30.0}  # fmt: skip
        text = runtime_config(config_path, url, flight.sensors)
        runtime.write_text(_companion_overrides(text, hover, link))
        command = [sys.executable, "-m", "companion.cli", "run", "--config", str(runtime),
                   "--log-dir", str(out / "companion")]  # fmt: skip
        companion_log = open(out / "companion.out", "w")  # noqa: SIM115
        companion = subprocess.Popen(command, stdout=companion_log, stderr=subprocess.STDOUT)
        flight.physics.rc_channels = list(scenario.pilot.channels_at(0.0))
        ready = _wait_ready(gcs, companion)
        extra["ready_after_s"] = ready
        _play(flight, gcs)
        extra["disarmed"] = _land_and_disarm(gcs)
    finally:
        if companion is not None:
            extra["companion_cpu_s"] = _stop_companion(companion)
            extra["companion_exit_code"] = companion.returncode
        if gcs is not None:
            gcs.close()
        firmware.stop()
        flight.close()
    stats = flight.physics.stats
    extra |= {"lockstep_steps": stats.steps, "lockstep_misses": stats.lockstep_misses,
              "lockstep_lag_resets": stats.lag_resets}  # fmt: skip
    summary = summarise(out, scenario.name, _events(out / "companion" / "events.jsonl"), extra)
    (out / "summary.json").write_text(json.dumps(summary, indent=2))
    plot_sitl(out)
    return summary


def _mode_name(heartbeat) -> str:
    mode = Px4Mode.from_custom_mode(heartbeat.custom_mode)
    return mode.name if mode is not None else f"custom {heartbeat.custom_mode:#x}"


def _companion_overrides(toml_text: str, hover: float, link: dict) -> str:
    """The companion's altitude hold's hover thrust: the simulated airframe's (MPC_THR_HOVER);
    its link to this PX4 (system id, EKF origin at the simulator's home)."""
    data = tomllib.loads(toml_text)
    data.setdefault("modes", {}).setdefault("altitude", {})["hover_thrust"] = hover
    data["link"] = data.get("link", {}) | link
    return dump_toml(data)


def _wait_ready(gcs: Gcs, companion: subprocess.Popen) -> float:
    """Seconds until PX4's pre-arm checks pass (its position from the companion's vision)."""
    start = time.monotonic()

    def ready() -> bool:
        if companion.poll() is not None:
            raise FlightError(f"the companion exited ({companion.returncode}) before PX4 was ready")
        status = gcs.newest("SYS_STATUS", max_age_s=2.0)
        return status is not None and bool(
            status.onboard_control_sensors_health & mav.MAV_SYS_STATUS_PREARM_CHECK
        )

    try:
        gcs.wait_for(ready, READY_TIMEOUT_S, "PX4 pre-arm checks on the companion's vision")
    except GcsError as e:
        texts = "; ".join(text for _, _, text in gcs.statustexts[-5:])
        raise FlightError(f"{e} (PX4 said: {texts})") from None
    return time.monotonic() - start


def _play(flight: PhysicsFlight, gcs: Gcs) -> None:
    scenario = flight.scenario
    actions = list(scenario.actions)
    flight.scenario_start = time.monotonic()
    while (t := flight.scenario_time()) < scenario.duration_s:
        flight.physics.rc_channels = list(scenario.pilot.channels_at(t))
        while actions and t >= actions[0].t:
            _send_action(gcs, actions.pop(0))
        if flight.physics.error is not None:
            raise FlightError(f"the simulator link failed: {flight.physics.error}")
        time.sleep(0.02)


def _send_action(gcs: Gcs, action) -> None:
    """Arm, take off (NaN place: here; the altitude AMSL above the home's floor), land."""
    altitude = HOME[2] + action.altitude_m if math.isfinite(action.altitude_m) else math.nan
    commands = {
        "arm": (mav.MAV_CMD_COMPONENT_ARM_DISARM, (1,)),
        "disarm": (mav.MAV_CMD_COMPONENT_ARM_DISARM, (0,)),
        "takeoff": (mav.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan, altitude)),
        "land": (mav.MAV_CMD_NAV_LAND, (0, 0, 0, math.nan, math.nan, math.nan, math.nan)),
    }
    command, params = commands[action.command]
    result = gcs.command(command, *params)
    if result != mav.MAV_RESULT_ACCEPTED:
        texts = "; ".join(text for _, _, text in gcs.statustexts[-3:])
        raise FlightError(f"{action.command} refused (MAV_RESULT {result}; PX4 said: {texts})")


def _land_and_disarm(gcs: Gcs) -> bool:
    """NAV_LAND, then wait for PX4's own disarm after touch-down."""
    gcs.command(mav.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)

    def disarmed() -> bool:
        hb = gcs.newest("HEARTBEAT", max_age_s=2.0)
        return hb is not None and not hb.base_mode & mav.MAV_MODE_FLAG_SAFETY_ARMED

    try:
        gcs.wait_for(disarmed, DISARM_TIMEOUT_S, "disarm after landing")
    except GcsError:
        return False
    return True


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m sim.firmware.physics_flight",
                                     description=__doc__.splitlines()[0])  # fmt: skip
    parser.add_argument("scenario")
    parser.add_argument("--out", required=True)
    parser.add_argument("--config", default=None)
    parser.add_argument("--instance", type=int, default=0)
    parser.add_argument("--sitl-dir", default=None)
    args = parser.parse_args(argv)
    summary = fly(
        args.scenario, Path(args.out), config_path=args.config, instance=args.instance,
        sitl_dir=Path(args.sitl_dir) if args.sitl_dir else None,
    )  # fmt: skip
    hold, solve = summary["hold_distance_error_m"], summary["mpc_solve_ms"]
    print(f"{summary['scenario']}: modes {' -> '.join(summary['modes'])}; hold RMS "
          f"{hold['rms']:.3f} m, max {hold['max']:.3f} m; MPC solve median "
          f"{solve['median']:.2f} ms; lockstep misses {summary['lockstep_misses']}")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
