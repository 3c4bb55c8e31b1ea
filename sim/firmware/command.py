"""`nwps sitl px4|ardupilot --out DIR [--scenario NAME|FILE] [--sitl-dir DIR]`: a scenario
flown by the real companion on a real autopilot's SITL, as a user would fly it.

1. The firmware starts from ``--sitl-dir`` (default ../shared/sitl) in DIR/firmware.
2. A ground station loads the project's parameter files over MAVLink (every name checked
   against the firmware's own list first: DIR/params.json), and the firmware restarts where
   they take effect only at boot.
3. The companion (`nwps run --virtual-world SCENARIO`) starts with the vehicle's configuration
   made to match the firmware's physics (its mass, hover thrust, EKF origin), and feeds the
   autopilot its vision.
4. Once the autopilot fuses the vision, the scripted pilot flies the scenario (sim/firmware/
   pilot.py), lands, and waits for the disarm; the companion is stopped with SIGINT, then
   the firmware.

DIR gets what `nwps sim` writes (truth.csv from the firmware's physics, companion/,
summary.json, PNGs) and autopilot.csv (the autopilot's own view: mode, armed, landed state,
its estimator's flags), statustext.log, and the firmware's own flight log in DIR/firmware.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
import tomllib
from pathlib import Path

import numpy as np
from pymavlink import mavutil

from companion.config import dump_toml, load_config
from companion.logger import TickLog
from companion.usage import UsageError
from sim.firmware.autopilots import AUTOPILOTS, PHYSICS
from sim.firmware.gcs import Gcs, GcsError
from sim.firmware.launch import Firmware, FirmwareError, default_sitl_dir
from sim.firmware.params import load_param_files
from sim.firmware.physics import PhysicsWorld
from sim.firmware.pilot import FirmwarePilot, PilotError
from sim.firmware.truth import TruthRecorder
from sim.plots import plot_sitl
from sim.scenario import Fault, Scenario, load_scenario, scenario_names
from sim.sitl import swap_devices
from sim.sitl_command import _events, _signal, _stop_companion
from sim.summary import read_csv, summarise
from sim.virtual_world import write_faults

DEFAULT_SCENARIO = "wall_hold"
FIRMWARE_FAULTS = (
    "companion_sigterm", "companion_sigkill", "rc_lost", "uwb_outage", "sensors_lost",
)  # fmt: skip
# The virtual world's sensors each silences (sim/virtual_world.py); sensors_lost leaves the
# companion without an estimate, so that it stops the vision: the autopilot's position is gone.
SILENCED = {"uwb_outage": ("uwb_outage",), "sensors_lost": ("uwb_outage", "lidar_dead")}
HEARTBEAT_TIMEOUT_S = 30.0
VISION_TIMEOUT_S = 45.0
AUTOPILOT_COLUMNS = [
    "t_mono", "t", "mode", "armed", "landed_state", "system_status", "ekf_flags",
    "pos_horiz_ratio", "vision_fused", "local_d", "local_vn", "local_ve",
]  # fmt: skip


class RunError(Exception):
    """The run could not go on; the message says where, and what the autopilot said."""


def _local(gcs: Gcs) -> dict:
    """The autopilot's local height and horizontal velocity (m, m/s; NED), NaN when stale."""
    local = gcs.newest("LOCAL_POSITION_NED", 0.5)
    if local is None:
        return {"local_d": math.nan, "local_vn": math.nan, "local_ve": math.nan}
    return {"local_d": local.z, "local_vn": local.vx, "local_ve": local.vy}


class AutopilotLog:
    """autopilot.csv: one row per estimator report (10 Hz asked), with the newest mode,
    armed, landed state, local height (the EKF's down, m: the companion's altitude hold flies
    on it) and horizontal velocity (what the MPC's rates start from); and statustext.log,
    every STATUSTEXT as it comes."""

    def __init__(self, gcs: Gcs, autopilot, out: Path, scenario_time):
        self.gcs, self.autopilot, self.scenario_time = gcs, autopilot, scenario_time
        self._log = TickLog(out / "autopilot.csv", AUTOPILOT_COLUMNS)
        self._texts = open(out / "statustext.log", "a", buffering=1)  # noqa: SIM115
        gcs.listen(autopilot.estimator_message, self._on_status)
        gcs.listen("STATUSTEXT", self._on_text)

    def _on_status(self, message, t: float) -> None:
        ap, gcs = self.autopilot, self.gcs
        hb = gcs.newest("HEARTBEAT")
        if self._log is None:
            return
        self._log.write({
            "t_mono": t, "t": self.scenario_time(), "mode": ap.mode(gcs),
            "armed": ap.armed(gcs), "landed_state": ap.landed_state(gcs),
            "system_status": -1 if hb is None else hb.system_status,
            "ekf_flags": message.flags, "pos_horiz_ratio": ap.horizontal_ratio(message),
            "vision_fused": ap.vision_fused(message), **_local(gcs),
        })  # fmt: skip

    def _on_text(self, message, t: float) -> None:
        if not self._texts.closed:
            self._texts.write(f"{t:.3f} {message.severity} {message.text}\n")

    def close(self) -> None:
        log, self._log = self._log, None
        if log is not None:
            log.close()
        self._texts.close()


def run_firmware(
    autopilot_name: str,
    scenario: str | Scenario,
    out: Path,
    *,
    sitl_dir: Path | None = None,
    config_path: Path | None = None,
    instance: int = 0,
    physics: str = "builtin",
) -> dict:
    """One flight on the real firmware; returns the summary (also DIR/summary.json).
    ``physics``: the firmware's own ("builtin": SIH, SITL's quad) or "nwps", the project's
    simulator as its physics (sim/firmware/physics.py: PX4's simulator_mavlink, ArduPilot
    SITL's JSON interface)."""
    if autopilot_name not in PHYSICS[physics]:
        raise UsageError(f"--physics {physics} is for {', '.join(PHYSICS[physics])} only")
    autopilot = PHYSICS[physics][autopilot_name]()
    config_path = Path(config_path or autopilot.config)
    config = load_config(config_path)
    reference = _reference(scenario) if isinstance(scenario, Scenario) else str(scenario)
    scenario = scenario if isinstance(scenario, Scenario) else load_scenario(scenario, config)
    if scenario.pilot is None:
        raise UsageError(f"{scenario.name} is a conveyor run: it has no flight to fly")
    silenced = [f.kind for f in scenario.faults if f.kind in SILENCED]
    if silenced and physics != "builtin":
        raise UsageError(f"--fault {silenced[0]}: the virtual world's sensors, --physics builtin")
    out.mkdir(parents=True, exist_ok=True)
    world = PhysicsWorld(scenario, config, instance, autopilot.name) if physics == "nwps" else None
    firmware = Firmware(autopilot.name, Path(sitl_dir or default_sitl_dir()), out / "firmware",
                        instance, world.firmware_env() if world else {},
                        args=world.firmware_args() if world else ())  # fmt: skip
    started = time.monotonic()
    gcs, summary_extra = None, {"physics": physics}
    try:
        if world is not None:
            world.start()  # PX4's start-up waits for its simulator, SITL's for its frames
        gcs, params, version = configure_firmware(firmware, autopilot, out)
        summary_extra["autopilot_firmware"] = version
        flown = _fly(firmware, autopilot, gcs, params, (scenario, reference), config_path, out,
                     world)  # fmt: skip
        summary_extra.update(flown)
    finally:
        if gcs is not None:
            gcs.close()
        firmware.stop()
        if world is not None:
            world.close()
            summary_extra |= _lockstep_figures(world)
    summary_extra["run_s"] = time.monotonic() - started
    figures = {**_autopilot_figures(out / "autopilot.csv"), **_fault_figures(out, scenario)}
    summary = summarise(
        out, scenario.name, _events(out / "companion" / "events.jsonl"),
        {**summary_extra, **figures},
        towards_wall=scenario.world.wall().normal,
    )  # fmt: skip
    plot_sitl(out)
    return summary


def _connect(firmware: Firmware, autopilot) -> Gcs:
    gcs = Gcs(firmware.gcs_url, bytewise_params=autopilot.bytewise_params,
              target_system=firmware.system_id)  # fmt: skip
    try:
        gcs.wait_for(lambda: gcs.newest("HEARTBEAT") is not None, HEARTBEAT_TIMEOUT_S,
                     f"{firmware.name} heartbeat on {firmware.gcs_url}")  # fmt: skip
    except GcsError as e:
        gcs.close()
        raise RunError(f"{e}; console: {firmware.console}") from None
    return gcs


def configure_firmware(firmware: Firmware, autopilot, out: Path):
    """Start, load the parameter files, restart if they take effect at boot, and load them
    again where some exist only after that restart (ArduPilot's VISO_*); returns the ground
    station, the parameters as the firmware now has them, its version."""
    autopilot.prepare(firmware)
    firmware.start()
    gcs = _connect(firmware, autopilot)
    for load in range(autopilot.param_passes):
        reports = load_param_files(gcs, autopilot.param_files, autopilot=autopilot.name)
        last = load == autopilot.param_passes - 1
        (out / "params.json").write_text(json.dumps([vars(r) for r in reports], indent=2))
        bad = [r.problems() for r in reports if not r.ok]
        if bad and last:
            gcs.close()
            raise RunError("parameters: " + "; ".join(bad))
        if autopilot.restart_after_params and load == 0:
            if autopilot.save_params_command:
                _save_params(gcs)
            _wait_until_settled(firmware.params_file)
            gcs.close()
            firmware.restart()
            gcs = _connect(firmware, autopilot)
    params = gcs.fetch_params()
    lost = _not_holding(params, reports)
    if lost:
        gcs.close()
        raise RunError(f"parameters not kept across the restart: {lost}")
    return gcs, params, _version(gcs, autopilot.name)


def _save_params(gcs: Gcs) -> None:
    """MAV_CMD_PREFLIGHT_STORAGE (write): PX4 saves changed parameters a moment after each
    change, and a stop in that moment would lose them."""
    result = gcs.command(mavutil.mavlink.MAV_CMD_PREFLIGHT_STORAGE, 1, timeout_s=6.0)
    if result != 0:
        raise RunError(f"saving the parameters refused (MAV_RESULT {result})")


def _wait_until_settled(path: Path, quiet_s: float = 2.5, timeout_s: float = 15.0) -> None:
    """Until the parameter file is written and has not changed for quiet_s. PX4 also saves
    on its own after changes (a short delay, at most one save every 2 s): stopped in such a
    save (seen in CI, after PREFLIGHT_STORAGE was acknowledged) it left parameters.bson
    empty, and restarted on its backup with every parameter at its default."""
    deadline, last, since = time.monotonic() + timeout_s, None, time.monotonic()
    while time.monotonic() < deadline:
        try:
            stat = path.stat()
            state = (stat.st_size, stat.st_mtime_ns)
        except FileNotFoundError:
            state = None
        if state != last:
            last, since = state, time.monotonic()
        elif state is not None and state[0] > 0 and time.monotonic() - since >= quiet_s:
            return
        time.sleep(0.1)
    raise RunError(f"{path} did not settle within {timeout_s:.0f} s (parameters not saved)")


def _not_holding(params: dict, reports) -> dict:
    """Names whose value the firmware does not hold as loaded: name -> (wanted, holds)."""
    wanted = {name: now for r in reports for name, (_, now) in r.changed.items()}
    return {
        name: (value, params[name][0])
        for name, value in wanted.items()
        if name in params and not math.isclose(value, params[name][0], abs_tol=1e-6)
    }


def _version(gcs: Gcs, name: str) -> str:
    """From AUTOPILOT_VERSION.flight_sw_version (major, minor, patch, type in its 4 bytes)."""
    try:
        gcs.command(512, 148)  # MAV_CMD_REQUEST_MESSAGE AUTOPILOT_VERSION
        gcs.wait_for(lambda: gcs.newest("AUTOPILOT_VERSION") is not None, 3.0, "version")
    except GcsError:
        return f"{name} (version not reported)"
    v = gcs.newest("AUTOPILOT_VERSION").flight_sw_version
    return f"{name} {v >> 24 & 0xFF}.{v >> 16 & 0xFF}.{v >> 8 & 0xFF}"


def _fly(firmware, autopilot, gcs: Gcs, params, scenario_and_ref, config_path, out,
         world: PhysicsWorld | None) -> dict:  # fmt: skip
    scenario, reference = scenario_and_ref
    for message_id, rate in autopilot.streams.values():
        gcs.request_interval(message_id, rate)
    companion = None

    def on_fault(kind: str) -> None:
        if kind in SILENCED:  # the companion's own virtual world makes its sensors
            write_faults(out / "companion", SILENCED[kind])
        elif companion is not None:
            _signal(companion, signal.SIGKILL if kind == "companion_sigkill" else signal.SIGTERM)

    types = {k: v[1] for k, v in params.items()}
    pilot = FirmwarePilot(scenario, gcs, autopilot, types, on_fault=on_fault)
    mode = lambda: autopilot.mode(gcs)  # noqa: E731
    if world is None:
        truth = TruthRecorder(gcs, autopilot.truth_message, scenario, load_config(config_path),
                              out / "truth.csv", scenario_time=pilot.scenario_time,
                              mode=mode, faults=pilot.active_faults)  # fmt: skip
        truth.keep_streaming()
    else:  # the simulator's own truth; the companion's sensors are its ptys
        world.record(out / "truth.csv", scenario_time=pilot.scenario_time, mode=mode,
                     faults=pilot.active_faults)  # fmt: skip
    log = AutopilotLog(gcs, autopilot, out, pilot.scenario_time)
    runtime = out / "companion.toml"
    runtime.write_text(_companion_config(config_path, firmware, autopilot, params, world))
    command = [sys.executable, "-m", "companion.cli", "run", "--config", str(runtime),
               "--log-dir", str(out / "companion")]  # fmt: skip
    command += ["--virtual-world", reference] if world is None else []
    with open(out / "companion.out", "w") as companion_log:
        companion = subprocess.Popen(command, stdout=companion_log, stderr=subprocess.STDOUT)
        disarmed = False
        try:
            _wait_for_vision(gcs, autopilot, companion, out, pilot)
            pilot.play(threading.Event())
            disarmed = pilot.land_and_disarm()
        except (GcsError, PilotError) as e:
            raise RunError(f"{e}; see {out}") from None
        finally:
            cpu_s = _stop_companion(companion)
            (truth.close if world is None else world.close_log)()
            log.close()
    return {
        "companion_exit_code": companion.returncode,
        "companion_cpu_s": cpu_s,
        "disarmed_at_end": disarmed,
        "pilot_actions": pilot.log,
        "truth_samples": (truth if world is None else world).samples,
    }


def _wait_for_vision(gcs: Gcs, autopilot, companion: subprocess.Popen, out: Path, pilot) -> None:
    """Until the autopilot fuses the vision, the transmitter on with the sticks at the start
    (ArduPilot checks the throttle at arming against what it has been receiving)."""
    deadline = time.monotonic() + VISION_TIMEOUT_S
    while not autopilot.ready(gcs):
        if _exited(companion):
            raise GcsError(f"the companion exited: see {out}/companion.out")
        if time.monotonic() > deadline:
            raise GcsError(f"the autopilot fused no vision within {VISION_TIMEOUT_S:.0f} s")
        pilot.hold_sticks(0.2)


def _exited(process: subprocess.Popen) -> bool:
    """Whether it has exited, leaving it unreaped (Popen.poll would reap it, and the CPU time
    _stop_companion reads with os.wait4 would be lost)."""
    info = os.waitid(os.P_PID, process.pid, os.WEXITED | os.WNOHANG | os.WNOWAIT)
    return info is not None


def _reference(scenario: Scenario) -> str:
    """How the companion's --virtual-world finds the scenario: its name if it is one of
    sim/scenarios, else its file."""
    return scenario.name if scenario.name in scenario_names() else scenario.source


def _companion_config(config_path: Path, firmware: Firmware, autopilot, params,
                      world: PhysicsWorld | None = None) -> str:  # fmt: skip
    """The vehicle's configuration with what the firmware's physics dictates swapped in (and
    the simulator's ptys for its LIDARs and UWB when the physics is ours)."""
    data = tomllib.loads(config_path.read_text())
    if world is not None:
        swap_devices(data, world.sensors)
    for section, values in autopilot.companion_vehicle(params).items():
        _merge(data.setdefault(section, {}), values)
    link = {"url": firmware.companion_url, "connect_timeout_s": 30.0,
            **autopilot.companion_link(params)}  # fmt: skip
    data["link"] = {**data.get("link", {}), **link}
    return dump_toml(data)


def _merge(into: dict, values: dict) -> None:
    for key, value in values.items():
        if isinstance(value, dict):
            _merge(into.setdefault(key, {}), value)
        else:
            into[key] = value


def _lockstep_figures(world: PhysicsWorld) -> dict:
    physics = world.physics
    s = physics.stats
    end = {"thruster_pwm_end_us": list(physics.thruster_pwm_us)} if physics.thruster_pwm_us else {}
    return end | {"lockstep": {"samples": s.steps, "misses": s.lockstep_misses,
                         "lag_resets": s.lag_resets, "max_lag_s": s.max_lag_s,
                         "connections": s.connections, "dropped": dict(s.dropped),
                         "resent": s.resent},
            "simulated_s": world.vehicle.t}  # fmt: skip


def _autopilot_figures(path: Path) -> dict:
    """From autopilot.csv: time in the air, the fraction of airborne estimator reports that
    fused the vision, the modes the autopilot went through."""
    if not path.exists():
        return {}
    log = read_csv(path)
    t, in_air = log["t_mono"], log["landed_state"] == 2
    dt = np.diff(t, append=t[-1] if len(t) else 0.0)
    fused = log["vision_fused"][in_air] if len(t) else np.array([])
    return {
        "airborne_s": float(dt[in_air].sum()),
        "ekf_vision_fused_fraction": float(fused.mean()) if fused.size else float("nan"),
        "autopilot_modes": _entered(log["mode"]),
    }


def _fault_figures(out: Path, scenario: Scenario) -> dict:
    """After the first fault, from the truth: the modes the autopilot went through (with the
    seconds after the fault each began), how far the vehicle moved horizontally from where it
    was, and the tool's least clearance to the wall."""
    if not scenario.faults:
        return {}
    fault = scenario.faults[0]
    truth = read_csv(out / "truth.csv")
    after = truth["t"] >= fault.t
    if not after.any():
        return {"fault": fault.kind, "fault_t": fault.t}
    t, modes = truth["t"][after], [m for m, a in zip(truth["mode"], after, strict=True) if a]
    north, east = truth["n"][after], truth["e"][after]
    entered = [(m, round(float(t[i] - fault.t), 2)) for i, m in enumerate(modes)
               if i == 0 or modes[i - 1] != m]  # fmt: skip
    return {
        "fault": fault.kind,
        "fault_t": fault.t,
        "modes_after_fault": entered,
        "drift_after_fault_m": float(np.max(np.hypot(north - north[0], east - east[0]))),
        "min_tool_clearance_after_fault_m": float(np.nanmin(truth["tool_clearance_m"][after])),
    }


def _entered(modes) -> list[str]:
    return [m for i, m in enumerate(modes) if i == 0 or modes[i - 1] != m]


def parse_fault(text: str) -> Fault:
    """KIND@T (s, scenario time), one of FIRMWARE_FAULTS, lasting to the end."""
    kind, _, at = text.partition("@")
    try:
        t = float(at)
    except ValueError:
        t = math.nan
    if kind not in FIRMWARE_FAULTS or not math.isfinite(t) or t < 0:
        raise UsageError(f"--fault {text!r}: expected KIND@T, KIND one of {FIRMWARE_FAULTS}")
    return Fault(t, kind)


def _interrupt(signum, frame):
    """SIGTERM as Ctrl-C: run_firmware's clean-up runs (by default SIGTERM ended the runner
    at once and left the firmware and the companion running)."""
    raise KeyboardInterrupt(f"signal {signum}")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="nwps sitl",
        description="fly a scenario with the real companion on a real autopilot SITL "
        "(PX4 v1.16 SIH or ArduCopter), writing summary.json and plots to --out",
    )
    parser.add_argument("autopilot", choices=sorted(AUTOPILOTS))
    parser.add_argument("--out", type=Path, required=True, help="run directory")
    parser.add_argument("--scenario", default=DEFAULT_SCENARIO,
                        help=f"one of: {', '.join(scenario_names())}, or a file")  # fmt: skip
    parser.add_argument(
        "--sitl-dir",
        type=Path,
        default=None,
        help=f"the SITL builds and start scripts (default {default_sitl_dir()})",
    )
    parser.add_argument("--config", type=Path, default=None, help="vehicle configuration")
    parser.add_argument("--instance", type=int, default=0, help="SITL instance (ports)")
    parser.add_argument("--fault", action="append", default=[], metavar="KIND@T",
                        help="a fault at scenario time T s, e.g. companion_sigkill@14; one of: "
                        + ", ".join(FIRMWARE_FAULTS))  # fmt: skip
    parser.add_argument("--physics", choices=sorted(PHYSICS), default="builtin",
                        help="builtin: the firmware's own (PX4 SIH, ArduCopter SITL's quad: no "
                        "thrusters); nwps: the project's simulator (walls, thrusters, sensor "
                        "models) as the firmware's physics (PX4's simulator_mavlink, "
                        "ArduPilot SITL's JSON interface)")  # fmt: skip
    args = parser.parse_args(argv)
    config = (
        args.config or PHYSICS[args.physics].get(args.autopilot, AUTOPILOTS[args.autopilot]).config
    )
    scenario = load_scenario(args.scenario, load_config(config))
    scenario = dataclasses.replace(scenario, faults=tuple(map(parse_fault, args.fault)))
    signal.signal(signal.SIGTERM, _interrupt)  # stop the firmware and the companion too
    try:
        summary = run_firmware(args.autopilot, scenario, args.out, sitl_dir=args.sitl_dir,
                               config_path=args.config, instance=args.instance,
                               physics=args.physics)  # fmt: skip
    except (RunError, FirmwareError) as e:
        raise UsageError(str(e)) from None
    print(json.dumps(summary, indent=2))
    return 0
