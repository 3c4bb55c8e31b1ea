"""The simulated vehicle: a rigid body with main rotors, horizontal thrusters and contacts.

Frames: body FRD, world local NED (gravity +z). ``VehicleSim.step`` advances the sim's own
time by dt with semi-implicit Euler (velocities first, then positions with the new
velocities), 500 Hz by default.

- Main rotors, two ways in:
  ``step(RotorCommand, ...)``: collective thrust along body -z with a first-order motor lag,
  scaled by the ground effect; the autopilot's attitude controller is folded in: a delay, a
  P attitude loop with PX4's rate limits, driving a PI rate loop that produces torque
  (saturated), so external moments (thruster yaw, wall effect, contact) disturb it; their
  figures are those identified on the real PX4 SIH (Airframe; the mock autopilots fly this
  way).
  ``step_motors(outputs, ...)``: a real autopilot's own mixer outputs (0..1 per rotor of a
  ``RotorLayout``): each rotor's thrust is linear in its output (PX4's THR_MDL_FAC = 0) with
  the same lag, its torque the lever arm and the drag moment; no controller folded in.
- Thrusters (config order): command -1..1 -> force by ``command_to_force`` (power law,
  weaker in reverse), first-order lag and slew limit, yaw moment from their lever arms.
- Drag per body axis on the air-relative velocity: linear + quadratic (config for x, y).
- Contacts are spring-dampers with Coulomb friction on probe points: the tool tip
  (soft), the rotor-tip disc (stiff), four landing-gear feet (stiff; the floor).
"""

from __future__ import annotations

import math
import zlib
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sensors.config import Thruster, Vehicle
from sensors.geometry import GRAVITY_MPS2, rotation_from_rpy, rpy_from_rotation, wrap_angle
from sim.interfaces import RotorCommand, TruthState
from sim.physics.aero import (
    CALM,
    X930_AERO,
    AeroParams,
    Wind,
    WindParams,
    ground_effect_ratio,
    wall_effects,
)
from sim.physics.world import World


@dataclass(frozen=True)
class ContactLaw:
    """A spring-damper normal force (pushing only) with Coulomb friction along the surface."""

    stiffness_n_per_m: float
    damping_n_s_per_m: float
    friction: float

    def force(self, depth_m: float, n: np.ndarray, velocity: np.ndarray, slip_mps: float):
        """(force on the vehicle, normal force in N) for a probe depth_m into a surface with
        outward normal n (pointing into the solid), moving at velocity (world NED)."""
        into = float(velocity @ n)
        normal = max(self.stiffness_n_per_m * depth_m + self.damping_n_s_per_m * into, 0.0)
        slip = velocity - into * n
        speed = float(np.linalg.norm(slip))
        friction = np.zeros(3)
        if speed > 1e-9:  # tanh: smooth through zero slip, so no stick-slip chatter at 500 Hz
            friction = -self.friction * normal * math.tanh(speed / slip_mps) / speed * slip
        return -normal * n + friction, normal


@dataclass(frozen=True)
class Airframe:
    """What config.Vehicle does not say about the X930; orders of magnitude in the comments.

    Inertia: 8 motor+prop+ESC of ~0.11 kg on a 0.4475 m radius (0.18 kg m^2 about z), arms
    and a 2.8 kg centre (batteries, electronics) as a 0.25 x 0.25 x 0.15 m box: Izz ~0.23,
    Ixx = Iyy ~ half the ring + the box ~0.12 kg m^2.
    """

    inertia_kg_m2: tuple[float, float, float] = (0.12, 0.12, 0.23)
    max_thrust_n: float = 90.0  # 8 x 12" on 3S: about twice the hover thrust
    rotor_time_constant_s: float = 0.05
    # The autopilot's attitude loop as the real PX4 v1.16 SIH responds to the companion's
    # SET_ATTITUDE_TARGET (bench/px4_attitude_steps.py, docs/px4_sih.md): roll and pitch a dead
    # time of 45 ms then a second order of wn 11.2 rad/s, damping 0.57 (63 % at 0.19 s, 10-13 %
    # overshoot); yaw 0.18 s then wn 3.4 rad/s, damping 0.45 (63 % at 0.63 s). Roll, pitch: a P
    # attitude loop (gain Ka) drives a PI rate loop (Kr) on the inertia, wn^2 = Ka Kr and
    # 2 zeta wn = Kr, after a delay line. Yaw: PX4 weights the yaw error down (MC_YAW_WEIGHT)
    # in its attitude loop, not its rate loop, so a yaw moment meets a stiff loop: the slow
    # tracking is a second-order filter on the (delayed) yaw setpoint before a fast loop.
    attitude_delay_s: tuple[float, float, float] = (0.045, 0.045, 0.14)
    attitude_gain_per_s: tuple[float, float, float] = (9.3, 9.3, 10.0)
    yaw_setpoint_filter: tuple[float, float] = (3.8, 0.5)  # wn (rad/s), damping
    max_rates_rad_s: tuple[float, float, float] = (
        math.radians(220),  # PX4 MC_ROLLRATE_MAX
        math.radians(220),  # MC_PITCHRATE_MAX
        math.radians(200),  # MC_YAWRATE_MAX
    )
    rate_gain_per_s: tuple[float, float, float] = (13.5, 13.5, 50.0)
    rate_integral_per_s2: tuple[float, float, float] = (10.0, 10.0, 200.0)
    max_torque_n_m: tuple[float, float, float] = (6.0, 6.0, 1.5)  # yaw: rotor drag torque only
    drag_z: tuple[float, float] = (1.0, 0.6)  # linear, quadratic along body z (N s/m, N s2/m2)
    thrust_curve_exponent: float = 1.5  # static thrust ~ rpm^2, rpm ~ throttle^0.75
    gear_feet_m: tuple[tuple[float, float, float], ...] = tuple(
        (x, y, 0.30) for x in (0.2, -0.2) for y in (0.2, -0.2)
    )
    gear_contact: ContactLaw = ContactLaw(10000.0, 200.0, 0.8)  # 4 feet, on the floor
    tool_contact: ContactLaw = ContactLaw(2000.0, 40.0, 0.3)  # a probe with a rubber tip
    rotor_contact: ContactLaw = ContactLaw(20000.0, 300.0, 0.5)  # prop guards on the frame
    slip_mps: float = 0.05  # Coulomb friction regularised below this slip speed

    @property
    def rest_height_m(self) -> float:
        """Height of the centre of mass above the floor when standing on the gear."""
        return self.gear_feet_m[0][2]


X930 = Airframe()


@dataclass(frozen=True)
class Rotor:
    """One main rotor as an autopilot's mixer sees it: position (m, body FRD) and the yaw
    moment per newton of its thrust (m), positive for a propeller turning counter-clockwise
    seen from above (PX4's CA_ROTORn_PX, _PY, _KM)."""

    x_m: float
    y_m: float
    km: float


@dataclass(frozen=True)
class RotorLayout:
    """The main rotors in the autopilot's output order, each up to max_thrust_n (N)."""

    rotors: tuple[Rotor, ...]
    max_thrust_n: float

    @classmethod
    def quad_x(cls, airframe: Airframe, arm_m: float, km: float = 0.05) -> RotorLayout:
        """A quad X with the airframe's total thrust, in PX4's order: front right (CCW),
        rear left (CCW), front left (CW), rear right (CW)."""
        a = arm_m / math.sqrt(2.0)
        rotors = (Rotor(a, a, km), Rotor(-a, -a, km), Rotor(a, -a, -km), Rotor(-a, a, -km))
        return cls(rotors, airframe.max_thrust_n / len(rotors))

    def torque_per_newton(self) -> np.ndarray:
        """3 x n: body FRD moment (N m) per newton of each rotor's thrust (along -z)."""
        return np.array([[-r.y_m, r.x_m, r.km] for r in self.rotors]).T


def command_to_force(command: float, thruster: Thruster, exponent: float = 1.5) -> float:
    """Static force (N, along +axis) for a command in -1..1: power law, weaker in reverse."""
    u = min(max(command, -1.0), 1.0)
    peak = thruster.max_forward_n if u >= 0 else thruster.max_reverse_n
    return math.copysign(peak * abs(u) ** exponent, u)


def force_to_command(force_n: float, thruster: Thruster, exponent: float = 1.5) -> float:
    """Inverse of command_to_force, saturating at -1..1."""
    peak = thruster.max_forward_n if force_n >= 0 else thruster.max_reverse_n
    return math.copysign(min(abs(force_n) / peak, 1.0) ** (1.0 / exponent), force_n)


def rng_for(seed: int, source: str) -> np.random.Generator:
    """One independent generator per noise source, derived from the run's seed."""
    return np.random.default_rng([seed, zlib.crc32(source.encode())])


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b for 3-vectors (np.cross costs ten times more on these sizes)."""
    return np.array(
        [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
    )


def _exp_so3(w: np.ndarray) -> np.ndarray:
    """Rotation by the vector w (rad), Rodrigues."""
    angle = float(np.linalg.norm(w))
    if angle < 1e-12:
        return np.eye(3)
    k = w / angle
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * (kx @ kx)


@dataclass(frozen=True)
class Contact:
    """One touching probe this step: which part, which plane, the normal force (N)."""

    part: str  # "tool" | "rotors" | "gear"
    plane: str
    normal_force_n: float


class VehicleSim:
    """The vehicle in its world. ``step(rotor, thruster_commands)`` -> TruthState."""

    def __init__(
        self,
        vehicle: Vehicle,
        world: World,
        *,
        seed: int,
        dt: float = 0.002,
        initial_position_ned: Sequence[float] | None = None,
        initial_yaw: float = 0.0,
        airframe: Airframe = X930,
        aero: AeroParams = X930_AERO,
        wind: WindParams = CALM,
    ):
        if not 0 < dt <= 1 / 200:
            raise ValueError(f"dt must be in (0, 1/200] s for a >= 200 Hz step, got {dt}")
        self.vehicle, self.world, self.dt = vehicle, world, dt
        self.mass = vehicle.mass_kg
        self.airframe, self.aero = airframe, aero
        self.wind = Wind(wind, rng_for(seed, "wind"))
        if initial_position_ned is None:
            initial_position_ned = (-2.5, 0.0, -airframe.rest_height_m)
        self.t, self._steps = 0.0, 0
        self.p = np.array(initial_position_ned, dtype=float)
        self.v = np.zeros(3)
        self.rot = rotation_from_rpy(0.0, 0.0, initial_yaw)
        self.w = np.zeros(3)
        airborne = self._height_above_floor() > airframe.rest_height_m + 0.05
        self.thrust_n = self.mass * GRAVITY_MPS2 if airborne else 0.0  # placed in the air: hovering
        self.rate_integral = np.zeros(3)
        self.rotor_thrusts_n: np.ndarray | None = None  # step_motors only: each rotor's (N)
        self.specific_force_frd = self.rot.T @ np.array([0.0, 0.0, -GRAVITY_MPS2])  # what an
        # accelerometer reads (m/s^2, body FRD): at rest on the gear or hovering, -g along z
        self._setpoints: deque[tuple[float, float, float]] = deque()  # the attitude delay line
        self._yaw_filter: list[float] | None = None  # filtered yaw setpoint, its rate
        self._delay_steps = [round(d / dt) for d in airframe.attitude_delay_s]
        self.thruster_forces = np.zeros(len(vehicle.thrusters))
        self.contacts: tuple[Contact, ...] = ()
        self._contact_speed = 0.0
        self.external_force_ned = np.zeros(3)  # N, world NED: set by the caller (gust faults)
        self._inertia = np.array(airframe.inertia_kg_m2)
        self._normals = np.array([pl.normal for pl in world.planes]).reshape(-1, 3)
        self._offsets = np.array([pl.offset for pl in world.planes])
        self._thruster_pos = np.array([t.position_m for t in vehicle.thrusters]).reshape(-1, 3)
        self._thruster_axis = np.array([t.axis for t in vehicle.thrusters]).reshape(-1, 3)
        self._thruster_moments = np.cross(self._thruster_pos, self._thruster_axis)
        self._gear = np.array(airframe.gear_feet_m)
        self._tool = np.array(vehicle.tool_tip_m)
        # No probe is farther than this from the centre: beyond it from every plane, no contact.
        self._reach = max(
            float(np.linalg.norm(self._tool)),
            float(np.max(np.linalg.norm(self._gear, axis=1), initial=0.0)),
            self.aero.rotor_tip_radius_m,
        )
        self.state = self._truth()

    def _height_above_floor(self) -> float:
        floors = [pl.signed_distance(self.p) for pl in self.world.planes if pl.normal[2] > 0.7]
        return min(floors, default=math.inf)

    # --- one step ---------------------------------------------------------------------

    def step(self, rotor: RotorCommand, thruster_commands: Sequence[float]) -> TruthState:
        """Advance dt under these commands; return the truth at the new time."""
        values = (rotor.roll_rad, rotor.pitch_rad, rotor.yaw_rad, rotor.thrust_n)
        self._check_commands(values, thruster_commands)
        self._lag_thrust(min(max(rotor.thrust_n, 0.0), self.airframe.max_thrust_n))
        return self._advance(thruster_commands, lambda scale: self._control_torque(rotor))

    def step_motors(
        self, layout: RotorLayout, outputs: Sequence[float], thruster_commands: Sequence[float]
    ) -> TruthState:
        """Advance dt under an autopilot's mixer outputs (0..1, one per rotor of layout)."""
        self._check_commands(tuple(outputs), thruster_commands)
        if len(outputs) != len(layout.rotors):
            raise ValueError(f"expected {len(layout.rotors)} rotor outputs, got {len(outputs)}")
        if self.rotor_thrusts_n is None:
            self.rotor_thrusts_n = np.full(len(outputs), self.thrust_n / len(outputs))
        target = np.clip(np.asarray(outputs, float), 0.0, 1.0) * layout.max_thrust_n
        gain = 1 - math.exp(-self.dt / self.airframe.rotor_time_constant_s)
        self.rotor_thrusts_n = self.rotor_thrusts_n + gain * (target - self.rotor_thrusts_n)
        self.thrust_n = float(self.rotor_thrusts_n.sum())
        moments = layout.torque_per_newton() @ self.rotor_thrusts_n
        return self._advance(thruster_commands, lambda scale: moments * scale)

    def _check_commands(self, values: tuple[float, ...], thruster_commands) -> None:
        if len(thruster_commands) != len(self.thruster_forces):
            raise ValueError(
                f"expected {len(self.thruster_forces)} thruster commands, got "
                f"{len(thruster_commands)}"
            )
        if not all(math.isfinite(x) for x in (*values, *thruster_commands)):
            raise ValueError(f"non-finite command: {values}, thrusters {tuple(thruster_commands)}")

    def _advance(self, thruster_commands: Sequence[float], rotor_torque) -> TruthState:
        """One step with the rotors' thrust already lagged; rotor_torque(ground-effect ratio)
        is the main rotors' body FRD moment (N m)."""
        dt = self.dt
        wind = self.wind.step(self.t, dt)
        self._update_thrusters(thruster_commands)

        up = self.rot[:, 2] * -1.0
        rotor_centre = self.p + self.rot[:, 2] * self.aero.rotor_plane_z_m
        ground_effect = self._ground_effect(rotor_centre)
        thrust = self.thrust_n * ground_effect
        aero_f, aero_m = wall_effects(self.world.planes, self.p, up, thrust, self.aero)

        body_f = self._thruster_axis.T @ self.thruster_forces
        body_m = self._thruster_moments.T @ self.thruster_forces  # r x axis, per newton
        body_f = body_f + np.array([0.0, 0.0, -thrust]) + self._drag(wind)
        contact_f, contact_m = self._contacts()

        gravity = np.array([0.0, 0.0, self.mass * GRAVITY_MPS2])
        force = self.rot @ body_f + aero_f + contact_f + gravity + self.external_force_ned
        torque = (
            rotor_torque(ground_effect) + body_m + self.rot.T @ (aero_m + contact_m)
        ) - _cross(self.w, self._inertia * self.w)

        self.specific_force_frd = self.rot.T @ (force - gravity) / self.mass
        self.v = self.v + force / self.mass * dt
        self.p = self.p + self.v * dt
        self.w = self.w + torque / self._inertia * dt
        self.rot = self.rot @ _exp_so3(self.w * dt)
        self._steps += 1
        self.t = self._steps * dt  # not a running sum: no drift over long runs
        self.state = self._truth()
        return self.state

    def _lag_thrust(self, target_n: float) -> None:
        gain = 1 - math.exp(-self.dt / self.airframe.rotor_time_constant_s)
        self.thrust_n += gain * (target_n - self.thrust_n)

    def _update_thrusters(self, commands: Sequence[float]) -> None:
        af, dt = self.airframe, self.dt
        for i, (thruster, command) in enumerate(zip(self.vehicle.thrusters, commands, strict=True)):
            wanted = command_to_force(float(command), thruster, af.thrust_curve_exponent)
            tau = thruster.time_constant_s
            gain = 1.0 if tau <= 0 else 1 - math.exp(-dt / tau)
            change = gain * (wanted - self.thruster_forces[i])
            limit = thruster.max_rate_n_per_s * dt
            self.thruster_forces[i] += min(max(change, -limit), limit)

    def _ground_effect(self, rotor_centre: np.ndarray) -> float:
        ratio = 1.0
        for plane in self.world.planes:
            if plane.normal[2] > 0.7 and plane.solid_at(rotor_centre):
                height = plane.signed_distance(rotor_centre)
                if height >= 0:
                    ratio = max(ratio, ground_effect_ratio(height, self.aero))
        return ratio

    def _drag(self, wind_ned: np.ndarray) -> np.ndarray:
        """Body-frame drag (N) on the air-relative velocity."""
        v = self.rot.T @ (self.v - wind_ned)
        lin = np.array([*self.vehicle.drag_linear_n_s_per_m, self.airframe.drag_z[0]])
        quad = np.array([*self.vehicle.drag_quadratic_n_s2_per_m2, self.airframe.drag_z[1]])
        return -(lin * v + quad * v * np.abs(v))

    def _delayed_setpoint(self, rotor: RotorCommand) -> tuple[float, float, float]:
        """Roll, pitch, yaw setpoints as the attitude loop sees them, each its delay late."""
        line = self._setpoints
        line.append((rotor.roll_rad, rotor.pitch_rad, rotor.yaw_rad))
        while len(line) > max(self._delay_steps) + 1:
            line.popleft()
        return tuple(line[max(len(line) - 1 - d, 0)][i] for i, d in enumerate(self._delay_steps))

    def _filtered_yaw(self, yaw_sp: float, yaw: float) -> float:
        """The yaw setpoint through the second-order yaw_setpoint_filter (rad); it starts at
        the vehicle's yaw."""
        wn, zeta = self.airframe.yaw_setpoint_filter
        if self._yaw_filter is None:
            self._yaw_filter = [yaw, 0.0]
        angle, rate = self._yaw_filter
        rate += (wn * wn * wrap_angle(yaw_sp - angle) - 2 * zeta * wn * rate) * self.dt
        self._yaw_filter = [wrap_angle(angle + rate * self.dt), rate]
        return self._yaw_filter[0]

    def _control_torque(self, rotor: RotorCommand) -> np.ndarray:
        """The autopilot's attitude (P) and rate (PI) loops; body FRD torque (N m)."""
        af = self.airframe
        roll, pitch, yaw = rpy_from_rotation(self.rot)
        roll_sp, pitch_sp, yaw_sp = self._delayed_setpoint(rotor)
        yaw_sp = self._filtered_yaw(yaw_sp, yaw)
        error = np.array([roll_sp - roll, pitch_sp - pitch, wrap_angle(yaw_sp - yaw)])
        limits = np.array(af.max_rates_rad_s)
        euler_rates = np.clip(error * np.array(af.attitude_gain_per_s), -limits, limits)
        cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
        rate_sp = np.array(
            [
                euler_rates[0] - sp * euler_rates[2],
                cr * euler_rates[1] + sr * cp * euler_rates[2],
                -sr * euler_rates[1] + cr * cp * euler_rates[2],
            ]
        )
        rate_error = rate_sp - self.w
        limit = np.array(af.max_torque_n_m) / self._inertia  # anti-windup: full authority
        self.rate_integral = np.clip(
            self.rate_integral + np.array(af.rate_integral_per_s2) * rate_error * self.dt,
            -limit,
            limit,
        )
        torque = self._inertia * (np.array(af.rate_gain_per_s) * rate_error + self.rate_integral)
        return np.clip(torque, -np.array(af.max_torque_n_m), np.array(af.max_torque_n_m))

    # --- contacts ---------------------------------------------------------------------

    def _probes(self) -> list[tuple[str, np.ndarray, ContactLaw, int | None]]:
        """(part, world point, contact law, the one plane it applies to or None for all)."""
        af, rot = self.airframe, self.rot
        probes = [("tool", self.p + rot @ self._tool, af.tool_contact, None)]
        probes += [("gear", self.p + rot @ foot, af.gear_contact, None) for foot in self._gear]
        z_body = rot[:, 2]
        for i, n in enumerate(self._normals):  # the rotor-tip disc's point nearest each wall
            in_disc = n - (n @ z_body) * z_body
            norm = float(np.linalg.norm(in_disc))
            if norm > 0.5:
                point = self.p + self.aero.rotor_tip_radius_m * in_disc / norm
                probes.append(("rotors", point, af.rotor_contact, i))
        return probes

    def _contacts(self) -> tuple[np.ndarray, np.ndarray]:
        """Total contact force and moment about the centre of mass, world NED."""
        force, moment = np.zeros(3), np.zeros(3)
        contacts, approach = [], None
        nearest = self._normals @ self.p - self._offsets  # depth of the centre into each plane
        probes = self._probes() if nearest.size and nearest.max() + self._reach > 0 else ()
        for part, point, law, only in probes:
            depths = point @ self._normals.T - self._offsets
            for i in np.flatnonzero(depths > 0):
                plane, n = self.world.planes[i], self._normals[i]
                if (only is not None and i != only) or not plane.solid_at(point - depths[i] * n):
                    continue
                velocity = self.v + self.rot @ _cross(self.w, self.rot.T @ (point - self.p))
                f, normal = law.force(float(depths[i]), n, velocity, self.airframe.slip_mps)
                force += f
                moment += _cross(point - self.p, f)
                contacts.append(Contact(part, plane.name, normal))
                if part != "gear" and approach is None:
                    approach = float(velocity @ n)
        # The approach speed of the first touch, kept while any wall contact lasts.
        if approach is None:
            self._contact_speed = 0.0
        elif self._contact_speed == 0.0:
            self._contact_speed = max(approach, 1e-6)
        self.contacts = tuple(contacts)
        return force, moment

    def _truth(self) -> TruthState:
        wall_contacts = [c for c in self.contacts if c.part != "gear"]
        tool = self.p + self.rot @ self._tool
        return TruthState(
            t=self.t,
            position_ned=tuple(self.p.tolist()),
            velocity_ned=tuple(self.v.tolist()),
            attitude_rpy=rpy_from_rotation(self.rot),
            rates_frd=tuple(self.w.tolist()),
            thruster_forces_n=tuple(self.thruster_forces.tolist()),
            tool_tip_ned=tuple(tool.tolist()),
            contact=bool(wall_contacts),
            contact_force_n=float(sum(c.normal_force_n for c in wall_contacts)),
            contact_speed_mps=self._contact_speed,
        )

    @property
    def on_ground(self) -> bool:
        return any(c.part == "gear" for c in self.contacts)
