"""Real-time SITL: the simulated vehicle behind the same seams as hardware.

``SitlWorld`` runs, in real time in one thread, the vehicle physics, the mock autopilot on
loopback UDP (PX4, or ArduCopter with ``[link].autopilot = "ardupilot"``, which then flies with
the parameters of sitl_configs/ardupilot_nwps.parm that the mock models), the four TFMinis and
the Pozyx tag as pseudo-terminals speaking their own byte protocols, the scripted RC
transmitter, and a ground station that arms, takes off and lands when the scenario says so.
The companion runs beside it as its own process, with a configuration that differs from the
vehicle's only in the serial paths and the link URL.
"""

from __future__ import annotations

import functools
import math
import threading
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from companion.config import CompanionConfig, dump_toml
from companion.logger import TickLog
from companion.param_files import load_param_file
from sim.faults import FaultInjector
from sim.ground_station import GroundStation
from sim.interfaces import RotorCommand, TruthState
from sim.mocks.ardupilot import MockArduPilot
from sim.mocks.px4 import MockPx4
from sim.physics.vehicle import VehicleSim
from sim.physics.world import Plane
from sim.scenario import Scenario
from sim.sensor_rig import LIDAR_PERIOD_S, SensorRig
from sim.thruster_board_device import SimulatedThrusterBoard

TRUTH_LOG_PERIOD_S = 0.02
ARDUPILOT_PARM = Path(__file__).resolve().parent.parent / "sitl_configs" / "ardupilot_nwps.parm"

TRUTH_COLUMNS = [
    "t_mono", "t", "n", "e", "d", "vn", "ve", "vd", "roll", "pitch", "yaw",
    "wall_distance_m", "tool_clearance_m", "contact", "contact_speed_mps",
    "f1", "f2", "f3", "f4", "u1", "u2", "u3", "u4", "mode", "uwb_wall_distance_m", "faults",
]  # fmt: skip


def mock_autopilot(config: CompanionConfig):
    """The mock for [link].autopilot: a MockPx4, or a MockArduPilot constructor with the
    project's ArduPilot parameter file loaded (the parameters it models)."""
    if config.link.autopilot != "ardupilot":
        return MockPx4
    known = MockArduPilot.DEFAULT_PARAMS
    params = {p.name: p.value for p in load_param_file(ARDUPILOT_PARM) if p.name in known}
    return functools.partial(MockArduPilot, params=params)


def runtime_config(
    base_path: Path, link_url: str, sensors: SensorRig | None, board_path: str | None = None
) -> str:
    """The vehicle's configuration (TOML) with the simulated devices' pseudo-terminals and
    the autopilot's URL swapped in: what the companion runs with beside a simulator."""
    data = swap_devices(tomllib.loads(Path(base_path).read_text()), sensors, board_path)
    data.setdefault("link", {})["url"] = link_url
    return dump_toml(data)


def swap_devices(data: dict, sensors: SensorRig | None, board_path: str | None = None) -> dict:
    """A configuration's device paths (LIDARs, UWB, thruster board) set to the simulated
    devices' (in place; returned)."""
    if sensors is not None:
        for lidar, path in zip(data["lidars"], sensors.lidar_paths, strict=True):
            lidar["port"] = path
        data["uwb"]["port"] = sensors.pozyx.path
    if board_path is not None:
        data["thruster_output"]["board_port"] = board_path
    return data


def truth_row(
    truth: TruthState, wall: Plane, t_mono: float, scenario_t: float, commands: Sequence[float]
) -> dict:
    """A truth.csv row from the vehicle's state (mode, UWB and faults are the caller's)."""
    p = np.array(truth.position_ned)
    forces = list(truth.thruster_forces_n) + [math.nan] * 4
    (vn, ve, vd), (roll, pitch, yaw) = truth.velocity_ned, truth.attitude_rpy
    return {
        "t_mono": t_mono, "t": scenario_t,
        "n": p[0], "e": p[1], "d": p[2], "vn": vn, "ve": ve, "vd": vd,
        "roll": roll, "pitch": pitch, "yaw": yaw,
        "wall_distance_m": wall.signed_distance(p),
        "tool_clearance_m": wall.signed_distance(np.array(truth.tool_tip_ned)),
        "contact": truth.contact, "contact_speed_mps": truth.contact_speed_mps,
        "f1": forces[0], "f2": forces[1], "f3": forces[2], "f4": forces[3],
        **{f"u{i + 1}": u for i, u in enumerate(commands)},
        "mode": "", "uwb_wall_distance_m": math.nan, "faults": "",
    }  # fmt: skip


class SitlError(Exception):
    """The SITL run cannot go on (the companion never came up)."""


class SitlWorld:
    """``sensors=False`` leaves the LIDARs and the UWB out: the companion's virtual-world
    bridge (``nwps run --virtual-world``) synthesises them from the autopilot's telemetry."""

    def __init__(
        self,
        scenario: Scenario,
        config: CompanionConfig,
        out_dir: Path,
        *,
        seed: int | None = None,
        sensors: bool = True,
    ):
        self.scenario, self.config = scenario, config
        seed = scenario.seed if seed is None else seed
        self.world = scenario.world
        self.wall = self.world.wall()
        self.vehicle = VehicleSim(
            config.vehicle,
            self.world,
            seed=seed,
            initial_position_ned=scenario.initial_position_ned,
            initial_yaw=scenario.initial_yaw_rad,
            wind=scenario.wind,
        )
        self.output = config.thruster_output
        self.board = None
        if self.output.backend == "board":  # the paper's dedicated thruster microcontroller
            self.board = SimulatedThrusterBoard(watchdog_s=self.output.board_watchdog_s).start()
        self.autopilot = mock_autopilot(config)(
            vehicle_step=self._step_vehicle,
            listen_port=0,
            mass_kg=self.vehicle.mass,
            n_thrusters=len(config.vehicle.thrusters),
            dt=self.vehicle.dt,
            rest_height_m=self.vehicle.airframe.rest_height_m,
            seed=seed,
        )
        self.sensors = SensorRig(config, self.world, seed) if sensors else None
        self.injector = FaultInjector(self.world, self.vehicle, self.sensors, out_dir / "dev", seed)
        self._tool = np.array(config.vehicle.tool_tip_m)
        self.truth_log = TickLog(out_dir / "truth.csv", TRUTH_COLUMNS)
        self.uwb_wall_distance = math.nan
        self.gcs = None
        self.scenario_start: float | None = None
        self._vision_since: float | None = None
        self._faults: list = []

    # --- the companion's view ---------------------------------------------------------------

    def runtime_config(self, base_path: Path, log_url_port: int | None = None) -> str:
        """The vehicle's configuration with the ptys and the mock's port swapped in (TOML)."""
        board = None if self.board is None else self.board.path
        return runtime_config(
            base_path, f"udpout://127.0.0.1:{self.autopilot.port}", self.sensors, board
        )

    def _step_vehicle(self, rotor: RotorCommand, actuators: list[float]) -> TruthState:
        """The thrusters follow the board when there is one, else the autopilot's actuator
        outputs (MAV_CMD_DO_SET_ACTUATOR); the mock zeroes those while disarmed."""
        thrusters = actuators if self.board is None else list(self.board.commands)
        return self.vehicle.step(rotor, self.injector.thrusters(thrusters))

    # --- the simulation ---------------------------------------------------------------------

    def run(
        self, stop: threading.Event, on_progress=None, on_fault=None, *, wait_for_vision_s=30.0
    ):
        """Real time until the scenario's duration or ``stop``; the mock steps the vehicle.

        The scenario's clock starts once the companion's vision estimates have reached the
        autopilot for a second (its start-up takes a few seconds); the world runs before that
        too, with the vehicle on the ground, so the companion sees live sensors from the start.
        Faults the world cannot inject itself (signals to the companion) go to ``on_fault``.
        """
        start = time.monotonic()
        self.gcs = GroundStation(f"udpout:127.0.0.1:{self.autopilot.port}")
        self.scenario_start = None
        deadline = start + wait_for_vision_s
        sensors = self.sensors
        next_lidar = next_uwb = next_log = next_rc = next_heartbeat = 0.0
        actions = list(self.scenario.actions)
        while not stop.is_set():
            now = time.monotonic()
            t = now - start
            self.autopilot.tick(t)
            truth = self.vehicle.state
            if self.scenario_start is None:
                if self._vision_flowing(t):
                    self.scenario_start = t
                elif now > deadline:
                    raise SitlError(
                        f"no vision estimates from the companion within {wait_for_vision_s:.0f} s"
                    )
            scenario_t = -1.0 if self.scenario_start is None else t - self.scenario_start
            if scenario_t >= self.scenario.duration_s:
                break
            self._apply_faults(scenario_t, on_fault)
            if sensors is not None and t >= next_lidar:
                dead = frozenset(f.index for f in self._faults if f.kind == "lidar_dead")
                sensors.emit_lidars(truth.position_ned, truth.attitude_rpy, dead)
                next_lidar += LIDAR_PERIOD_S
            if sensors is not None and t >= next_uwb:
                outage = self._active("uwb_outage")
                uwb = sensors.emit_uwb(truth.position_ned, truth.attitude_rpy, t, outage)
                self.uwb_wall_distance = self.uwb_wall_distance if math.isnan(uwb) else uwb
                next_uwb += sensors.uwb_period_s
            if t >= next_rc and self.scenario.pilot is not None and not self._active("rc_lost"):
                channels = self.scenario.pilot.channels_at(max(scenario_t, 0.0))
                self.autopilot.set_rc_channels(t, self.injector.rc_channels(channels, scenario_t))
                next_rc += 0.02
            if t >= next_heartbeat:
                self.gcs.heartbeat()
                next_heartbeat += 1.0
            while actions and scenario_t >= actions[0].t:
                self.gcs.send_action(actions.pop(0))
            if t >= next_log:
                self._log(truth, now, scenario_t)
                next_log += TRUTH_LOG_PERIOD_S
                if on_progress is not None and scenario_t >= 0:
                    on_progress(scenario_t, self.scenario.duration_s)
            self.autopilot.wait(min(next_lidar, next_log) - (time.monotonic() - start))

    def _active(self, kind: str, index: int | None = None) -> bool:
        return any(f.kind == kind and (index is None or f.index == index) for f in self._faults)

    def _apply_faults(self, t: float, on_fault) -> None:
        """Which faults are active at scenario time t; one-off faults fire on their start."""
        active = [f for f in self.scenario.faults if f.active(t)]
        for fault in active:
            if fault not in self._faults:
                if fault.kind == "pilot_takeover":
                    self.autopilot.pilot_takeover(self.autopilot.t)
                elif fault.kind.startswith("companion_") and on_fault is not None:
                    on_fault(fault.kind)
        self._faults = active
        self.injector.update(active, t)
        self.autopilot.set_link_muted(self._active("link_lost"))

    def _vision_flowing(self, t: float) -> bool:
        """The autopilot has had vision estimates for a second (its position became valid)."""
        fresh = self.autopilot.estimator.vision_fresh(t)
        if not fresh:
            self._vision_since = None
            return False
        self._vision_since = self._vision_since or t
        return t - self._vision_since >= 1.0

    def _log(self, truth: TruthState, t_mono: float, scenario_t: float) -> None:
        row = truth_row(truth, self.wall, t_mono, scenario_t, self._thruster_commands())
        row |= {
            "faults": " ".join(f.kind for f in self._faults),
            "mode": self.autopilot.mode_name,
            "uwb_wall_distance_m": self.uwb_wall_distance,
        }
        self.truth_log.write(row)

    def _thruster_commands(self) -> tuple[float, ...]:
        return tuple(
            self.autopilot.thruster_commands if self.board is None else self.board.commands
        )

    def close(self) -> None:
        if self.sensors is not None:
            self.sensors.close()
        if self.board is not None:
            self.board.close()
        self.autopilot.close()
        if self.gcs is not None:
            self.gcs.close()
        self.truth_log.close()
