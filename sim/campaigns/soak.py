"""`nwps soak --out DIR [--duration S] [--seed N]`: a long flight with random faults, judged.

A scenario generated from the seed (``soak_scenario``) is flown in SITL (sim.sitl_command.
run_sitl: the real companion against the simulator, in real time). After the take-off the
scripted pilot flies cycles of: Auto-horizontal (the distance target pulled back to
[modes].hold_max_m, then forward to a random hold distance, a sideways traverse along the
wall and back, a hold), Manual (a hold by the autopilot), Manual-horizontal (moves away
from the wall and back, sideways and back, a hold). A sideways move goes to a random side,
or towards the middle of the wall when the vehicle is off it (SoakPilot). Every cycle starts
with the switch at Manual, so a failsafe that locked the horizontal modes is re-armed and the
mode engaged again. In each hold a random recoverable fault (FAULT_KINDS without the
companion's signals) falls, with probability FAULT_PROBABILITY, at a random time that leaves
its reaction room before the hold ends.

The pilot is open-loop: it cannot see a failsafe. After one the autopilot flies its own mode
(ALTCTL when the position was lost, where a stick tilts the vehicle), so the faults fall only
in the holds, with the sticks centred, and the moves of each cycle are symmetric so that the
vehicle ends where it began.

The run is judged from its own logs, with the fault campaign's functions: every tick row
parses and no gap beyond GAP_PERIODS control periods; events.jsonl from "start" to
"stopped"; each fault answered (EXPECTED: the failsafe it must cause, or handled without
one); every LIDAR used again after its fault; no failsafe without a fault; the safety
targets over the whole flight; exit code 0.
DIR/soak.json holds every figure, DIR/soak.md the verdict and the faults' table.
"""

from __future__ import annotations

import argparse
import bisect
import json
import math
import shutil
import sys
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from companion.config import DEFAULT_CONFIG, CompanionConfig, load_config
from sim.campaigns.fault_campaign import (
    BACK_S,
    GAP_PERIODS,
    MAX_CONTACT_SPEED_MPS,
    MAX_TILT_DEG,
    RUN_QUEUE_CSV,
    SIM_MAX_GAP_S,
    RunQueueMonitor,
    control_period_s,
    exceptions,
    lidars_back,
    log_complete,
    max_along_wall_speed,
    read_events,
    safety,
    simulator_max_gap_s,
    tick_log,
)
from sim.physics.world import along_wall
from sim.pilot import PilotInputs, RcScript, to_channels
from sim.scenario import FAULT_KINDS, Fault, Scenario, load_scenario
from sim.sitl_command import run_sitl
from sim.summary import read_csv

SOAK_KINDS = tuple(k for k in FAULT_KINDS if not k.startswith("companion_"))
# In Manual the autopilot's hold needs the companion's vision, which stops without the UWB or
# (the attitude going stale) without the autopilot's telemetry: its hold then lands.
# A gust or a dead thruster there would test the autopilot's hold alone (thrusters are off).
MANUAL_KINDS = tuple(
    k for k in SOAK_KINDS if k not in ("uwb_outage", "link_lost", "gust", "thruster_stuck")
)
HORIZONTAL = ("auto_horizontal", "manual_horizontal")
# The failsafe(s) a fault must cause, by the mode it found: one of these must come.
EXPECTED = {
    "horizontal": {
        "uwb_outage": {"estimate_lost"},  # the estimate needs the UWB
        "rc_lost": {"rc_lost"},
        "link_lost": {"estimate_lost", "rc_lost", "link_lost"},  # attitude, RC, heartbeat
        "pilot_takeover": {"pilot_takeover"},
    },
    "manual": {"rc_lost": {"rc_lost"}, "link_lost": {"rc_lost", "link_lost"}},
}
FAULT_PROBABILITY = 0.8  # per hold
DURATION_S = (1.5, 5.0)  # a fault lasts this long (uniform): rc_lost is seen after 1.0 s
# A UWB outage outlasting the BRAKE (0.5 s to lose the estimate + brake_time_s) leaves the
# vehicle in the autopilot's ALTCTL with the lateral speed the brake gave it (it holds a
# frozen lateral velocity: docs/faults.md), which only a pilot who sees it can stop; the
# campaign's 4 s outage covers that case.
# A multipath burst is short: the hour soak's lasted ~0.25 s (several fixes 0.3-0.5 m off).
DURATIONS_S = {
    "uwb_outage": (1.0, 1.5),
    "pilot_takeover": (0.1, 0.1),
    "uwb_multipath": (0.2, 0.4),
}
ANSWER_S = 3.0  # a failsafe this long after a fault's end is its answer (BRAKE takes 2 s)
HOLD_DISTANCES_M = (1.1, 1.2, 1.5, 2.0)  # Auto-horizontal holds: tool tip 0.3 m .. 1.2 m away
HOLD_S = 12.0  # each hold, where a fault may fall
MANUAL_S = 3.0  # the switch at Manual before each cycle
TAKEOFF_S = 5.0  # take-off done (the campaign's flights engage a mode from 5 s)
SETTLE_S = 4.0
TRAVERSE_S = 3.0  # Auto-horizontal: full roll stick along the wall, then back
MOVE_S = 2.0  # Manual-horizontal: each move at MOVE_STICK
MOVE_STICK = 0.6
CLOSEST_START_M = 1.0  # retreat long enough to reach hold_max_m from this near
DEADBAND_M = 0.2  # SoakPilot: off the wall's middle by more, it traverses inwards, steers back ...
CORRECTION_PER_M = 0.5  # ... at this much roll stick per metre beyond the deadband ...
MAX_CORRECTION = 0.3  # ... at most (0.09 m/s along the wall in Auto-horizontal)


@dataclass(frozen=True)
class Hold:
    """A stretch of a flight with the sticks centred in one mode (scenario time, s)."""

    start: float
    end: float
    mode: str


@dataclass(frozen=True)
class Traverse:
    """A sideways move along the wall and back in a horizontal mode (scenario time, s): the
    script's roll stick to ``side`` (+1 right, -1 left), then as long the other way."""

    start: float
    end: float
    mode: str
    side: float


class SoakPilot:
    """The soak's transmitter: its script, and what a pilot watching the vehicle does. In the
    horizontal holds, while the companion flies it (the autopilot in OFFBOARD), a roll stick
    back towards the middle of the wall once the vehicle is more than DEADBAND_M off it:
    Auto-horizontal holds the distance but only a velocity along the wall, and that velocity
    comes from the UWB, so over an hour the open-loop vehicle wanders into a side wall. Each
    sideways traverse goes to the side ``traverse_side`` picks from where the vehicle is at
    its start, there and back (``traverses_flown`` records each). ``watch`` gives it the
    simulator's truth log to look at (its newest row, 50 Hz); without it the pilot is the
    script alone."""

    def __init__(
        self,
        script: RcScript,
        holds: list[Hold],
        along_ned: np.ndarray,
        traverses: Sequence[Traverse] = (),
    ):
        self.script, self.holds, self.along, self.traverses = script, holds, along_ned, traverses
        self.traverses_flown: list[dict] = []  # the side each traverse took, in flight order
        self._sides: dict[Traverse, float] = {}
        self._truth_path: Path | None = None
        self._truth = None
        self._columns: list[str] = []
        self._partial = ""
        self._newest: list[str] = []

    def watch(self, truth_csv: Path) -> None:
        """Look at truth_csv from now on (opened once the simulator has created it)."""
        self._truth_path = truth_csv

    def close(self) -> None:
        if self._truth is not None:
            self._truth.close()

    def inputs_at(self, t: float) -> PilotInputs:
        return self.script.inputs_at(t)

    def channels_at(self, t: float) -> tuple[int, ...]:
        inputs = self.script.inputs_at(t)
        hold, traverse = _during(self.holds, t), _during(self.traverses, t)
        if traverse is not None:  # the script's roll, mirrored to the side it goes
            inputs = replace(inputs, roll=inputs.roll * self._side(traverse) * traverse.side)
        elif hold is not None and hold.mode in HORIZONTAL:
            row = self._newest_row()
            if row is not None and row["mode"] == "OFFBOARD":
                inputs = replace(inputs, roll=towards_middle(self._along_of(row)))
        return to_channels(inputs, self.script.channel_map)

    def _side(self, traverse: Traverse) -> float:
        """The side of a traverse: picked at its first look, kept for its way back."""
        if traverse not in self._sides:
            row = self._newest_row()
            along = None if row is None else self._along_of(row)
            side = traverse_side(traverse.side, along)
            self._sides[traverse] = side
            self.traverses_flown.append(
                {
                    **asdict(traverse),
                    "along_m": along,
                    "flown": side,
                    "flipped": side != traverse.side,
                }
            )
        return self._sides[traverse]

    def _along_of(self, row: dict) -> float:
        return float(row["n"]) * self.along[0] + float(row["e"]) * self.along[1]

    def _newest_row(self) -> dict | None:
        if self._truth is None:
            if self._truth_path is None or not self._truth_path.exists():
                return None
            self._truth = open(self._truth_path)  # noqa: SIM115 - read as it grows
        lines = (self._partial + self._truth.read()).split("\n")
        self._partial = lines.pop()
        if lines and not self._columns:
            self._columns = lines.pop(0).split(",")
        if lines:
            self._newest = lines[-1].split(",")
        if len(self._newest) != len(self._columns):
            return None
        return dict(zip(self._columns, self._newest, strict=True))


def _during(stretches, t: float):
    """The stretch (a Hold or Traverse, sorted by start, not overlapping) t falls in, or None."""
    i = bisect.bisect_right([s.start for s in stretches], t) - 1
    return stretches[i] if i >= 0 and t < stretches[i].end else None


def traverse_side(scripted: float, along_m: float | None) -> float:
    """The side (+1 right, -1 left) a sideways traverse goes to, for a vehicle along_m (m, +
    right when facing the wall; None: not seen) off the wall's middle: the script's within
    DEADBAND_M of the middle, else towards the middle (never off the end of the wall)."""
    if along_m is None or abs(along_m) <= DEADBAND_M:
        return scripted
    return -math.copysign(1.0, along_m)


def towards_middle(along_m: float) -> float:
    """The roll stick (-1..1, + = right) that steers a vehicle along_m (m, + = right when
    facing the wall) off the wall's middle back towards it, past a deadband."""
    off = abs(along_m) - DEADBAND_M
    if off <= 0:
        return 0.0
    return -math.copysign(min(CORRECTION_PER_M * off, MAX_CORRECTION), along_m)


@dataclass
class _Script:
    frames: list[tuple[float, dict]] = field(default_factory=list)
    holds: list[Hold] = field(default_factory=list)
    traverses: list[Traverse] = field(default_factory=list)

    def at(self, t: float, **values) -> None:
        if self.frames and math.isclose(self.frames[-1][0], t):
            self.frames[-1][1].update(values)
        else:
            self.frames.append((round(t, 3), values))


def soak_scenario(
    duration_s: float, seed: int, config: CompanionConfig, kinds: tuple[str, ...] = SOAK_KINDS
) -> Scenario:
    """The soak flight: take-off, then cycles (module docstring) until duration_s, with a
    random fault of `kinds` in most holds; the same seed gives the same flight."""
    rng = np.random.default_rng(seed)
    modes = config.modes.modes
    base = load_scenario("auto_horizontal_near_wall", config)  # its room, start, take-off
    script = _Script()
    script.at(0.0, mode_switch="manual", throttle=0.5)  # centred: altitude hold
    t, retreat_from = TAKEOFF_S, -base.initial_position_ned[0]
    while t < duration_s:
        t = _auto_horizontal(script, t, rng, modes, retreat_from)
        script.at(t, mode_switch="manual")
        script.holds.append(Hold(t, t + HOLD_S, "manual"))
        t = _manual_horizontal(script, t + HOLD_S, rng)
        script.at(t, mode_switch="manual")
        t += MANUAL_S
        retreat_from = CLOSEST_START_M
    limit = len(config.lidars), len(config.vehicle.thrusters)
    faults = tuple(
        _fault(rng, hold, kinds, limit)
        for hold in script.holds
        if hold.end <= duration_s and rng.random() < FAULT_PROBABILITY
    )
    return Scenario(
        name="soak",
        description=f"soak: {duration_s:g} s of cycled modes with random faults, seed {seed}",
        source="sim.campaigns.soak",
        duration_s=duration_s,
        seed=seed,
        world=base.world,
        wind=base.wind,
        initial_position_ned=base.initial_position_ned,
        initial_yaw_rad=base.initial_yaw_rad,
        pilot=SoakPilot(
            RcScript(script.frames, interpolation="hold"),
            script.holds,
            along_wall(base.world.wall().normal)[:2],
            script.traverses,
        ),
        conveyor=None,
        actions=base.actions,
        faults=tuple(f for f in faults if f is not None),
    )


def _auto_horizontal(script: _Script, t: float, rng, modes, retreat_from: float) -> float:
    """Engage Auto-horizontal at t, pull the target back to hold_max_m (from wherever the
    vehicle is: at least retreat_from), forward to a random hold distance, a traverse along
    the wall and back, a hold; returns the end time."""
    rate = modes.distance_rate_mps
    script.at(t, mode_switch="auto_horizontal")
    script.at(t + 1.0, pitch=-1.0)
    t += 1.0 + (modes.hold_max_m - retreat_from) / rate + 0.5
    distance = float(rng.choice(HOLD_DISTANCES_M))
    script.at(t, pitch=1.0)
    t += (modes.hold_max_m - distance) / rate
    script.at(t, pitch=0.0)
    side = float(rng.choice((-1.0, 1.0)))
    t = _traverse(script, t + SETTLE_S, "auto_horizontal", side, 1.0, TRAVERSE_S)
    script.holds.append(Hold(t + SETTLE_S, t + SETTLE_S + HOLD_S, "auto_horizontal"))
    return t + SETTLE_S + HOLD_S


def _manual_horizontal(script: _Script, t: float, rng) -> float:
    """Engage Manual-horizontal at t, move away from the wall and back, sideways and back,
    hold; returns the end time."""
    script.at(t, mode_switch="manual_horizontal")
    t = _there_and_back(script, t + 1.0, "pitch", -MOVE_STICK, MOVE_S)
    side = float(rng.choice((-1.0, 1.0)))
    t = _traverse(script, t + 1.0, "manual_horizontal", side, MOVE_STICK, MOVE_S)
    script.holds.append(Hold(t + SETTLE_S, t + SETTLE_S + HOLD_S, "manual_horizontal"))
    return t + SETTLE_S + HOLD_S


def _traverse(
    script: _Script, t: float, mode: str, side: float, stick: float, move_s: float
) -> float:
    """A roll stick of ``stick`` to ``side`` and back from t (the pilot may mirror it)."""
    end = _there_and_back(script, t, "roll", side * stick, move_s)
    script.traverses.append(Traverse(t, end, mode, side))
    return end


def _there_and_back(script: _Script, t: float, stick: str, value: float, move_s: float) -> float:
    script.at(t, **{stick: value})
    script.at(t + move_s, **{stick: 0.0})
    script.at(t + move_s + 1.0, **{stick: -value})
    script.at(t + 2 * move_s + 1.0, **{stick: 0.0})
    return t + 2 * move_s + 1.0


def _fault(rng, hold: Hold, kinds: tuple[str, ...], limit: tuple[int, int]) -> Fault | None:
    """A random fault in a hold, starting 1 s in at the earliest and leaving ANSWER_S after
    its end; None if no kind fits the hold's mode."""
    allowed = [k for k in kinds if hold.mode in HORIZONTAL or k in MANUAL_KINDS]
    if not allowed:
        return None
    kind = str(rng.choice(allowed))
    duration = round(float(rng.uniform(*DURATIONS_S.get(kind, DURATION_S))), 1)
    start = round(float(rng.uniform(hold.start + 1.0, hold.end - duration - ANSWER_S)), 2)
    count = limit[1] if kind == "thruster_stuck" else limit[0]
    magnitude, rate = {
        "lidar_noisy": (rng.uniform(0.02, 0.2), 0.0),
        "lidar_opening": (rng.uniform(0.5, 2.0), 0.0),
        "uwb_spikes": (rng.uniform(0.3, 1.0), rng.uniform(0.5, 3.0)),
        "uwb_bias_step": (rng.uniform(0.1, 0.3), 0.0),
        "uwb_multipath": (rng.choice((-1.0, 1.0)) * rng.uniform(0.3, 0.5), 0.0),  # either way
        "gust": (rng.uniform(1.0, 3.0), 0.0),
    }.get(kind, (0.0, 0.0))
    return Fault(
        start,
        kind,
        duration,
        index=int(rng.integers(count)),
        magnitude=round(float(magnitude), 2),
        rate_hz=round(float(rate), 2),
    )


# --- judging ----------------------------------------------------------------------------------


def assess_soak(run_dir: Path, scenario: Scenario, config: CompanionConfig) -> dict:
    """The soak's figures and checks from its logs (module docstring)."""
    truth = read_csv(run_dir / "truth.csv")
    events = read_events(run_dir / "companion" / "events.jsonl")
    ticks, log = tick_log(
        run_dir / "companion" / "ticks.csv",
        control_period_s(config),
        run_dir / RUN_QUEUE_CSV,
        truth["t_mono"],
    )
    exit_code = json.loads((run_dir / "summary.json").read_text())["companion_exit_code"]
    safe, safety_checks = safety(truth, config)
    along = along_wall(scenario.world.wall().normal)
    faults = [_answer(f, truth, ticks, events, along) for f in scenario.faults]
    windows = [(f["onset_mono"], f["onset_mono"] + f["duration_s"] + ANSWER_S) for f in faults]
    unprovoked = [
        e
        for e in events
        if e["kind"] == "failsafe"
        and e["reason"] not in ("deadline_missed", "stopping")
        and not any(a <= e["t"] <= b for a, b in windows)
    ]
    kinds = [e["kind"] for e in events]
    figures = {
        "duration_s": float(truth["t"][-1]),
        "faults_injected": len(faults),
        "faults_answered": sum(f["answered"] for f in faults),
        "failsafes_taken": sum(f["reaction"] != "handled" for f in faults),
        **safe,
        "log": log,
        "events": len(events),
        "deadline_misses": sum(e.get("reason") == "deadline_missed" for e in events),
        "unprovoked_failsafes": unprovoked,
        "companion_exit_code": exit_code,
        "exceptions": exceptions(events),
        "simulator_max_gap_s": simulator_max_gap_s(truth),
        "simulator_gaps": int(np.sum(np.diff(truth["t_mono"]) > SIM_MAX_GAP_S)),
        "lidars_back": lidars_back(scenario.faults, truth, ticks),
        "faults": faults,
    }
    figures["checks"] = {
        **safety_checks,
        "log_complete": log_complete(log),
        "events_complete": bool(kinds) and kinds[0] == "start" and kinds[-1] == "stopped",
        "faults_answered": figures["faults_answered"] == len(faults),
        "lidars_back": all(b["used"] > 0.5 for b in figures["lidars_back"]),
        "no_unprovoked_failsafe": not unprovoked,
        "no_crash": not figures["exceptions"] and exit_code == 0,
    }
    figures["passed"] = all(figures["checks"].values())
    return figures


def _answer(
    fault: Fault, truth: dict, ticks: dict, events: list[dict], along_ned: np.ndarray
) -> dict:
    """What the companion did about one fault: the first failsafe from its onset to
    ANSWER_S after its end, and whether that is the one it must cause (EXPECTED); and the
    vehicle's largest speed along the wall (along_ned: world NED) in the same time."""
    onset = float(np.interp(fault.t, truth["t"], truth["t_mono"]))
    before = np.searchsorted(ticks["t"], onset, side="right") - 1
    mode = ticks["mode"][max(before, 0)]
    expected = EXPECTED["horizontal" if mode in HORIZONTAL else "manual"].get(fault.kind, set())
    taken = [
        e
        for e in events
        if e["kind"] == "failsafe"
        and e["reason"] not in ("deadline_missed", "stopping")
        and onset <= e["t"] <= onset + fault.duration_s + ANSWER_S
    ]
    reaction = taken[0]["reason"] if taken else "handled"
    return {
        **asdict(fault),
        "onset_mono": onset,
        "mode": mode,
        "expected": sorted(expected) or ["handled"],
        "reaction": reaction,
        "after_s": taken[0]["t"] - onset if taken else None,
        "answered": reaction in expected if expected else True,
        "max_along_wall_speed_mps": max_along_wall_speed(
            truth, along_ned, fault.t, fault.t + fault.duration_s + ANSWER_S
        ),
    }


# --- the command --------------------------------------------------------------------------------


def soak(out: Path, duration_s: float, seed: int, kinds: tuple[str, ...] = SOAK_KINDS) -> dict:
    """Generate, fly and judge the soak in out (emptied); writes soak.json and soak.md."""
    shutil.rmtree(out, ignore_errors=True)  # the companion's event log appends
    out.mkdir(parents=True)
    config = load_config(DEFAULT_CONFIG)
    scenario = soak_scenario(duration_s, seed, config, kinds)
    print(f"soak: {duration_s:g} s, {len(scenario.faults)} faults, seed {seed}", file=sys.stderr)
    scenario.pilot.watch(out / "truth.csv")  # written by the simulator from its start
    try:
        with RunQueueMonitor(out / RUN_QUEUE_CSV):
            run_sitl(scenario, out, config_path=DEFAULT_CONFIG)
    finally:
        scenario.pilot.close()
    result = {
        "seed": seed,
        "run_dir": str(out),
        **assess_soak(out, scenario, config),
        "traverses": scenario.pilot.traverses_flown,
    }
    (out / "soak.json").write_text(json.dumps(result, indent=2))
    (out / "soak.md").write_text(report(result, config))
    return result


def report(result: dict, config: CompanionConfig) -> str:
    checks = result["checks"]
    failed = [k for k, ok in checks.items() if not ok]
    log, traverses = result["log"], result["traverses"]
    lines = [
        f"# Soak: {result['duration_s']:.0f} s, seed {result['seed']}: "
        + ("every target met" if not failed else "FAILED: " + ", ".join(failed)),
        "",
        f"- faults: {result['faults_injected']} injected, {result['faults_answered']} answered "
        f"({result['failsafes_taken']} with a failsafe, the others handled)",
        f"- LIDARs used again within {BACK_S[1]:g} s of their faults' ends: "
        f"{sum(b['used'] > 0.5 for b in result['lidars_back'])}/{len(result['lidars_back'])}",
        f"- failsafes without a fault: {len(result['unprovoked_failsafes'])}; "
        f"missed MPC deadlines: {result['deadline_misses']}",
        f"- min tool clearance {result['min_tool_clearance_m']:.3f} m (>= "
        f"{config.mpc.clearance_m}), max contact speed "
        f"{result['max_contact_speed_mps']:.3f} m/s (<= {MAX_CONTACT_SPEED_MPS}), max tilt "
        f"{result['max_tilt_deg']:.2f} deg while the companion flew (<= {MAX_TILT_DEG}; "
        f"{result['max_tilt_autopilot_deg']:.2f} deg in the autopilot's own modes, not judged)",
        f"- tick log: {log['rows']} rows, {log['unparsed_rows']} unparsed, max gap "
        f"{log['max_gap_s'] * 1000:.0f} ms; over {log['gap_limit_s'] * 1000:.0f} ms "
        f"({GAP_PERIODS} periods): {len(log['gaps'])} gaps the companion's, "
        f"{len(log['machine_gaps'])} the machine's (its main thread waiting for a CPU, or the "
        "simulator frozen with it)",
        f"- simulator: max gap {result['simulator_max_gap_s'] * 1000:.0f} ms, "
        f"{result['simulator_gaps']} over {SIM_MAX_GAP_S * 1000:.0f} ms",
        f"- events: {result['events']}, exceptions: {len(result['exceptions'])}, exit code "
        f"{result['companion_exit_code']}",
        f"- sideways traverses: {len(traverses)}, {sum(t['flipped'] for t in traverses)} of "
        f"them towards the middle against the script's side (the vehicle more than "
        f"{DEADBAND_M} m off it at their start)",
        "",
        "| t (s) | fault | duration (s) | mode | expected | reaction | after (s) | answered "
        "| max along-wall m/s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for f in result["faults"]:
        after = "" if f["after_s"] is None else f"{f['after_s']:.2f}"
        lines.append(
            f"| {f['t']:.1f} | {_describe(f)} | {f['duration_s']:.1f} | {f['mode']} | "
            f"{' or '.join(f['expected'])} | {f['reaction']} | {after} | "
            f"{'yes' if f['answered'] else 'NO'} | {f['max_along_wall_speed_mps']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def _describe(f: dict) -> str:
    text = f["kind"]
    if f["kind"].startswith("lidar_") or f["kind"] == "thruster_stuck":
        text += f" #{f['index'] + 1}"
    if f["magnitude"]:
        text += f" {f['magnitude']:g} {'N' if f['kind'] == 'gust' else 'm'}"
    if f["rate_hz"]:
        text += f" {f['rate_hz']:g}/s"
    return text


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nwps soak", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--duration", type=float, default=3600.0, help="scenario seconds")
    parser.add_argument("--seed", type=int, default=1, help="the flight's and faults' seed")
    args = parser.parse_args(argv)
    if not args.duration > 0:
        parser.error("--duration must be positive")
    out = Path(args.out)
    result = soak(out, args.duration, args.seed)
    print((out / "soak.md").read_text().splitlines()[0])
    print(f"{out}/soak.md, {out}/soak.json")
    return 0 if result["passed"] else 1
