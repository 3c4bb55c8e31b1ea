"""What the project's simulator does as a real firmware's physics, whichever interface it
answers on (PX4's simulator_mavlink: sim/firmware/px4_physics.py; ArduPilot SITL's JSON
backend: sim/firmware/ardupilot_physics.py).

``LockstepPhysics`` is one lockstep on a thread: the interface's loop steps the vehicle
(``sim.physics.vehicle.VehicleSim.step_motors``: walls, wall aerodynamics, ground effect, contacts,
the thrusters) under the firmware's newest outputs, then calls ``_after_step``, which feeds
the companion's own sensors (four TFMinis, the Pozyx tag: ``sim.sensor_rig.SensorRig``
pseudo-terminals, at their rates of simulated time), calls ``on_step(truth)`` and, where the
firmware does not pace itself, paces the simulated time to the wall clock (the companion
beside it is a real-time process).

``PhysicsWorld`` is a scenario's vehicle and world as that physics, with the companion's
sensor rig and the truth log: what `nwps sitl px4|ardupilot --physics nwps` flies.

Frames: body FRD, world local NED with its origin at the firmware's home.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field

from companion.logger import TickLog
from sensors.config import Config
from sim.interfaces import TruthState
from sim.physics.vehicle import X930, Airframe, RotorLayout, VehicleSim
from sim.scenario import Scenario
from sim.sensor_rig import LIDAR_PERIOD_S, SensorRig
from sim.sitl import TRUTH_COLUMNS, TRUTH_LOG_PERIOD_S, truth_row

# Behind the wall clock, the loop runs flat out until it has caught up: the firmware's clock
# (the simulated time) must keep its offset to the companion's. Only this far behind does it
# give up.
MAX_LAG_S = 1.0
X930_QUAD_ARM_M = 0.4475  # the X930's motor radius (sim/physics/vehicle.py Airframe), as a quad X


def x930_quad(airframe: Airframe = X930) -> RotorLayout:
    """The X930's thrust (an octocopter's) on a quad X of its radius, in the order both PX4
    (iris) and ArduCopter (FRAME_CLASS 1, FRAME_TYPE 1) number a quad X's motors: front right
    CCW, rear left CCW, front left CW, rear right CW."""
    return RotorLayout.quad_x(airframe, X930_QUAD_ARM_M)


@dataclass
class LinkStats:
    steps: int = 0
    controls: int = 0  # output messages taken from the firmware
    lockstep_misses: int = 0  # samples the firmware did not answer in time (PX4)
    lag_resets: int = 0  # times the loop fell MAX_LAG_S behind the wall clock
    max_lag_s: float = 0.0  # the furthest behind it has been (s)
    armed: bool = False
    connections: int = 0  # firmware starts (a restart connects again)
    dropped: dict[str, int] = field(default_factory=dict)  # malformed input, by reason
    resent: int = 0  # the same output frame again (ArduPilot's resend after 1 s)

    def drop(self, reason: str) -> None:
        self.dropped[reason] = self.dropped.get(reason, 0) + 1


class LockstepPhysics:
    """The shared part of a firmware's physics: the vehicle, the outputs it flies on
    (``motors`` 0..1 per rotor of ``layout``, ``thrusters`` -1..1 in [[vehicle.thrusters]]
    order), the thread, the sensors and the pacing. Subclasses implement ``_serve`` (the
    interface's loop, calling ``_after_step`` after each vehicle step) and ``_close``."""

    name = "physics"
    pace = True  # pace the simulated time to the wall clock (off where the firmware does)

    def __init__(
        self,
        vehicle: VehicleSim,
        layout: RotorLayout,
        *,
        sensors: SensorRig | None = None,
        on_step: Callable[[TruthState], None] | None = None,
    ):
        self.vehicle, self.layout = vehicle, layout
        self.sensors, self.on_step = sensors, on_step
        self.stats = LinkStats()
        self.uwb_wall_distance = math.nan  # the newest UWB fix's, m (sensors only)
        self.motors = [0.0] * len(layout.rotors)
        self.thrusters = [0.0] * len(vehicle.vehicle.thrusters)
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None
        self._wall0 = 0.0
        self._next_lidar = self._next_uwb = 0.0

    @property
    def state(self) -> TruthState:
        return self.vehicle.state

    def start(self):
        self._thread = threading.Thread(target=self._run, name=self.name, daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        with contextlib.suppress(OSError):
            self._close()

    def _run(self) -> None:
        try:
            self._serve()
        except (OSError, ValueError) as e:  # a bad command or a broken socket: say so
            if not self._stop.is_set():
                self.error = e

    def _serve(self) -> None:
        raise NotImplementedError

    def _close(self) -> None:
        raise NotImplementedError

    def _reset_outputs(self) -> None:
        """A (re)started firmware: no output until it sends its own."""
        self.motors = [0.0] * len(self.layout.rotors)
        self.thrusters = [0.0] * len(self.thrusters)

    def _begin_pacing(self) -> None:
        """The wall clock's origin for the simulated time from now on (a (re)connection)."""
        t = self.vehicle.t
        self._wall0 = time.monotonic() - t
        self._next_lidar = self._next_uwb = t

    def _after_step(self) -> None:
        """After a vehicle step: the companion's sensors when due, on_step, the pacing."""
        vehicle = self.vehicle
        t = vehicle.t
        if self.sensors is not None:
            state = vehicle.state
            if t >= self._next_lidar:
                self.sensors.emit_lidars(state.position_ned, state.attitude_rpy)
                self._next_lidar += LIDAR_PERIOD_S
            if t >= self._next_uwb:
                uwb = self.sensors.emit_uwb(state.position_ned, state.attitude_rpy, t)
                self.uwb_wall_distance = self.uwb_wall_distance if math.isnan(uwb) else uwb
                self._next_uwb += self.sensors.uwb_period_s
        if self.on_step is not None:
            self.on_step(vehicle.state)
        ahead = self._wall0 + t - time.monotonic()
        if ahead > 0:
            if self.pace:
                time.sleep(ahead)
        else:
            self.stats.max_lag_s = max(self.stats.max_lag_s, -ahead)
            if ahead < -MAX_LAG_S:
                self._wall0 -= ahead
                self.stats.lag_resets += 1


class PhysicsWorld:
    """A scenario's vehicle and world, and the companion's LIDARs and UWB tag on
    pseudo-terminals, as a firmware's physics (GNSS off): what `nwps sitl px4|ardupilot
    --physics nwps` flies in place of SIH or SITL's own quad. Listening from __init__;
    ``start()`` before the firmware starts."""

    def __init__(self, scenario: Scenario, config: Config, instance: int, firmware: str = "px4"):
        # here, not at the top: each physics module imports this one
        from sim.firmware.ardupilot_physics import JSON_PHYSICS_DT_S, ArduPilotJsonPhysics
        from sim.firmware.px4_physics import PHYSICS_DT_S, Px4Physics

        if firmware not in ("px4", "ardupilot"):
            raise ValueError(f"no nwps physics for {firmware!r}")
        self.firmware, self.config, self.wall = firmware, config, scenario.world.wall()
        self.vehicle = VehicleSim(
            config.vehicle, scenario.world, seed=scenario.seed,
            dt=PHYSICS_DT_S if firmware == "px4" else JSON_PHYSICS_DT_S,
            initial_position_ned=scenario.initial_position_ned,
            initial_yaw=scenario.initial_yaw_rad, wind=scenario.wind,
        )  # fmt: skip
        self.layout = x930_quad()
        self.sensors = SensorRig(config, scenario.world, scenario.seed)
        common = {"seed": scenario.seed, "sensors": self.sensors, "on_step": self._on_step}
        if firmware == "px4":
            self.physics = Px4Physics(self.vehicle, self.layout, instance=instance, gnss=False,
                                      **common)  # fmt: skip
        else:
            self.physics = ArduPilotJsonPhysics(self.vehicle, self.layout, instance=instance,
                                                **common)  # fmt: skip
        self.samples = 0
        self._log: TickLog | None = None
        self._scenario_time: Callable[[], float] = lambda: -1.0
        self._mode: Callable[[], str] = lambda: ""
        self._faults: Callable[[], str] = lambda: ""
        self._next_log = 0.0
        self._log_lock = threading.Lock()  # the lockstep thread writes, the runner closes

    def firmware_env(self) -> dict[str, str]:
        """The firmware's start environment (PX4: airframe none_iris, this vehicle's mixer)."""
        return self.physics.firmware_env(self.config.vehicle.mass_kg)

    def firmware_args(self) -> tuple[str, ...]:
        """Extra arguments of the firmware's start script (ArduPilot: --model JSON)."""
        return self.physics.firmware_args()

    def start(self) -> PhysicsWorld:
        self.physics.start()
        return self

    def record(
        self,
        path,
        *,
        scenario_time: Callable[[], float],
        mode: Callable[[], str],
        faults: Callable[[], str] = lambda: "",
    ):
        """truth.csv from now on (sim.sitl.TRUTH_COLUMNS, 50 Hz of simulated time)."""
        self._scenario_time, self._mode, self._faults = scenario_time, mode, faults
        self._log = TickLog(path, TRUTH_COLUMNS)

    def _on_step(self, truth: TruthState) -> None:
        if self._log is None or truth.t < self._next_log:
            return
        self._next_log = truth.t + TRUTH_LOG_PERIOD_S
        row = truth_row(truth, self.wall, time.monotonic(), self._scenario_time(),
                        self.physics.thrusters)  # fmt: skip
        row |= {"mode": self._mode(), "faults": self._faults(),
                "uwb_wall_distance_m": self.physics.uwb_wall_distance}  # fmt: skip
        with self._log_lock:
            if self._log is not None:
                self._log.write(row)
                self.samples += 1

    def close_log(self) -> None:
        with self._log_lock:
            log, self._log = self._log, None
        if log is not None:
            log.close()

    def close(self) -> None:
        self.physics.stop()
        self.close_log()
        self.sensors.close()
