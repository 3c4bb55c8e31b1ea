"""The flight-mode state machine (the paper's section 4), pure: one call per control tick.

    state, out = step_modes(config, state, inputs)

The shell feeds what it observed (debounced switch, sticks, health, the autopilot's mode) and
does what `out` says: request or leave OFFBOARD, stream level attitude setpoints with
`out.yaw_target_rad`, give `out.reference` to the MPC when `out.thrusters_enabled` (zero
thrusters otherwise), send `out.statustexts`, log `out.failsafes`.

Rules, in priority order (docs/flight_modes.md has the table):
1. The companion stopping, RC lost or the autopilot link lost -> MANUAL, thrusters zero,
   leave OFFBOARD.
2. The autopilot left OFFBOARD by itself (the pilot or its failsafe took over) -> MANUAL with
   thrusters zero; the companion does not fight it. OFFBOARD not reached within
   offboard_timeout_s -> MANUAL.
3. BRAKE lasts brake_time_s (or until the switch reads MANUAL), then MANUAL.
4. A horizontal mode whose estimate became unhealthy, or Auto-horizontal whose wall was lost
   (the LIDARs left it: an end, an opening, a pillar) -> BRAKE: hold the place along the wall
   (and the distance, from the UWB + IMU) if the estimate still gives a position, a zero
   velocity if only a velocity, thrusters zero otherwise.
5. Otherwise the switch decides; entering a mode whose estimate is unhealthy is refused
   (once per switch movement) and the previous mode stays.
After a failsafe (1-4) ends in MANUAL, the horizontal modes stay locked until the switch has
been put to MANUAL: the vehicle never re-engages by itself.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from enum import IntEnum, StrEnum

from flight_modes.rc import Sticks, SwitchPosition
from sensors.config import DEGREES, setting
from sensors.estimate import NwpsEstimate
from sensors.geometry import Frame, wrap_angle


class Mode(StrEnum):
    MANUAL = "manual"
    MANUAL_HORIZONTAL = "manual_horizontal"
    AUTO_HORIZONTAL = "auto_horizontal"
    BRAKE = "brake"  # transitional: estimate lost in a horizontal mode


HORIZONTAL = (Mode.MANUAL_HORIZONTAL, Mode.AUTO_HORIZONTAL)
SWITCH_MODE = {
    SwitchPosition.MANUAL: Mode.MANUAL,
    SwitchPosition.MANUAL_HORIZONTAL: Mode.MANUAL_HORIZONTAL,
    SwitchPosition.AUTO_HORIZONTAL: Mode.AUTO_HORIZONTAL,
}


class ReferenceKind(StrEnum):
    """What a Reference asks of the MPC (its text is the log's ref_kind)."""

    HOLD = "hold"  # a distance from the wall, a speed along it
    VELOCITY = "velocity"  # a velocity


class Severity(IntEnum):
    """MAV_SEVERITY values used in STATUSTEXT."""

    CRITICAL = 2
    WARNING = 4
    NOTICE = 5
    INFO = 6


class Request(StrEnum):
    """What the shell should ask of the autopilot this tick (a level: rate-limit resends)."""

    NONE = "none"
    ENTER_OFFBOARD = "enter_offboard"
    LEAVE_OFFBOARD = "leave_offboard"  # switch to ModeOutput.restore_mode


@dataclass(frozen=True)
class ModesConfig:
    """Speeds in m/s, distances in m from the body origin to the wall, angles in rad."""

    max_speed_mps: float = setting(
        0.5, unit="m/s", positive=True, help="manual-horizontal, full stick"
    )
    velocity_frame: str = setting(
        "body", choices=tuple(f.value for f in Frame), help="manual-horizontal stick frame"
    )
    max_yaw_rate_rad_s: float = setting(
        0.5,
        unit="deg/s",
        min=0.0,
        key="max_yaw_rate_deg_s",
        conversion=DEGREES,
        help="manual-horizontal yaw stick",
    )
    max_sideways_speed_mps: float = setting(
        0.3, unit="m/s", min=0.0, help="auto-horizontal, full stick"
    )
    distance_rate_mps: float = setting(
        0.2, unit="m/s", min=0.0, help="auto-horizontal: full stick moves the distance target"
    )
    hold_min_m: float = setting(
        0.5, unit="m", positive=True, help="the closest hold distance (see min_hold_m)"
    )
    hold_max_m: float = setting(3.0, unit="m", positive=True, help="the farthest hold distance")
    tool_reach_m: float = 0.8  # body origin to tool tip along body x (vehicle.tool_tip_m)
    tool_clearance_m: float = 0.1  # the tip never closer than this unless contact is asked
    clearance_margin_m: float = setting(
        0.05, unit="m", min=0.0, help="added to the tool reach and clearance"
    )
    brake_time_s: float = setting(
        2.0, unit="s", min=0.0, help="Brake lasts this long (or until the switch reads Manual)"
    )
    offboard_timeout_s: float = setting(
        1.5, unit="s", positive=True, help="OFFBOARD not reached within it: back to Manual"
    )
    max_dt_s: float = 0.1  # longer gaps between ticks integrate as this (no jumps)
    edge_decel_mps2: float = setting(
        0.3,
        unit="m/s^2",
        positive=True,
        help="auto-horizontal slows at this to stop at the wall's end",
    )
    place_gain_per_s: float = setting(
        1.0,
        unit="1/s",
        positive=True,
        help="along-wall place error -> speed (brake, the end's limit)",
    )
    # Auto-horizontal's place hold: its fastest correction (m/s; 0 = no place hold). It takes
    # back a slow drift and must not chase a UWB multipath burst (every fix 0.4 m along the
    # wall for 0.3 s), which at the full place gain flew the vehicle at 0.3 m/s and more.
    place_speed_mps: float = setting(
        0.05, unit="m/s", min=0.0, help="the place hold's fastest correction (0: none)"
    )

    @property
    def min_hold_m(self) -> float:
        """The closest distance a hold may ask for without contact."""
        return max(
            self.hold_min_m, self.tool_reach_m + self.tool_clearance_m + self.clearance_margin_m
        )


@dataclass(frozen=True)
class ModeInputs:
    """Everything observed at time t (s, companion clock).

    pose_ok: the fused NWPS estimate is healthy and fresh (what Manual-horizontal needs);
    wall_ok: so is its wall (Auto-horizontal); velocity_ok: a fresh velocity is left, healthy
    or not (what Brake needs to hold); estimate_fields() derives all three.
    wall_distance_m is D of the wall plane (body frame, n pointing to the wall); wall_yaw_rad
    is the relative yaw (sensors.geometry), positive when the vehicle must yaw right (NED) to
    face the wall squarely; yaw_rad is the vehicle's yaw (NED). pilot_mode is the autopilot's
    last mode before OFFBOARD, restored on leaving.
    """

    t: float
    switch: SwitchPosition | None
    sticks: Sticks
    rc_ok: bool
    link_ok: bool
    offboard_active: bool
    pilot_mode: str
    # armed and in the air: the horizontal modes are never asked for on the ground (ArduCopter
    # accepts GUIDED_NOGPS there, disarmed, without vision)
    flying: bool
    pose_ok: bool
    wall_ok: bool
    velocity_ok: bool
    wall_distance_m: float
    wall_yaw_rad: float
    yaw_rad: float
    contact: bool = False
    deadline_ok: bool = True
    stopping: bool = False  # the companion is exiting (signal, exception): the last tick
    # The wall's edges (NwpsEstimate): the body origin along the wall (m, wall frame y), the
    # range of it that keeps every beam on the surveyed wall, and the side (+1 right, -1 left)
    # where beams just left the wall while others kept it.
    along_wall_m: float = math.nan
    along_limits_m: tuple[float, float] = (-math.inf, math.inf)
    edge_side: int = 0


@dataclass(frozen=True)
class Reference:
    """What the MPC should track.

    kind VELOCITY: velocity_mps = (x, y) in `frame`; kind HOLD: hold distance_m to the wall
    with velocity_mps = (0, sideways speed) in the wall frame. Frames: BODY = body FRD x, y;
    WALL = the wall frame of sensors.geometry: x along the wall normal n (towards the wall), y
    along the wall, to the right when facing it; the MPC takes both as they are. contact: the
    tool is asked to touch (distance_m is then the tool reach).
    """

    kind: ReferenceKind
    frame: Frame
    velocity_mps: tuple[float, float]
    distance_m: float = math.nan
    contact: bool = False


@dataclass(frozen=True)
class StatusText:
    severity: Severity
    text: str  # <= 50 characters (the STATUSTEXT field)


@dataclass(frozen=True)
class ModeOutput:
    mode: Mode
    request: Request
    restore_mode: str
    thrusters_enabled: bool  # horizontal force allowed (thrusters, or tilt for "tilt")
    stream_setpoints: bool  # level attitude + altitude setpoints must flow to the autopilot
    yaw_target_rad: float | None  # NED; None when no setpoints flow
    reference: Reference | None
    statustexts: tuple[StatusText, ...]
    failsafes: tuple[str, ...]


@dataclass(frozen=True)
class ModeState:
    mode: Mode = Mode.MANUAL
    mode_since: float = 0.0
    t_last: float | None = None
    locked: str = ""  # failsafe that ended in MANUAL: horizontal modes locked until switch MANUAL
    refused: SwitchPosition | None = None  # refused position, not retried until the switch moves
    own_offboard: bool = False  # we put the autopilot in OFFBOARD and have not seen it leave
    offboard_confirmed: bool = False  # OFFBOARD seen active since we asked for it
    offboard_since: float = 0.0
    restore_mode: str = ""
    hold_distance_m: float = math.nan
    # The place along the wall (m, wall frame y) Auto-horizontal and Brake hold: Brake where
    # the wall was lost, Auto-horizontal where the roll stick leaves it (it moves with the stick).
    place_along_m: float = math.nan
    yaw_target_rad: float = math.nan
    rc_lost: bool = False
    link_lost: bool = False
    deadline_missed: bool = False


PLACE_LEAD_M = 0.2  # how far the stick may move the place ahead of the vehicle

REASON_TEXT = {
    "switch": "",
    "rc_lost": "RC lost",
    "link_lost": "autopilot link lost",
    "pilot_takeover": "autopilot left offboard",
    "offboard_refused": "offboard not entered",
    "estimate_lost": "estimate lost",
    "wall_lost": "wall lost",
    "landed": "not flying",
    "brake_done": "brake done",
    "stopping": "companion stopping",
}
FAILSAFE_SEVERITY = {"rc_lost": Severity.CRITICAL, "link_lost": Severity.CRITICAL}


def estimate_fields(est: NwpsEstimate | None, now: float, max_age_s: float) -> dict:
    """The ModeInputs fields that come from the latest estimate (None: none yet).

    Stale (older than max_age_s) counts as absent. velocity_ok needs only a fresh, finite
    velocity; pose_ok also needs est.healthy; wall_ok also needs the LIDARs to hold the wall
    (est.wall_valid) and a finite wall.
    """
    fresh = est is not None and now - est.t <= max_age_s
    velocity_ok = fresh and all(math.isfinite(v) for v in est.velocity_ned)
    pose_ok = velocity_ok and est.healthy
    wall = (est.wall_distance_m, est.wall_yaw_rad) if est is not None else (math.nan, math.nan)
    held = pose_ok and est.wall_valid
    return {
        "pose_ok": pose_ok,
        "wall_ok": held and all(math.isfinite(w) for w in wall),
        "velocity_ok": velocity_ok,
        "wall_distance_m": wall[0],
        "wall_yaw_rad": wall[1],
        "along_wall_m": est.along_wall_m if fresh else math.nan,
        "along_limits_m": est.along_limits_m if held else (-math.inf, math.inf),
        "edge_side": est.edge_side if held else 0,
    }


def _needs_wall(config: ModesConfig, mode: Mode) -> bool:
    return mode == Mode.AUTO_HORIZONTAL or (
        mode == Mode.MANUAL_HORIZONTAL and config.velocity_frame == Frame.WALL
    )


def _healthy(config: ModesConfig, mode: Mode, i: ModeInputs) -> bool:
    """Whether the estimates a horizontal mode needs are there (and the vehicle's yaw)."""
    wall = i.wall_ok and math.isfinite(i.wall_distance_m) and math.isfinite(i.wall_yaw_rad)
    return i.pose_ok and math.isfinite(i.yaw_rad) and (wall or not _needs_wall(config, mode))


def _failsafe(config: ModesConfig, s: ModeState, i: ModeInputs) -> str:
    """The failsafe that forces MANUAL this tick, "" if none (rules 1-2)."""
    if i.stopping:
        return "stopping"
    if not i.rc_ok:
        return "rc_lost"
    if not i.link_ok:
        return "link_lost"
    if s.mode == Mode.MANUAL or i.offboard_active:
        return ""
    if s.offboard_confirmed:
        return "pilot_takeover"
    if i.t - s.offboard_since > config.offboard_timeout_s:
        return "offboard_refused"
    return ""


def _target(config: ModesConfig, s: ModeState, i: ModeInputs) -> tuple[Mode, str, str]:
    """(mode, reason, refusal text) from the switch and the estimates (rules 3-5)."""
    wanted = SWITCH_MODE[i.switch or SwitchPosition.MANUAL]
    if s.mode == Mode.BRAKE:
        if wanted == Mode.MANUAL:
            return Mode.MANUAL, "switch", ""
        if i.t - s.mode_since >= config.brake_time_s:
            return Mode.MANUAL, "brake_done", ""
        return Mode.BRAKE, "", ""
    refusal = ""
    if wanted != s.mode and wanted != Mode.MANUAL:
        if s.locked or s.refused == i.switch:
            wanted = s.mode
        elif not i.flying:
            refusal = f"NWPS: {wanted.name} refused, not flying"
            wanted = s.mode
        elif not _healthy(config, wanted, i):
            what = "wall" if _needs_wall(config, wanted) and i.pose_ok else "pose"
            refusal = f"NWPS: {wanted.name} refused, no {what} estimate"
            wanted = s.mode
    if wanted in HORIZONTAL and not i.flying:
        return Mode.MANUAL, "landed", refusal
    if wanted in HORIZONTAL and not _healthy(config, wanted, i):
        wall_lost = i.pose_ok and _needs_wall(config, wanted)
        reason = "wall_lost" if wall_lost else "estimate_lost"
        return (Mode.BRAKE if s.offboard_confirmed else Mode.MANUAL), reason, refusal
    return wanted, "switch", refusal


def _edges(s: ModeState, i: ModeInputs, texts: list, failsafes: list) -> ModeState:
    """Events on the health signals that exist in every mode: RC, link, loop deadline."""
    for name, lost, was_lost, lost_text, back_text in (
        ("rc_lost", not i.rc_ok, s.rc_lost, "NWPS: RC lost", "NWPS: RC regained"),
        ("link_lost", not i.link_ok, s.link_lost, "NWPS: autopilot link lost", "NWPS: link back"),
    ):
        if lost and not was_lost:
            failsafes.append(name)
            texts.append(StatusText(Severity.CRITICAL, lost_text))
        elif was_lost and not lost:
            texts.append(StatusText(Severity.INFO, back_text))
    missed = not i.deadline_ok
    if missed and not s.deadline_missed:
        failsafes.append("deadline_missed")
        texts.append(StatusText(Severity.WARNING, "NWPS: loop deadline missed, fallback"))
    return replace(
        s,
        rc_lost=not i.rc_ok,
        link_lost=not i.link_ok,
        deadline_missed=missed,
    )


def _change(
    config: ModesConfig, s: ModeState, mode: Mode, reason: str, i: ModeInputs, texts: list
) -> ModeState:
    """Enter `mode` from s.mode (which differs), announcing it."""
    detail = REASON_TEXT[reason]
    severity = FAILSAFE_SEVERITY.get(
        reason, Severity.INFO if reason == "switch" else Severity.WARNING
    )
    texts.append(StatusText(severity, f"NWPS: {mode.name}" + (f", {detail}" if detail else "")))
    if s.mode == Mode.MANUAL:  # into OFFBOARD: remember what to give back
        s = replace(
            s,
            own_offboard=True,
            offboard_confirmed=False,
            offboard_since=i.t,
            restore_mode=i.pilot_mode,
            yaw_target_rad=i.yaw_rad,
        )
    if mode == Mode.AUTO_HORIZONTAL:
        hold = min(max(i.wall_distance_m, config.min_hold_m), config.hold_max_m)
        s = replace(s, hold_distance_m=hold, place_along_m=i.along_wall_m)
    if mode == Mode.BRAKE:
        hold = s.hold_distance_m if s.mode == Mode.AUTO_HORIZONTAL else math.nan
        s = replace(s, place_along_m=i.along_wall_m, hold_distance_m=hold)
    return replace(s, mode=mode, mode_since=i.t)


def _track_offboard(s: ModeState, i: ModeInputs) -> ModeState:
    if s.mode != Mode.MANUAL and i.offboard_active:
        return replace(s, offboard_confirmed=True)
    if s.mode == Mode.MANUAL and not i.offboard_active:
        return replace(s, own_offboard=False, offboard_confirmed=False)
    return s


def _stick(x: float | None) -> float:
    return 0.0 if x is None else x


def _targets(config: ModesConfig, s: ModeState, i: ModeInputs, dt: float) -> ModeState:
    """Integrate the stick-driven targets: yaw (manual-horizontal), hold distance (auto)."""
    if s.mode == Mode.MANUAL_HORIZONTAL:
        yaw = s.yaw_target_rad + _stick(i.sticks.yaw) * config.max_yaw_rate_rad_s * dt
        return replace(s, yaw_target_rad=wrap_angle(yaw))
    if s.mode == Mode.AUTO_HORIZONTAL:
        hold = s.hold_distance_m - _stick(i.sticks.pitch) * config.distance_rate_mps * dt
        return replace(
            s,
            yaw_target_rad=wrap_angle(i.yaw_rad + i.wall_yaw_rad),
            hold_distance_m=min(max(hold, config.min_hold_m), config.hold_max_m),
            place_along_m=_moved_place(config, s.place_along_m, i, dt),
        )
    return s


def _moved_place(config: ModesConfig, place: float, i: ModeInputs, dt: float) -> float:
    """Auto-horizontal's place along the wall, moved by the roll stick at its speed; the stick
    moves it no more than PLACE_LEAD_M ahead of the vehicle (no wind-up while it cannot
    follow), and never past the surveyed wall's limits. The vehicle's drift does not move it
    (it is what the place hold takes back). NaN while the estimate gives no along-wall position."""
    along = i.along_wall_m
    if not math.isfinite(along):
        return math.nan
    if not math.isfinite(place):
        place = along
    step = _stick(i.sticks.roll) * config.max_sideways_speed_mps * dt
    if step > 0.0:
        place = max(place, min(place + step, along + PLACE_LEAD_M))
    elif step < 0.0:
        place = min(place, max(place + step, along - PLACE_LEAD_M))
    lo, hi = i.along_limits_m
    return min(max(place, lo), hi)


def _stop_speed(config: ModesConfig, room_m: float) -> float:
    """The fastest speed (m/s) towards a limit room_m ahead that still stops at it braking at
    edge_decel_mps2, and no faster than place_gain_per_s * room (negative past it: back)."""
    if room_m == math.inf:
        return math.inf
    speed = min(
        math.sqrt(2.0 * config.edge_decel_mps2 * abs(room_m)), config.place_gain_per_s * abs(room_m)
    )
    return math.copysign(speed, room_m)


def _sideways(config: ModesConfig, s: ModeState, i: ModeInputs) -> float:
    """Auto-horizontal's speed along the wall (m/s, + right): the roll stick's, plus what
    brings the vehicle back to its place (the UWB + IMU position drifts, a zero speed alone
    would let it slide), slowed to stop before the beams leave the surveyed wall, never
    towards a side where beams left it."""
    limit = config.max_sideways_speed_mps
    speed = _stick(i.sticks.roll) * limit
    along, (lo, hi) = i.along_wall_m, i.along_limits_m
    if math.isfinite(along) and math.isfinite(s.place_along_m):  # hold the place, not 0 m/s
        back = config.place_gain_per_s * (s.place_along_m - along)
        speed += min(max(back, -config.place_speed_mps), config.place_speed_mps)
    if math.isfinite(along):
        speed = max(min(speed, _stop_speed(config, hi - along)), -_stop_speed(config, along - lo))
        speed = min(max(speed, -limit), limit)
    if i.edge_side > 0:
        speed = min(speed, 0.0)
    elif i.edge_side < 0:
        speed = max(speed, 0.0)
    return speed


def _brake(config: ModesConfig, s: ModeState, i: ModeInputs) -> Reference:
    """Brake: hold the place along the wall where the wall was lost, and the distance, on the
    UWB + IMU position (never on a LIDAR distance from another surface); a zero velocity when
    the position is not known."""
    error = i.along_wall_m - s.place_along_m
    if not math.isfinite(error):
        return Reference(ReferenceKind.VELOCITY, Frame.BODY, (0.0, 0.0))
    limit = config.max_sideways_speed_mps
    speed = min(max(-config.place_gain_per_s * error, -limit), limit)
    if math.isfinite(s.hold_distance_m) and math.isfinite(i.wall_distance_m):
        return Reference(ReferenceKind.HOLD, Frame.WALL, (0.0, speed), s.hold_distance_m)
    return Reference(ReferenceKind.VELOCITY, Frame.WALL, (0.0, speed))


def _reference(config: ModesConfig, s: ModeState, i: ModeInputs) -> Reference:
    if s.mode == Mode.MANUAL_HORIZONTAL:
        v = config.max_speed_mps
        velocity = (_stick(i.sticks.pitch) * v, _stick(i.sticks.roll) * v)
        return Reference(ReferenceKind.VELOCITY, Frame(config.velocity_frame), velocity)
    if s.mode == Mode.AUTO_HORIZONTAL:
        distance = config.tool_reach_m if i.contact else s.hold_distance_m
        sideways = (0.0, _sideways(config, s, i))
        return Reference(ReferenceKind.HOLD, Frame.WALL, sideways, distance, i.contact)
    return _brake(config, s, i)


def _output(
    config: ModesConfig, s: ModeState, i: ModeInputs, texts: list, failsafes: list
) -> ModeOutput:
    want = s.mode != Mode.MANUAL
    if want and not i.offboard_active:
        request = Request.ENTER_OFFBOARD
    elif not want and s.own_offboard and i.offboard_active:
        request = Request.LEAVE_OFFBOARD
    else:
        request = Request.NONE
    stream = want or request == Request.LEAVE_OFFBOARD
    enabled = (
        i.rc_ok
        and i.link_ok
        and i.offboard_active
        and s.offboard_confirmed
        and (s.mode in HORIZONTAL or (s.mode == Mode.BRAKE and i.velocity_ok))
    )
    yaw = s.yaw_target_rad if math.isfinite(s.yaw_target_rad) else i.yaw_rad
    return ModeOutput(
        mode=s.mode,
        request=request,
        restore_mode=s.restore_mode,
        thrusters_enabled=enabled,
        stream_setpoints=stream,
        yaw_target_rad=yaw if stream else None,
        reference=_reference(config, s, i) if enabled else None,
        statustexts=tuple(texts),
        failsafes=tuple(failsafes),
    )


def step_modes(config: ModesConfig, s: ModeState, i: ModeInputs) -> tuple[ModeState, ModeOutput]:
    """One control tick: the next state and what the shell must do now."""
    texts: list[StatusText] = []
    failsafes: list[str] = []
    dt = 0.0 if s.t_last is None else min(max(i.t - s.t_last, 0.0), config.max_dt_s)
    s = _edges(s, i, texts, failsafes)
    reason = _failsafe(config, s, i)
    mode, refusal = Mode.MANUAL, ""
    if not reason:
        mode, reason, refusal = _target(config, s, i)
    if refusal:
        texts.append(StatusText(Severity.WARNING, refusal))
    failsafe_reasons = (
        "pilot_takeover",
        "offboard_refused",
        "estimate_lost",
        "wall_lost",
        "landed",
    )
    if reason in failsafe_reasons and mode != s.mode:
        failsafes.append(reason)
    if mode != s.mode:
        s = _change(config, s, mode, reason, i, texts)
    manual_switch = i.switch in (None, SwitchPosition.MANUAL)
    if mode == Mode.MANUAL and reason not in ("switch", ""):
        locked = reason
    else:
        locked = "" if manual_switch else s.locked
    if locked and not s.locked and not manual_switch:
        texts.append(StatusText(Severity.NOTICE, "NWPS: switch to MANUAL to re-arm"))
    refused = i.switch if refusal else (s.refused if i.switch == s.refused else None)
    s = replace(s, locked=locked, refused=refused, t_last=i.t)
    s = _targets(config, _track_offboard(s, i), i, dt)
    return s, _output(config, s, i, texts, failsafes)
