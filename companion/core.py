"""The companion's functional core wired together: readings and link state in, commands out.

    core = CompanionCore(config)
    core.on_lidar(sample) / core.on_uwb(reading) / core.on_attitude(sample)   # as they arrive
    core.on_accel(sample)                                 # the autopilot's IMU, if it sends it
    result = core.tick(LinkInputs(...))                                       # each control tick

No I/O and no clock: the shell (companion/app.py) passes the time in and carries the result
out. One tick: the NWPS estimate -> the RC sticks and switch
-> the mode machine -> the MPC (thrusters) or the tilt conversion -> thruster commands and
the level-attitude setpoint that the autopilot holds.

The level-attitude setpoint is produced on every tick, in every mode, so that the stream is
already running when a horizontal mode asks for OFFBOARD (PX4 refuses the switch otherwise);
outside OFFBOARD the autopilot ignores it.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from companion.config import CompanionConfig
from companion.thruster_output import forces_to_commands
from flight_modes.altitude import start_altitude, step_altitude
from flight_modes.modes import (
    Mode,
    ModeInputs,
    ModeState,
    Reference,
    ReferenceKind,
    Request,
    StatusText,
    estimate_fields,
    step_modes,
)
from flight_modes.rc import (
    RcFrame,
    channel_us,
    contact_requested,
    debouncer,
    decode_sticks,
    rc_lost,
)
from flight_modes.tilt import force_to_attitude, thrust_for_tilt
from mpc.controller import MpcMode, MpcReference, MpcState, ThrusterMpc
from mpc.delay import PREDICTION_STEPS, LaggedForces, predict
from sensors.config import Config
from sensors.estimate import NwpsEstimate
from sensors.estimator import Estimator
from sensors.geometry import GRAVITY_MPS2, wrap_angle
from sensors.multilateration import multilaterate
from sensors.pozyx import anchors_ned
from sensors.readings import AccelSample, AttitudeSample, LidarSample, UwbFix, UwbRanges

AUTOPILOT_STATE_MAX_AGE_S = 0.2
VISION_MAX_VARIANCE_M2 = 0.5**2  # worse than 0.5 m (1 sigma): no external vision at all
NO_WALL_DISTANCE_M = 50.0  # manual-horizontal with no wall in sight: far beyond any clearance

LOG_COLUMNS = [
    "t", "mode", "px4_mode", "armed", "healthy", "vision", "wall_distance_m", "wall_yaw_rad",
    "sigma_m", "pos_n", "pos_e", "pos_d", "vel_n", "vel_e", "vel_d", "yaw_rad", "lidars_used",
    "uwb_n", "uwb_e", "uwb_d", "lidar1_m", "lidar2_m", "lidar3_m", "lidar4_m",
    "ref_kind", "ref_distance_m", "ref_vx", "ref_vy",
    "f1", "f2", "f3", "f4", "u1", "u2", "u3", "u4",
    "sp_roll", "sp_pitch", "sp_yaw", "sp_thrust",
    "mpc_status", "mpc_solve_ms", "mpc_fallback", "loop_latency_ms",
    # the state the MPC acted on (wall frame; with propulsion = "tilt", over the dead time):
    # d, y and their rates (mpc_d_rate_mps = -v_x, negative when approaching)
    "mpc_d_m", "mpc_y_m", "mpc_d_rate_mps", "mpc_y_rate_mps",
]  # fmt: skip


@dataclass(frozen=True)
class LinkInputs:
    """What the shell observed of the autopilot at time t (s, the companion's clock)."""

    t: float
    flight_mode: str  # the autopilot's mode name (companion.settings.Flavour)
    armed: bool
    in_air: bool  # EXTENDED_SYS_STATE: in the air or landing (not on the ground, not unknown)
    heartbeat_t: float
    rc_channels: tuple[int, ...]  # chanN_raw in us, index 0 = channel 1; () = none
    rc_t: float
    # the autopilot's own word on its receiver (SYS_STATUS): ArduPilot keeps sending the last
    # RC_CHANNELS when the receiver is lost, so their timing does not show it
    rc_receiver_ok: bool
    local_ned: tuple[float, ...] | None = None  # autopilot's LOCAL_POSITION_NED: p, v (NED)
    local_t: float = -math.inf
    stopping: bool = False  # the companion is exiting: the last tick hands back


@dataclass(frozen=True)
class TickResult:
    estimate: NwpsEstimate
    mode: Mode
    thruster_forces_n: tuple[float, ...]
    thruster_commands: tuple[float, ...]  # -1..1 per thruster, configuration order
    # roll, pitch, yaw (rad, NED; the yaw on the autopilot's own heading estimate), thrust
    attitude_setpoint: tuple[float, float, float, float]
    request: tuple[Request, str] | None  # ENTER_OFFBOARD / LEAVE_OFFBOARD, the mode to restore
    statustexts: tuple[StatusText, ...]
    failsafes: tuple[str, ...]
    lidar_ranges_m: tuple[float, ...]
    vision_ok: bool  # the position is good enough to feed the autopilot as external vision
    log_row: dict


class CompanionCore:
    def __init__(self, config: CompanionConfig):
        self.config = config
        self.vehicle = config.vehicle
        self.link = config.link
        mpc_settings = config.mpc
        self.flight = config.modes
        self.output = config.thruster_output
        self.estimator = Estimator(config, config.estimator)
        self.tilt = config.vehicle.propulsion == "tilt"
        if self.tilt:
            mpc_settings = dataclasses.replace(
                mpc_settings, observer_gain=self.flight.tilt_observer_gain
            )
        self.mpc = ThrusterMpc.from_config(
            _tilt_actuated(config, self.flight.tilt_time_constant_s, self.flight.max_tilt_rad)
            if self.tilt
            else config,
            mpc_settings,
        )
        self._tilt_lag = LaggedForces(
            self.flight.tilt_time_constant_s,
            self.flight.tilt_dead_time_s,
            len(config.vehicle.thrusters),
        )
        self.anchors = anchors_ned(config.uwb)
        self.modes = ModeState()
        self.switch = debouncer(self.flight.rc)
        self.altitude = None
        self.offboard_mode = self.link.flavour.offboard_mode  # OFFBOARD, GUIDED_NOGPS
        self.pilot_mode = self.link.flavour.pilot_mode
        self._rc_t = -math.inf
        self._ranges = [math.nan] * len(config.lidars)
        self._uwb = (math.nan,) * 3
        self._forces = (0.0,) * len(config.vehicle.thrusters)
        self._deadline_ok = True
        self._wall_frame = np.array(self.estimator.wall.to_wall_frame)  # rows: normal, right, down
        along_s = mpc_settings.rate_blend_along_s
        self.velocity = VelocityBlend((mpc_settings.rate_blend_normal_s, along_s, along_s))
        self.log_columns = LOG_COLUMNS

    # --- readings -------------------------------------------------------------------------

    def on_lidar(self, sample: LidarSample) -> None:
        self._ranges[sample.index] = sample.range_m
        self.estimator.on_lidar(sample)

    def on_uwb(self, reading: UwbFix | UwbRanges) -> None:
        if isinstance(reading, UwbRanges):
            solved = multilaterate(reading, self.anchors, initial_ned=self._uwb_guess())
            if solved is None:
                return
            reading = UwbFix(reading.t, tuple(solved.position_ned), "multilateration")
        self._uwb = reading.position_ned
        self.estimator.on_uwb(reading)

    def on_attitude(self, sample: AttitudeSample) -> None:
        self.estimator.on_attitude(sample)

    def on_accel(self, sample: AccelSample) -> None:
        self.estimator.on_accel(sample)

    def _uwb_guess(self):
        return None if not math.isfinite(self._uwb[0]) else self._uwb

    # --- one tick -------------------------------------------------------------------------

    def tick(self, inputs: LinkInputs) -> TickResult:
        t = inputs.t
        estimate = self.estimator.estimate(t)
        frame = RcFrame(inputs.rc_t, inputs.rc_channels, len(inputs.rc_channels))
        if inputs.rc_t > self._rc_t:  # debounce on RC samples, not on ticks
            self._rc_t = inputs.rc_t
            self.switch = self.switch.update(t, channel_us(frame, self.flight.rc.mode_channel))
        if inputs.flight_mode not in (self.offboard_mode, "UNKNOWN"):
            self.pilot_mode = self._hand_back_mode(inputs.flight_mode)
        rc_ok = inputs.rc_receiver_ok and not rc_lost(self.flight.rc, frame, t)
        sticks = decode_sticks(self.flight.rc, frame)
        mode_inputs = ModeInputs(
            t=t,
            switch=self.switch.position if rc_ok else None,
            sticks=sticks,
            rc_ok=rc_ok,
            link_ok=t - inputs.heartbeat_t <= self.link.heartbeat_timeout_s,
            offboard_active=inputs.flight_mode == self.offboard_mode,
            flying=inputs.armed and inputs.in_air,
            pilot_mode=self.pilot_mode,
            yaw_rad=estimate.yaw_rad,
            contact=contact_requested(self.flight.rc, frame),
            deadline_ok=self._deadline_ok,
            stopping=inputs.stopping,
            **estimate_fields(estimate, t, self.flight.estimate_max_age_s),
        )
        self.modes, out = step_modes(self.flight.modes, self.modes, mode_inputs)
        local = inputs.local_ned if t - inputs.local_t <= AUTOPILOT_STATE_MAX_AGE_S else None
        force_body, mpc_command, mpc_state = self._horizontal_force(out, estimate, local)
        setpoint = self._attitude_setpoint(t, out, estimate, local, sticks.throttle, force_body)
        if self.tilt or not out.thrusters_enabled:
            self._forces = (0.0,) * len(self.vehicle.thrusters)
        commands = forces_to_commands(self._forces, self.vehicle.thrusters, self.output)
        vision_ok = _vision_ok(estimate)
        request = None
        if out.request == Request.ENTER_OFFBOARD:
            request = (Request.ENTER_OFFBOARD, "")
        elif out.request == Request.LEAVE_OFFBOARD:
            restore = out.restore_mode or self.pilot_mode
            request = (Request.LEAVE_OFFBOARD, self._restore_without_vision(restore, vision_ok))
        result = TickResult(
            estimate=estimate,
            mode=out.mode,
            thruster_forces_n=self._forces,
            thruster_commands=commands,
            attitude_setpoint=setpoint,
            request=request,
            statustexts=out.statustexts,
            failsafes=out.failsafes,
            lidar_ranges_m=tuple(self._ranges),
            vision_ok=vision_ok,
            log_row={},
        )
        return _with_log(result, inputs, out, (mpc_command, mpc_state), self._uwb)

    def _horizontal_force(self, out, estimate: NwpsEstimate, local):
        """The total force in body FRD (N) for the mode's reference, the MPC's command (its
        thruster forces) and the state it was given; (0, 0), None, None when not flying it."""
        if not out.thrusters_enabled or out.reference is None:
            self._tilt_lag.reset()
            return (0.0, 0.0), None, None
        state = self._mpc_state(estimate, local)
        if self.tilt:  # the state when the command will act (mpc/delay.py)
            lag = self._tilt_lag
            state = predict(
                self.mpc.model,
                state,
                lag.path(PREDICTION_STEPS),
                lag.dead_time_s,
                self.mpc.observer.estimate,
            )
        command = self.mpc.step(state, _mpc_reference(out.reference))
        self._deadline_ok = not command.deadline_missed
        self._forces = command.forces_n
        if self.tilt:
            self._tilt_lag.command(estimate.t, command.forces_n)
        force_body = tuple(self.mpc.model.allocation @ np.array(command.forces_n))
        return force_body, command, state

    def _mpc_state(self, e: NwpsEstimate, local) -> MpcState:
        """The estimate as the MPC's state, in the one wall frame (sensors.geometry): d, the
        along-wall y (right when facing the wall), the velocity (v_x towards the wall, v_y)
        and the relative yaw, the estimator's own numbers.

        The velocity comes from the velocity blend (the autopilot's IMU-smoothed velocity, its bias
        taken out with the NWPS's, per wall axis), or from the NWPS alone when the autopilot's
        is stale."""
        frame = self._wall_frame
        normal, right, _ = frame
        p = np.array(e.position_ned)
        autopilot = None if local is None else frame @ np.array(local[3:6])
        v = frame.T @ self.velocity.update(e.t, frame @ np.array(e.velocity_ned), autopilot)
        seen = math.isfinite(e.wall_distance_m) and math.isfinite(e.wall_yaw_rad)
        return MpcState(
            distance_m=e.wall_distance_m if seen else NO_WALL_DISTANCE_M,
            along_m=float(right @ p),
            vx_mps=float(normal @ v),
            vy_mps=float(right @ v),
            relative_yaw_rad=e.wall_yaw_rad if seen else 0.0,
            thruster_forces_n=self._tilt_lag.advance(e.t) if self.tilt else self._forces,
        )

    def _attitude_setpoint(self, t, out, estimate, local, throttle, force_body):
        """Level attitude (or the small tilt that makes force_body, propulsion = "tilt"), yaw
        from the mode, thrust from the altitude hold on the fused height: the autopilot's
        (baro/rangefinder with the IMU, and our vision) when fresh, else the NWPS's, whose
        height is the UWB's alone (Pozyx is weakest in z)."""
        source = local if local is not None else (*estimate.position_ned, *estimate.velocity_ned)
        height, climb = -source[2], -source[5]
        if self.altitude is None or out.mode == Mode.MANUAL:
            self.altitude = start_altitude(t, height if math.isfinite(height) else 0.0)
        self.altitude, thrust = step_altitude(
            self.flight.altitude, self.altitude, t, height, climb, throttle
        )
        yaw = out.yaw_target_rad if out.yaw_target_rad is not None else estimate.yaw_rad
        # The modes' yaw is in the estimate's frame (the autopilot's heading corrected by the
        # LIDAR wall fit); the autopilot holds a yaw setpoint on its own heading estimate. Sent
        # unconverted, the vehicle settles off square by the autopilot's heading error (the
        # real PX4 SIH: 8-12 deg; docs/px4_sih.md).
        yaw = wrap_angle(yaw - self.estimator.heading_offset_rad)
        roll = pitch = 0.0
        if self.tilt and out.thrusters_enabled:
            roll, pitch = force_to_attitude(
                force_body, self.vehicle.mass_kg, self.flight.max_tilt_rad
            )
            thrust = thrust_for_tilt(thrust, roll, pitch)
        return (roll, pitch, yaw if math.isfinite(yaw) else 0.0, thrust)

    def _hand_back_mode(self, pilot_mode: str) -> str:
        """The mode to restore when we hand back: the pilot's, but without GNSS
        ([link].ekf_origin) not an automatic position mode (Flavour.auto_position_modes)."""
        flavour = self.link.flavour
        if self.link.ekf_origin is not None and pilot_mode in flavour.auto_position_modes:
            return flavour.pilot_mode
        return pilot_mode

    def _restore_without_vision(self, mode: str, vision_ok: bool) -> str:
        """The mode to hand back when our vision has stopped: without GNSS a position mode
        would fly on the autopilot's dead reckoning alone until it gives up (on the real PX4,
        every sensor lost: 3 s in POSCTL chasing a drifting velocity, then Altitude at the
        speed that gave, 9 m away), so the fallback (PX4 ALTCTL) at once. Not where the
        fallback is the autopilot's own answer to a lost position (ArduCopter:
        Flavour.position_loss_descends)."""
        flavour = self.link.flavour
        blind = self.link.ekf_origin is not None and flavour.position_loss_descends
        if blind and not vision_ok and mode in flavour.position_modes:
            return flavour.fallback_mode
        return mode

    def restore_mode_if_offboard(self, flight_mode: str) -> str:
        """At shutdown: the mode to hand back if we hold the autopilot in OFFBOARD, else ""."""
        return self.pilot_mode if flight_mode == self.offboard_mode else ""


def _tilt_actuated(config: Config, time_constant_s: float, max_tilt_rad: float) -> Config:
    """propulsion = "tilt": the MPC's force actuators are the autopilot's attitude loop, not
    the thrusters: the same layout, each force lagging its command by time_constant_s, and
    the forces the tilt limit gives, both ways (m g tan(max_tilt) / sqrt 2 per axis, so
    that the two axes together stay within it, shared by the axis's thrusters). With the
    thrusters' own limits the MPC planned forces a light vehicle cannot tilt for (the real
    PX4 SIH's 1 kg: 5 N asked, 1.7 N at 10 deg) and the setpoint rode its limit."""
    per_axis = config.vehicle.mass_kg * GRAVITY_MPS2 * math.tan(max_tilt_rad) / math.sqrt(2.0)
    thrusters = config.vehicle.thrusters
    along_x = sum(abs(t.axis[0]) >= abs(t.axis[1]) for t in thrusters)
    counts = {True: along_x, False: len(thrusters) - along_x}
    tilted = tuple(
        dataclasses.replace(
            t,
            time_constant_s=time_constant_s,
            max_forward_n=per_axis / counts[abs(t.axis[0]) >= abs(t.axis[1])],
            max_reverse_n=per_axis / counts[abs(t.axis[0]) >= abs(t.axis[1])],
        )
        for t in thrusters
    )
    return dataclasses.replace(
        config, vehicle=dataclasses.replace(config.vehicle, thrusters=tilted)
    )


class VelocityBlend:
    """The velocity the MPC acts on (m/s, in the wall frame: normal, right, down): the
    autopilot's, with its slow bias removed by the NWPS's.

    The NWPS velocity is unbiased but noisy (differentiated ranges and 25 Hz UWB); the
    autopilot's EKF velocity is smooth (its IMU) but drifts with the accelerometer bias. Their
    difference, low-passed over time_constants_s (one per axis), is the drift: a complementary
    filter. Without it the MPC chases NWPS noise; with the raw EKF velocity it holds off the
    target by the bias (a velocity error it cannot see). Along the wall normal the NWPS's is
    the LIDARs' and the better of the two: a short time constant ([mpc].rate_blend_normal_s;
    on the real PX4 SIH the hold's RMS fell from 2.4-2.9 to 1.9-2.0 cm, docs/px4_sih.md).
    """

    def __init__(self, time_constants_s=(2.0, 2.0, 2.0)):
        self.tau = np.asarray(time_constants_s, float)
        self.bias = np.zeros(3)
        self.t: float | None = None

    def update(self, t: float, nwps_velocity, autopilot_velocity) -> np.ndarray:
        if autopilot_velocity is None or not np.all(np.isfinite(nwps_velocity)):
            self.t = None
            return np.asarray(nwps_velocity, float)
        autopilot_velocity = np.asarray(autopilot_velocity, float)
        gain = 1.0 if self.t is None else np.minimum(max(t - self.t, 0.0) / self.tau, 1.0)
        self.bias += gain * (autopilot_velocity - nwps_velocity - self.bias)
        self.t = t
        return autopilot_velocity - self.bias


def _vision_ok(e: NwpsEstimate) -> bool:
    """Feed the autopilot whenever the world position is measured, even with the wall lost:
    with the UWB alone (a larger covariance) its position modes, which the pilot gets back,
    still work. Not on dead reckoning alone (a UWB outage, every sensor lost): its covariance
    grows slower than the real drift (the SIH accelerometer's 1 m/s^2 of noise), and the
    autopilot's position modes would hold a drifting position; without vision PX4 falls to
    Altitude. Not with the position's uncertainty beyond VISION_MAX_VARIANCE_M2 either."""
    variances = [e.covariance_ned[i][i] for i in range(3)]
    finite = all(math.isfinite(v) for v in (*e.position_ned, *variances))
    return e.position_measured and finite and max(variances) <= VISION_MAX_VARIANCE_M2


def _mpc_reference(ref: Reference) -> MpcReference:
    """The mode's reference in the MPC's terms (both in the frames of sensors.geometry)."""
    if ref.kind == ReferenceKind.HOLD:
        return MpcReference(MpcMode.HOLD, ref.distance_m, ref.velocity_mps[1], contact=ref.contact)
    return MpcReference(
        MpcMode.VELOCITY, velocity_mps=ref.velocity_mps, frame=ref.frame, contact=ref.contact
    )


def _with_log(result: TickResult, inputs: LinkInputs, out, mpc, uwb) -> TickResult:
    e = result.estimate
    mpc_command, mpc_state = mpc
    row = {
        "t": inputs.t, "mode": result.mode.value, "px4_mode": inputs.flight_mode,
        "armed": inputs.armed,
        "healthy": e.healthy, "vision": result.vision_ok, "wall_distance_m": e.wall_distance_m,
        "wall_yaw_rad": e.wall_yaw_rad, "sigma_m": e.sigma_m,
        "pos_n": e.position_ned[0], "pos_e": e.position_ned[1], "pos_d": e.position_ned[2],
        "vel_n": e.velocity_ned[0], "vel_e": e.velocity_ned[1], "vel_d": e.velocity_ned[2],
        "yaw_rad": e.yaw_rad, "lidars_used": "".join("1" if u else "0" for u in e.lidars_used),
        "uwb_n": uwb[0], "uwb_e": uwb[1], "uwb_d": uwb[2],
    }  # fmt: skip
    row.update({f"lidar{i + 1}_m": r for i, r in enumerate(result.lidar_ranges_m)})
    row.update({f"f{i + 1}": f for i, f in enumerate(result.thruster_forces_n)})
    row.update({f"u{i + 1}": u for i, u in enumerate(result.thruster_commands)})
    row.update(
        zip(("sp_roll", "sp_pitch", "sp_yaw", "sp_thrust"), result.attitude_setpoint, strict=True)
    )
    if out.reference is not None:
        r = out.reference
        row.update(
            ref_kind=r.kind,
            ref_distance_m=r.distance_m,
            ref_vx=r.velocity_mps[0],
            ref_vy=r.velocity_mps[1],
        )
    if mpc_state is not None:
        row.update(
            mpc_d_m=mpc_state.distance_m,
            mpc_y_m=mpc_state.along_m,
            mpc_d_rate_mps=mpc_state.distance_rate_mps,
            mpc_y_rate_mps=mpc_state.vy_mps,
        )
    if mpc_command is not None:
        row.update(
            mpc_status=mpc_command.status_text,
            mpc_solve_ms=1000.0 * mpc_command.solve_time_s,
            mpc_fallback=mpc_command.fallback_used,
        )
    return dataclasses.replace(result, log_row=row)
