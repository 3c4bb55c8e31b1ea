"""Be PX4's physics: the project's simulated vehicle behind PX4's external-simulator interface.

PX4 SITL started with a non-SIH airframe (``PX4_SIM_MODEL=none_iris``) runs
``simulator_mavlink``, which connects to TCP 4560+INSTANCE, takes HIL_SENSOR (and HIL_GPS)
and answers with HIL_ACTUATOR_CONTROLS. ``Px4Physics`` listens there (before PX4 starts:
its start-up waits for the connection) and runs the lockstep, every 4 ms of simulated time
(250 Hz, PX4's IMU_INTEG_RATE in SITL):

1. the vehicle (``sim.physics.vehicle.VehicleSim.step_motors``, steps of its dt: walls, wall
   aerodynamics, ground effect, contacts, the thrusters) advances under the newest
   HIL_ACTUATOR_CONTROLS: controls 0-3 are the rotors (0..1, PWM_MAIN_FUNC1-4 = Motor 1-4),
   controls 4-7 the thrusters (PWM_MAIN_FUNC5-8 = 301-304, "Offboard Actuator Set 1-4",
   which MAV_CMD_DO_SET_ACTUATOR drives: pwm_out_sim's 1000-2000 us back to -1..1 is the
   command's value itself, measured on PX4 v1.16);
2. HIL_SENSOR (accelerometer, gyroscope, magnetometer, barometer; ``sim.physics.sensor_models.
   ImuModel``) stamped with the simulated time, which is PX4's clock in lockstep; HIL_GPS at
   10 Hz when GNSS is on;
3. it waits for the HIL_ACTUATOR_CONTROLS PX4 computes from that sample (stamped with the
   same time), then paces itself to the wall clock: the companion beside it is a real-time
   process.

The companion's own sensors (four TFMinis, the Pozyx tag) come from the same vehicle through
``sim.sensor_rig.SensorRig`` pseudo-terminals, at their rates of simulated time.

Frames: body FRD, world local NED with its origin at ``HOME`` (the wall's world,
sim/physics/world.py).
"""

from __future__ import annotations

import contextlib
import math
import socket
import time
from collections.abc import Callable, Sequence

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from sensors.geometry import GRAVITY_MPS2
from sim.firmware.physics import LinkStats, LockstepPhysics, PhysicsWorld, x930_quad
from sim.interfaces import TruthState
from sim.physics.sensor_models import ImuModel
from sim.physics.vehicle import RotorLayout, VehicleSim, rng_for
from sim.sensor_rig import SensorRig

__all__ = ["LinkStats", "PhysicsWorld", "Px4Physics", "x930_quad"]  # shared: physics.py

SIMULATOR_PORT = 4560  # + INSTANCE
SENSOR_PERIOD_US = 4000  # 250 Hz
GPS_EVERY = 25  # sensor periods: 10 Hz
LOCKSTEP_TIMEOUT_S = 0.05  # PX4 skipped a sample: step on with the old outputs
# One vehicle step per HIL_SENSOR: at the mock's 500 Hz the Python could not keep up with the
# wall clock on a loaded machine. Semi-implicit Euler is stable there: the stiffest contact
# (the four feet, 40 kN/m on 4.5 kg) has omega * dt = 0.38.
PHYSICS_DT_S = 0.004
EARTH_RADIUS_M = 6378137.0
# PX4 SITL's default home, and the field PX4's own World Magnetic Model gives there (measured
# on PX4 v1.16 SIH at that place: 0.486 gauss, inclination 63.0 deg, declination 4.1 deg)
# with its declination taken as 0: PX4 is told so (EKF2_DECL_TYPE 0, EKF2_MAG_DECL 0), so
# that its heading is the simulated one.
HOME = (47.397742, 8.545594, 488.0)  # latitude, longitude (deg), altitude AMSL (m)
MAG_FIELD_NED_GAUSS = np.array([0.2205, 0.0, 0.4327])
# HIL_SENSOR.fields_updated (PX4's SensorSource): accel xyz, gyro xyz, mag xyz, and the
# barometer's abs_pressure, pressure_alt and temperature.
ACCEL, GYRO, MAG, BARO = 0b111, 0b111 << 3, 0b111 << 6, 0b1101 << 9
MOTOR_FUNCTION, ACTUATOR_SET_FUNCTION = 101, 301  # PWM_MAIN_FUNCn: Motor 1, Actuator Set 1


def pressure_hpa(altitude_amsl_m: float) -> float:
    """International Standard Atmosphere static pressure (hPa) at an altitude (m AMSL)."""
    return 1013.25 * (1.0 - 2.25577e-5 * altitude_amsl_m) ** 5.25588


def ned_to_global(position_ned, home=HOME) -> tuple[float, float, float]:
    """(latitude deg, longitude deg, altitude m AMSL) of a world NED point (m) near home."""
    lat0, lon0, alt0 = home
    n, e, d = (float(x) for x in position_ned)
    lat = lat0 + math.degrees(n / EARTH_RADIUS_M)
    lon = lon0 + math.degrees(e / (EARTH_RADIUS_M * math.cos(math.radians(lat0))))
    return lat, lon, alt0 - d


def split_controls(
    controls: Sequence[float], n_rotors: int, thruster_outputs: Sequence[int]
) -> tuple[list[float], list[float]]:
    """HIL_ACTUATOR_CONTROLS.controls -> (rotor outputs 0..1, thruster commands -1..1); PX4
    leaves an output at its disarmed value as 0 and a disabled one NaN: both are 0 here."""

    def clean(x: float) -> float:
        return float(x) if math.isfinite(x) else 0.0

    return [clean(c) for c in controls[:n_rotors]], [clean(controls[i]) for i in thruster_outputs]


def airframe_params(
    layout: RotorLayout, mass_kg: float, thruster_outputs: Sequence[int], *, gnss: bool
) -> dict[str, str]:
    """``PX4_PARAM_*`` start-up parameters that make PX4's mixer the simulated vehicle's:
    the rotor geometry (CA_ROTORn_*), a thrust linear in the output (THR_MDL_FAC 0) and its
    hover point, the outputs (motors on MAIN 1-4, the thrusters on the given MAIN outputs as
    Actuator Set 1..n, 1000-2000 us with 1500 us disarmed), the simulated heading's
    declination, and GNSS off unless asked for."""
    params: dict[str, float | int] = {"CA_AIRFRAME": 0, "CA_ROTOR_COUNT": len(layout.rotors)}
    for i, rotor in enumerate(layout.rotors):
        params |= {f"CA_ROTOR{i}_PX": rotor.x_m, f"CA_ROTOR{i}_PY": rotor.y_m}
        params |= {f"CA_ROTOR{i}_KM": rotor.km, f"PWM_MAIN_FUNC{i + 1}": MOTOR_FUNCTION + i}
    for k, output in enumerate(thruster_outputs):
        params[f"PWM_MAIN_FUNC{output + 1}"] = ACTUATOR_SET_FUNCTION + k
    hover = mass_kg * GRAVITY_MPS2 / (layout.max_thrust_n * len(layout.rotors))
    params |= {"THR_MDL_FAC": 0.0, "MPC_THR_HOVER": round(hover, 3)}
    params |= {"EKF2_DECL_TYPE": 0, "EKF2_MAG_DECL": 0.0}
    if not gnss:
        params |= {"EKF2_GPS_CTRL": 0, "SYS_HAS_GPS": 0}
    return {f"PX4_PARAM_{name}": str(value) for name, value in params.items()}


class Px4Physics(LockstepPhysics):
    """The simulated vehicle as PX4's physics on TCP 4560+instance (listening from __init__).

    ``start()`` runs the lockstep on a thread; ``state`` is the newest truth; ``stop()`` ends
    it. ``sensors`` (a SensorRig) is fed from the same vehicle; ``on_step(truth)`` is called
    after every step, on the lockstep thread (keep it short).
    """

    name = "px4-physics"

    def __init__(
        self,
        vehicle: VehicleSim,
        layout: RotorLayout,
        *,
        instance: int,
        seed: int,
        thruster_outputs: Sequence[int] = (4, 5, 6, 7),
        gnss: bool = True,
        sensors: SensorRig | None = None,
        on_step: Callable[[TruthState], None] | None = None,
        home=HOME,
    ):
        if round(SENSOR_PERIOD_US * 1e-6 / vehicle.dt) * vehicle.dt != SENSOR_PERIOD_US * 1e-6:
            raise ValueError(f"the vehicle's dt {vehicle.dt} s does not divide 4 ms")
        super().__init__(vehicle, layout, sensors=sensors, on_step=on_step)
        self.home, self.gnss = home, gnss
        self.thruster_outputs = tuple(thruster_outputs)
        self.thrusters = [0.0] * len(self.thruster_outputs)
        self.imu = ImuModel(rng_for(seed, "px4-imu"))
        self.mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=200)
        self.port = SIMULATOR_PORT + instance
        self._server = socket.create_server(("127.0.0.1", self.port), reuse_port=False)
        self._server.settimeout(0.2)
        self._conn: socket.socket | None = None
        self._controls_t_us, self._answering = -1, False  # PX4 answers each sample

    def firmware_env(self, mass_kg: float) -> dict[str, str]:
        """PX4's start: airframe none_iris (simulator_mavlink), this vehicle's mixer."""
        params = airframe_params(self.layout, mass_kg, self.thruster_outputs, gnss=self.gnss)
        return {"PX4_SIM_MODEL": "none_iris", **params}

    @staticmethod
    def firmware_args() -> tuple[str, ...]:
        return ()

    thruster_pwm_us: list[int] = []  # PX4's outputs arrive as -1..1 controls, not PWM

    # --- thread ---------------------------------------------------------------------------
    def _close(self) -> None:
        for s in (self._conn, self._server):
            if s is not None:
                with contextlib.suppress(OSError):
                    s.close()

    def _serve(self) -> None:
        """Serve PX4 until stopped; a restarted PX4 connects again and the lockstep goes on
        from the same simulated time (its new clock starts there)."""
        t_us = 0
        while not self._stop.is_set():
            if not self._accept():
                return
            try:
                t_us = self._lockstep(t_us)
            except ConnectionError:  # PX4 stopped (a restart): wait for the next one
                self._conn.close()
                self._conn = None

    def _accept(self) -> bool:
        while self._conn is None and not self._stop.is_set():
            with contextlib.suppress(TimeoutError):
                self._conn, _ = self._server.accept()
        if self._conn is None:
            return False
        self._conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._controls_t_us, self._answering = -1, False
        self._reset_outputs()
        self.stats.connections += 1
        return True

    def _lockstep(self, t_us: int) -> int:
        vehicle, per_sample = self.vehicle, round(SENSOR_PERIOD_US * 1e-6 / self.vehicle.dt)
        self._begin_pacing()
        while not self._stop.is_set():
            for _ in range(per_sample):
                vehicle.step_motors(self.layout, self.motors, self.thrusters)
            t_us += SENSOR_PERIOD_US
            self.stats.steps += 1
            self._send_sensors(t_us)
            self._wait_for_controls(t_us)
            self._after_step()
        return t_us

    # --- messages -------------------------------------------------------------------------
    def _send(self, message) -> None:
        self._conn.sendall(message.pack(self.mav))

    def _send_sensors(self, t_us: int) -> None:
        v, imu = self.vehicle, self.imu
        altitude = self.home[2] - float(v.p[2])
        accel, gyro, mag, pressure = imu.sample(
            v.specific_force_frd, v.w, v.rot.T @ MAG_FIELD_NED_GAUSS, pressure_hpa(altitude)
        )
        self._send(
            self.mav.hil_sensor_encode(
                t_us, *accel, *gyro, *mag, pressure, 0.0, altitude, 20.0,
                ACCEL | GYRO | MAG | BARO, 0,
            )
        )  # fmt: skip
        if self.gnss and self.stats.steps % GPS_EVERY == 0:
            self._send(self._gps(t_us))

    def _gps(self, t_us: int):
        lat, lon, alt = ned_to_global(self.vehicle.p, self.home)
        vn, ve, vd = (float(x) for x in self.vehicle.v)
        cog = math.degrees(math.atan2(ve, vn)) % 360.0
        return self.mav.hil_gps_encode(
            t_us, 3, round(lat * 1e7), round(lon * 1e7), round(alt * 1e3), 30, 40,
            round(math.hypot(vn, ve) * 100), round(vn * 100), round(ve * 100), round(vd * 100),
            round(cog * 100), 12,
        )  # fmt: skip

    def _wait_for_controls(self, t_us: int) -> None:
        """Read PX4's messages until the controls for sample t_us have come (none are waited
        for before PX4's first: its mixer starts some seconds after the sensors)."""
        deadline = time.monotonic() + LOCKSTEP_TIMEOUT_S
        while True:
            waiting = self._answering and self._controls_t_us < t_us
            timeout = deadline - time.monotonic() if waiting else 0.0
            if waiting and timeout <= 0:
                self.stats.lockstep_misses += 1
                return
            data = self._receive(timeout)
            if data is None and not waiting:
                return
            for message in self.mav.parse_buffer(data or b"") or ():
                if message.get_type() == "HIL_ACTUATOR_CONTROLS":
                    self._on_controls(message)

    def _receive(self, timeout_s: float) -> bytes | None:
        self._conn.settimeout(max(timeout_s, 1e-6))
        try:
            data = self._conn.recv(65536)
        except TimeoutError:
            return None
        if not data:
            raise ConnectionResetError("PX4 closed the simulator link")
        return data

    def _on_controls(self, message) -> None:
        self.stats.controls += 1
        self._controls_t_us, self._answering = message.time_usec, True
        self.stats.armed = bool(message.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.motors, self.thrusters = split_controls(
            message.controls, len(self.layout.rotors), self.thruster_outputs
        )
