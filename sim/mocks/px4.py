"""A mock PX4 autopilot speaking MAVLink 2 (pymavlink) on loopback UDP.

Enough of PX4's behaviour that the companion, through real MAVSDK and pymavlink, cannot tell it
from a PX4 SITL: HEARTBEAT with PX4 custom modes, the requests MAVSDK makes at connection
(AUTOPILOT_VERSION, HOME_POSITION, message intervals, parameters), COMMAND_LONG/COMMAND_INT
with acks, PX4's OFFBOARD rules, external vision fused into its own position estimate (with no
GNSS it has no horizontal position without vision), and its own flight modes flying the vehicle
by tilting with the main rotors: a cascade position P -> velocity PI -> acceleration -> tilt
and collective thrust (a RotorCommand for the simulated vehicle).

It is driven by a clock it is given: ``tick(now_s)`` does all that is due at ``now_s``
(simulated or real time); ``run_realtime(stop)`` is the loop for real time. The vehicle is a
callback ``vehicle_step(rotor, thruster_commands) -> TruthState`` that advances it by ``dt``.
Frames: world local NED, body FRD, angles in rad; MAVLink's own units only on the wire.

MockPx4 here is the state and the tick; each of its responsibilities is a mixin in its own
module of sim/mocks/, sharing the state MockPx4.__init__ sets up: the link (link.py), the
commands (commands.py), the parameters (parameters.py), what it sends (telemetry.py), the
estimator and its inputs (estimation.py; its attitude error: attitude_error.py), the flight
control (control.py) and the failsafes and land detector (supervision.py).
"""

from __future__ import annotations

import argparse
import math
import sys
import threading
import time
from collections import Counter
from collections.abc import Callable, Mapping, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from companion.config import load_config
from sensors.config import ConfigError
from sensors.geometry import GRAVITY_MPS2, rotation_from_rpy, wrap_angle
from sim.interfaces import RotorCommand, TruthState
from sim.mocks.attitude_error import NO_ATTITUDE_ERROR, AttitudeError, AttitudeErrorParams
from sim.mocks.commands import CommandsMixin
from sim.mocks.control import AttitudeSetpoint, ControlMixin, Setpoint
from sim.mocks.estimation import HEIGHT_SENSOR_PERIOD_S, IMU_BIAS_MPS2, EstimationMixin, Estimator
from sim.mocks.link import LinkMixin
from sim.mocks.parameters import DEFAULT_PARAMS, ParametersMixin
from sim.mocks.px4_modes import Px4Mode
from sim.mocks.supervision import SupervisionMixin
from sim.mocks.telemetry import (
    CAPABILITIES,
    DEFAULT_RATES_HZ,
    FLIGHT_SW_VERSION,
    HIGHRES_IMU_NOISE_MPS2,
    TelemetryMixin,
)
from sim.physics.vehicle import X930, VehicleSim, rng_for
from sim.physics.world import paper_lab


class MockPx4(
    LinkMixin,
    CommandsMixin,
    ParametersMixin,
    TelemetryMixin,
    EstimationMixin,
    ControlMixin,
    SupervisionMixin,
):
    """A PX4-flavoured autopilot on ``udpin:127.0.0.1:listen_port`` (sysid 1, compid 1).

    It sends to every peer heard from in the last 5 s, and to ``127.0.0.1:companion_port``
    if given (as PX4 sends to 14540 before anyone talks). ``listen_port=0`` picks a free port
    (``.port``). ``vehicle_step`` advances the vehicle by ``dt`` s; None means no vehicle (a
    vehicle at rest at the origin, for link tests). ``params`` overrides DEFAULT_PARAMS.
    ``mass_kg`` turns accelerations into thrust (N): thrust 1.0 is weight / MPC_THR_HOVER.
    ``rest_height_m`` is the height of the body origin above the floor (down = 0) when standing
    on the gear: the rangefinder and the land detector measure from there.
    ``for_vehicle(vehicle_sim, ...)`` takes mass, thruster count, dt and rest height from it.
    ``attitude_error``: how far its attitude estimate wanders from the truth (AttitudeErrorParams;
    PX4_SIH_ATTITUDE_ERROR is the real PX4 SIH's, measured; default the class's ATTITUDE_ERROR,
    none). ``accel_noise_mps2``: the streamed accelerometer's white noise per body axis
    (PX4_SIH_ACCEL_NOISE_MPS2 is the real SIH's; default the class's ACCEL_NOISE_MPS2).

    Records for tests: ``received`` (message counts by type), ``dropped`` (reasons), ``stalls``,
    ``actuator_commands`` (last DO_SET_ACTUATOR params 1-4), ``thruster_commands``,
    ``mode_history`` [(t, mode)], ``statustexts`` [(t, text)], ``acks`` [(t, command, result)].

    Subclasses for other autopilots (sim/mocks/ardupilot.py) override the class attributes and
    the hooks marked "flavour hook": the identity on the wire, the mode encoding and rules, the
    parameter table, vision and RC handling, and the offboard-loss behaviour. ``mode`` is
    always the PX4 mode whose behaviour is flown; ``mode_name`` is what the autopilot calls it.

    Here: the state (all of it set up in ``__init__``, the mixins' too), driving it (``tick``,
    ``run_realtime``), the mode and arming changes, and the vehicle step.
    """

    DEFAULT_PARAMS: Mapping[str, int | float] = DEFAULT_PARAMS
    DEFAULT_RATES_HZ: Mapping[str, float] = DEFAULT_RATES_HZ  # 0: only on request
    ACCEL_NOISE_MPS2 = HIGHRES_IMU_NOISE_MPS2  # white noise of the streamed accelerometer
    AUTOPILOT = mavlink.MAV_AUTOPILOT_PX4
    # Off unless asked for (attitude_error=PX4_SIH_ATTITUDE_ERROR): the tests written against
    # an exact attitude (wall ends, multipath, level thruster flights) are not re-derived yet.
    ATTITUDE_ERROR = NO_ATTITUDE_ERROR
    CAPABILITIES = CAPABILITIES
    FLIGHT_SW_VERSION = FLIGHT_SW_VERSION

    def __init__(
        self,
        *,
        vehicle_step: Callable[[RotorCommand, list[float]], TruthState] | None,
        listen_port: int,
        companion_port: int | None = None,
        params: Mapping[str, float] | None = None,
        mass_kg: float = 4.5,
        n_thrusters: int = 4,
        dt: float = 0.002,
        seed: int = 0,
        initial_mode: Px4Mode = Px4Mode.POSCTL,
        rest_height_m: float = X930.rest_height_m,
        attitude_error: AttitudeErrorParams | None = None,
        accel_noise_mps2: tuple[float, float, float] | None = None,
    ):
        self.params: dict[str, int | float] = dict(self.DEFAULT_PARAMS)
        for name, value in (params or {}).items():
            if name not in self.DEFAULT_PARAMS:
                raise ValueError(f"mock autopilot: unknown parameter {name!r}")
            kind = int if isinstance(self.DEFAULT_PARAMS[name], int) else float
            self.params[name] = kind(value)
        self._vehicle_step = vehicle_step
        self.mass_kg, self.dt, self.rest_height_m = mass_kg, dt, rest_height_m
        self._rng = np.random.default_rng(seed)
        # A MEMS accelerometer as the EKF sees it after calibration: a small constant bias
        # per axis and white noise (so the velocity it feeds the companion is not the truth's).
        self._imu_bias = self._rng.normal(0.0, IMU_BIAS_MPS2, 3)
        # Its own stream: whether the companion asks for the IMU leaves the flight unchanged.
        self._accel_message_rng = rng_for(seed, "accelerometer message")
        self._accel_noise = np.array(accel_noise_mps2 or (self.ACCEL_NOISE_MPS2,) * 3, float)
        self._accel_sample: int | None = None  # the accelerometer sample's index, its noise
        self._accel_draws = (np.zeros(3), np.zeros(3))
        self._attitude_error = AttitudeError(
            attitude_error or self.ATTITUDE_ERROR, rng_for(seed, "attitude estimate")
        )

        self._open_link(listen_port, companion_port)

        self.received: Counter[str] = Counter()
        self.dropped: Counter[str] = Counter()
        self.mode_history: list[tuple[float, Px4Mode]] = [(0.0, initial_mode)]
        self.statustexts: list[tuple[float, str]] = []
        self.acks: list[tuple[float, int, int]] = []
        self.senders: set[tuple[int, int]] = set()  # (system, component) ids heard from
        self.actuator_commands: tuple[float, ...] = (math.nan,) * 4
        self.thruster_commands: list[float] = [0.0] * n_thrusters
        self.stalls = 0  # real-time loop stalls skipped by run_realtime

        self.t = 0.0  # the mock's clock (s): the time of the last vehicle step
        self.truth = TruthState(
            0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0),
            (0.0,) * n_thrusters, (0.0, 0.0, 0.0), False, 0.0, 0.0,
        )  # fmt: skip
        self.estimator = Estimator()
        self.mode = initial_mode
        self.armed = False
        self.rotor_command = RotorCommand(0.0, 0.0, 0.0, 0.0)
        self.home_ned = np.zeros(3)
        self._range_m = 0.0
        self._accel = np.zeros(3)  # the truth's acceleration over the last step (NED)
        self._next_height_t = 0.0
        self._height_unset = True
        self._landed_since: float | None = 0.0
        self._airborne = False
        self._hold = np.full(3, math.nan)
        self._yaw_sp = 0.0
        self._vel_integral = np.zeros(3)
        self._takeoff_target = np.full(3, math.nan)
        self._rc: tuple[int, ...] = ()
        self._rc_t = -math.inf
        self._offboard_sp: Setpoint | AttitudeSetpoint | None = None
        self._offboard_yaw_rate = math.nan
        self._sp_t = -math.inf
        self._sp_stream_start = math.inf
        self._stream_period = {n: self._default_period(n) for n in self.DEFAULT_RATES_HZ}
        self._next_send = dict.fromkeys(self.DEFAULT_RATES_HZ, 0.0)
        self._handlers: dict[str, Callable] = {
            "COMMAND_LONG": self._on_command_long,
            "COMMAND_INT": self._on_command_int,
            "SET_MODE": self._on_set_mode,
            "PARAM_REQUEST_LIST": self._on_param_request_list,
            "PARAM_REQUEST_READ": self._on_param_request_read,
            "PARAM_SET": self._on_param_set,
            "SET_ATTITUDE_TARGET": self._on_set_attitude_target,
            "SET_POSITION_TARGET_LOCAL_NED": self._on_set_position_target_local_ned,
            "VISION_POSITION_ESTIMATE": self._on_vision_position_estimate,
            "ODOMETRY": self._on_odometry,
            "RC_CHANNELS_OVERRIDE": self._on_rc_channels_override,
            "TIMESYNC": self._on_timesync,
        }
        self._commands: dict[int, Callable[[tuple[float, ...], float], int]] = {
            mavlink.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm_disarm,
            mavlink.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            mavlink.MAV_CMD_NAV_LAND: self._cmd_land,
            mavlink.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            mavlink.MAV_CMD_DO_SET_ACTUATOR: self._cmd_set_actuator,
            mavlink.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_request_capabilities,
            mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_set_message_interval,
            mavlink.MAV_CMD_GET_HOME_POSITION: self._cmd_get_home_position,
        }

    def tick(self, now_s: float) -> None:
        """Do everything due at now_s (s, the mock's clock): receive, fly, send."""
        self._writer.now = now_s
        self._receive(now_s)
        while self.t + self.dt <= now_s + 1e-9:
            self._step()
        self._send_streams(now_s)

    def run_realtime(self, stop: threading.Event) -> None:
        """tick() against the wall clock until stop is set. A stall longer than 0.25 s is
        skipped rather than caught up, so the vehicle never runs faster than real time."""
        start = time.monotonic()
        while not stop.is_set():
            now = time.monotonic() - start
            if now - self.t > 0.25:
                start += now - self.t - self.dt
                now = self.t + self.dt
                self.stalls += 1
            self.tick(now)
            self.wait(self.t + self.dt - (time.monotonic() - start))

    def pilot_takeover(self, t: float) -> None:
        """The pilot flicks the autopilot's own mode switch to POSCTL (as COM_RC_OVERRIDE or a
        mode change from the transmitter does on PX4), whatever the companion wants."""
        self._set_mode(t, Px4Mode.POSCTL, "Pilot took over")

    def set_rc_channels(self, t: float, channels: Sequence[int]) -> None:
        """The pilot's transmitter at time t: channel values in us (index 0 = channel 1)."""
        self._rc, self._rc_t = tuple(int(c) for c in channels), t

    @property
    def mode_name(self) -> str:
        return self._mode_label(self.mode)

    def _mode_label(self, mode: Px4Mode) -> str:
        """Flavour hook: the autopilot's name for a mode flown."""
        return mode.name

    @property
    def max_thrust_n(self) -> float:
        return self.mass_kg * GRAVITY_MPS2 / float(self._param("MPC_THR_HOVER"))

    @property
    def landed(self) -> bool:
        return self._landed_since is not None

    def _set_mode(self, t: float, mode: Px4Mode, why: str = "") -> None:
        if mode == self.mode:
            return
        self.mode = mode
        self.mode_history.append((t, mode))
        self._hold[:] = math.nan
        self._yaw_sp = self.attitude_estimate[2]
        if mode == Px4Mode.AUTO_TAKEOFF:
            self._takeoff_target = self.estimator.position.copy()
            self._takeoff_target[2] -= float(self._param("MIS_TAKEOFF_ALT"))
        self._statustext(t, f"{why}{': ' if why else ''}mode {self._mode_label(mode)}")

    def _statustext(self, t: float, text: str, severity: int = mavlink.MAV_SEVERITY_INFO) -> None:
        self.statustexts.append((t, text))
        self._mav.statustext_send(severity, text.encode()[:50])

    def _arm(self, t: float, armed: bool, why: str) -> None:
        self.armed = armed
        self._vel_integral[:] = 0.0
        self._hold[:] = math.nan
        self._yaw_sp = self.attitude_estimate[2]
        if armed:
            self.home_ned = self.estimator.position.copy()
        self._statustext(t, f"{'Armed' if armed else 'Disarmed'} {why}".strip())

    def _step(self) -> None:
        t = self.t + self.dt
        self._supervise(t)
        self.rotor_command = self._control(t)
        thrusters = self._thruster_outputs(t)
        before = np.array(self.truth.velocity_ned)
        if self._vehicle_step is not None:
            self.truth = self._vehicle_step(self._held_on_estimate(self.rotor_command), thrusters)
        self._accel = (np.array(self.truth.velocity_ned) - before) / self.dt
        self.estimator.predict(self._acceleration_as_estimated() + self._imu_error(), self.dt)
        if t >= self._next_height_t:
            self._next_height_t = t + HEIGHT_SENSOR_PERIOD_S
            self._fuse_height(t)
        self._detect_landing(t)
        self._attitude_error.step(self.dt)
        self.t = t

    def _acceleration_as_estimated(self) -> np.ndarray:
        """The acceleration the EKF integrates (world NED, m/s^2): the specific force turned by
        its own attitude estimate, not the truth's, and gravity added back. Its attitude error
        leaks g sin(error) into the horizontal (0.17 m/s^2 per degree) that only the vision
        corrects, slowly: on the real PX4 SIH, EKF2's velocity along the wall followed 0.2-0.3
        of the true motion in the tilt hold (docs/px4_sih.md)."""
        if not self._attitude_error.sigma.any() and not self._attitude_error.mean.any():
            return self._accel
        gravity = np.array([0.0, 0.0, GRAVITY_MPS2])
        specific = rotation_from_rpy(*self.truth.attitude_rpy).T @ (self._accel - gravity)
        return rotation_from_rpy(*self.attitude_estimate) @ specific + gravity

    @property
    def attitude_estimate(self) -> tuple[float, float, float]:
        """The attitude as the mock's EKF has it (rad): the truth plus its error. What it
        reports (ATTITUDE) and what it holds a setpoint on."""
        error = self._attitude_error.value
        roll, pitch, yaw = self.truth.attitude_rpy
        return roll + error[0], pitch + error[1], wrap_angle(yaw + error[2])

    def _held_on_estimate(self, command: RotorCommand) -> RotorCommand:
        """The true attitude that puts the estimate at the command's: each angle less the
        estimate's error (the vehicle's attitude loop closes on the truth)."""
        e = self._attitude_error.value
        return RotorCommand(
            command.roll_rad - e[0],
            command.pitch_rad - e[1],
            wrap_angle(command.yaw_rad - e[2]),
            command.thrust_n,
        )

    def _thruster_outputs(self, _t: float) -> list[float]:
        """Flavour hook: what the thrusters get this step (-1..1); zero while disarmed."""
        if not self.armed:
            return [0.0] * len(self.thruster_commands)
        return list(self.thruster_commands)


def for_vehicle(
    vehicle: VehicleSim,
    *,
    listen_port: int,
    companion_port: int | None = None,
    mock_class: type[MockPx4] = MockPx4,
    **kwargs,
) -> MockPx4:
    """A MockPx4 (or the flavour mock_class) flying a VehicleSim: mass, thruster count, dt and
    rest height from it."""
    return mock_class(
        vehicle_step=vehicle.step,
        listen_port=listen_port,
        companion_port=companion_port,
        mass_kg=vehicle.mass,
        n_thrusters=len(vehicle.vehicle.thrusters),
        dt=vehicle.dt,
        rest_height_m=vehicle.airframe.rest_height_m,
        **kwargs,
    )


def serve(argv: list[str] | None, *, prog: str, name: str, make=for_vehicle) -> int:
    """The command line of a mock autopilot: make(vehicle, listen_port=, companion_port=,
    seed=) flying the simulated vehicle in the paper's lab, in real time until Ctrl-C."""
    parser = argparse.ArgumentParser(
        prog=prog,
        description=f"Run the mock {name} on loopback UDP, flying the simulated vehicle "
        "in the paper's lab (real time, Ctrl-C to stop).",
    )
    parser.add_argument("--port", type=int, default=14580, help="UDP port it listens on")
    parser.add_argument(
        "--companion-port", type=int, default=None, help="UDP port it also sends to"
    )
    parser.add_argument("--config", default=None, help="vehicle configuration (TOML)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        config = load_config(args.config)
    except ConfigError as e:
        print(f"{prog}: {e}", file=sys.stderr)
        return 2
    vehicle = VehicleSim(config.vehicle, paper_lab(), seed=args.seed)
    mock = make(vehicle, listen_port=args.port, companion_port=args.companion_port, seed=args.seed)
    print(f"mock {name} on udp 127.0.0.1:{mock.port}: connect with udpout://127.0.0.1:{mock.port}")
    try:
        mock.run_realtime(threading.Event())
    except KeyboardInterrupt:
        return 130
    finally:
        mock.close()
    return 0


def main(argv: list[str] | None = None) -> int:
    return serve(argv, prog="python -m sim.mocks.px4", name="PX4 autopilot")


if __name__ == "__main__":
    sys.exit(main())
