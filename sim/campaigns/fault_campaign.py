"""`nwps faults --out DIR [--quick]`: every fault, in each horizontal mode, near the wall.

Each case is one SITL run (sim.sitl_command.run_sitl: the real companion against the
simulator, in real time) of the scenario faults_near_wall in Auto- or Manual-horizontal,
holding about 1.2 m from the wall, with the fault injected at FAULT_T. Each run is judged
from its own logs: what the companion did (failsafes and modes from events.jsonl and
ticks.csv), whether the vehicle stayed safe (truth.csv: the tool never closer than
[mpc].clearance_m, contact speed, tilt; the speed along the wall after the fault, judged
where the case sets a target) and whether the companion's log is complete (every
row parses, no gap beyond GAP_PERIODS control periods). A run in which the simulator itself
fell behind real time (a truth.csv gap over SIM_MAX_GAP_S: a loaded machine starves it, and
the autopilot then sees RC loss) tests nothing: it is run again, up to RETRIES times, and
reported as invalid if it never keeps time. DIR/faults.json holds every figure, DIR/faults.md
the table; each run's directory is DIR/<mode>/<case>/.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import json
import math
import os
import shutil
import sys
import threading
import time
import tomllib
from pathlib import Path

import numpy as np

from companion.config import DEFAULT_CONFIG, CompanionConfig, dump_toml, load_config
from sim.physics.world import along_wall
from sim.scenario import Fault, load_scenario
from sim.sitl_command import run_sitl
from sim.summary import read_csv, under_offboard

FAULT_T = 12.0  # s of scenario time: the hold at 1.2 m has settled
GAP_PERIODS = 3  # a tick log gap longer than this many control periods is a lost row
MAX_CONTACT_SPEED_MPS = 0.1
SIM_MAX_GAP_S = 0.1  # the simulator's own log (50 Hz) late by more: the run is invalid
BYSTANDER_PERIOD_S = 0.02  # the simulator's truth log, as a witness of the machine stalling
RETRIES = 1
MAX_TILT_DEG = 5.0
RUN_QUEUE_CSV = "companion_run_queue.csv"  # RunQueueMonitor's file in a run's directory
MONITOR_PERIOD_S = 0.01  # RunQueueMonitor's samples: a gap's wait is known to 2 of these
MODES = {
    "auto_horizontal": "auto_horizontal_near_wall",
    "manual_horizontal": "manual_horizontal_near_wall",
}
QUICK = ("lidar_port_lost", "lidar_garbage", "thruster_stuck")
IN_TURN_S = 2.5  # the in-turn LIDAR cases: one LIDAR's fault starts this long after the last
BACK_S = (0.5, 1.5)  # after a LIDAR fault ends, the estimate must use it again in this window
ALONG_AFTER_S = 3.0  # the along-wall speed: from the fault's onset to this long after its end


@dataclasses.dataclass(frozen=True)
class Case:
    name: str
    injected: str  # what the fault is, for the report
    faults: tuple[Fault, ...] = ()
    config: dict = dataclasses.field(default_factory=dict)  # {section: {key: value}} overrides
    duration_s: float | None = None  # the flight's, when the faults need more than its 20 s
    max_along_wall_speed_mps: float | None = None  # a target for this case, when set


def _f(kind: str, duration_s: float = 4.0, **kw) -> tuple[Fault, ...]:
    return (Fault(FAULT_T, kind, duration_s, **kw),)


def _in_turn(kind: str, duration_s: float) -> tuple[Fault, ...]:
    """The fault on each LIDAR in turn, IN_TURN_S apart: one at a time, each back (a port
    reopened within its 0.5 s retry) before the next goes."""
    return tuple(Fault(FAULT_T + i * IN_TURN_S, kind, duration_s, index=i) for i in range(4))


CASES = (
    Case("lidar_dead", "LIDAR 1 sends nothing for 4 s", _f("lidar_dead")),
    Case(
        "lidars_all_dead",
        "all four LIDARs send nothing for 4 s",
        tuple(Fault(FAULT_T, "lidar_dead", 4.0, index=i) for i in range(4)),
    ),
    Case(
        "lidars_dead_in_turn",
        f"each LIDAR in turn sends nothing for 1.5 s, {IN_TURN_S:g} s apart",
        _in_turn("lidar_dead", 1.5),
        duration_s=23.0,
    ),
    Case("lidar_stuck", "LIDAR 1 repeats its last frame for 4 s", _f("lidar_stuck")),
    Case("lidar_noisy", "LIDAR 1 +0.1 m sigma noise for 4 s", _f("lidar_noisy", magnitude=0.1)),
    Case(
        "lidar_opening",
        "LIDAR 1 reads 1.5 m further (an opening) for 4 s",
        _f("lidar_opening", magnitude=1.5),
    ),
    Case(
        "lidar_port_lost",
        "LIDAR 1's serial device vanishes for 2 s, back on the same path",
        _f("lidar_port_lost", 2.0),
    ),
    Case(
        "lidar_ports_lost_in_turn",
        f"each LIDAR's serial device in turn gone for 1 s, {IN_TURN_S:g} s apart, back on its path",
        _in_turn("lidar_port_lost", 1.0),
        duration_s=23.0,
    ),
    Case(
        "lidar_garbage",
        "LIDAR 1: a corrupt and a truncated frame before every good one (200/s) for 4 s",
        _f("lidar_garbage"),
    ),
    Case("uwb_outage", "the Pozyx fails every positioning for 4 s", _f("uwb_outage")),
    Case(
        "uwb_spikes",
        "UWB fixes jump 1 m (random horizontal direction), 2 per s on average, for 4 s",
        _f("uwb_spikes", magnitude=1.0, rate_hz=2.0),
    ),
    Case(
        "uwb_bias_step",
        "every UWB fix 0.3 m towards the wall from 12 s to the end",
        _f("uwb_bias_step", math.inf, magnitude=0.3),
    ),
    Case(
        "uwb_multipath",
        "every UWB fix 0.4 m along the wall (east) for 0.3 s: a multipath burst, ~7 fixes",
        _f("uwb_multipath", 0.3, magnitude=0.4),
        # The fixes move 0.4 m in 0.3 s, a phantom 1.3 m/s along the wall, and move back. The
        # estimate may take some of it, but the vehicle must not fly after it: no faster
        # along the wall than the pilot's full-stick traverse in Auto-horizontal (0.3 m/s),
        # where the hour soak's bursts flew it at 1.2-1.5 m/s into a side wall.
        max_along_wall_speed_mps=0.3,
    ),
    Case("rc_lost", "no RC_CHANNELS for 4 s", _f("rc_lost")),
    Case(
        "mode_switch_glitch",
        "the mode switch flickers to the other positions (40 ms every 0.1 s) for 3 s",
        _f("mode_switch_glitch", 3.0),
    ),
    Case(
        "link_lost", "the autopilot sends nothing (heartbeat lost) for 4.5 s", _f("link_lost", 4.5)
    ),
    Case(
        "pilot_takeover",
        "the autopilot leaves OFFBOARD for POSCTL on its own",
        _f("pilot_takeover", 0.1),
    ),
    Case(
        "mpc_deadline",
        "every MPC solve misses its deadline ([mpc].deadline_s = 1e-7 s), the whole flight",
        config={"mpc": {"deadline_s": 1e-7}},
    ),
    Case(
        "mpc_failing",
        "every MPC solve fails ([mpc].weight_slack = 1e100: the QP is numerically broken, "
        "DAQP reports it infeasible), the whole flight",
        config={"mpc": {"weight_slack": 1e100}},
    ),
    Case(
        "thruster_stuck",
        "thruster 1 (x_left) gives no force whatever its command for 4 s",
        _f("thruster_stuck"),
    ),
    Case("gust", "3 N towards the wall for 3 s", _f("gust", 3.0, magnitude=3.0)),
    Case(
        "companion_sigkill",
        "the companion killed with SIGKILL (thruster board backend)",
        _f("companion_sigkill", 0.1),
        config={"thruster_output": {"backend": "board"}},
    ),
)


# --- judging one run ------------------------------------------------------------------------


def assess(run_dir: Path, case: Case, config: CompanionConfig, along_ned: np.ndarray) -> dict:
    """The figures of one run from its logs (see the module docstring), against the
    configuration it flew with; along_ned is the wall's horizontal direction (world NED)."""
    truth = read_csv(run_dir / "truth.csv")
    events = read_events(run_dir / "companion" / "events.jsonl")
    onset_mono = _fault_onset_mono(truth, case)
    end = float(truth["t_mono"][-1])  # the flight's end; the companion's stop tick is after
    failsafes = [e for e in events if e["kind"] == "failsafe" and e["t"] >= onset_mono]
    # A late MPC solve is the machine's doing unless the case asks for it (mpc_deadline).
    caused = [e for e in failsafes if e["reason"] != "deadline_missed" or not case.faults]
    reaction = None
    if caused:
        reaction = {"failsafe": caused[0]["reason"], "after_s": caused[0]["t"] - onset_mono}
    ticks, log = tick_log(
        run_dir / "companion" / "ticks.csv",
        control_period_s(config),
        run_dir / RUN_QUEUE_CSV,
        truth["t_mono"],
    )
    killed = any(f.kind == "companion_sigkill" for f in case.faults)
    exit_code = json.loads((run_dir / "summary.json").read_text())["companion_exit_code"]
    safe, safety_checks = safety(truth, config)
    start = min((f.t for f in case.faults), default=0.0)
    end_s = max((f.t + f.duration_s for f in case.faults), default=0.0) + ALONG_AFTER_S
    figures = {
        "first_reaction": reaction,
        "failsafes": sorted({e["reason"] for e in failsafes}),
        "modes_after_fault": _modes_entered(
            [m for t, m in zip(ticks["t"], ticks["mode"], strict=True) if onset_mono <= t <= end]
        ),
        **safe,
        "max_along_wall_speed_mps": max_along_wall_speed(truth, along_ned, start, end_s),
        "log": log,
        "companion_exit_code": exit_code,
        "exceptions": exceptions(events),
    }
    figures["checks"] = {
        **safety_checks,
        "log_complete": log_complete(log),
        "no_crash": not figures["exceptions"] and exit_code == (-9 if killed else 0),
    }
    if case.max_along_wall_speed_mps is not None:
        figures["checks"]["along_wall_speed"] = (
            figures["max_along_wall_speed_mps"] <= case.max_along_wall_speed_mps
        )
    if not killed and any(f.kind.startswith("lidar_") for f in case.faults):
        figures["lidars_back"] = lidars_back(case.faults, truth, ticks)
        figures["checks"]["lidars_back"] = all(b["used"] > 0.5 for b in figures["lidars_back"])
    if killed:  # nothing in the companion runs: the thruster board's watchdog must stop them
        watchdog_s = config.thruster_output.board_watchdog_s
        figures["checks"]["thrusters_stopped"] = _thrusters_stopped(truth, case, watchdog_s)
    figures["passed"] = all(figures["checks"].values())
    figures["simulator_max_gap_s"] = simulator_max_gap_s(truth)
    figures["valid"] = figures["simulator_max_gap_s"] <= SIM_MAX_GAP_S
    return figures


# --- shared with the soak (sim/campaigns/soak.py) -------------------------------------------


def control_period_s(config: CompanionConfig) -> float:
    return 1.0 / config.link.control_rate_hz


def safety(truth: dict, config: CompanionConfig) -> tuple[dict, dict]:
    """The safety figures over a whole run (truth.csv) and their checks against the targets:
    the tool never nearer the wall than [mpc].clearance_m, contact speed, and the tilt while
    the companion flies (OFFBOARD, past the hand-over: sim.summary.under_offboard). The
    autopilot's own modes (take-off, its position hold after a failsafe, tilting up to its
    MPC_TILTMAX_AIR) are reported beside it, not judged: the target is the NWPS's."""
    in_flight = truth["d"] < truth["d"][0] - 0.2
    tilt = np.degrees(np.hypot(truth["roll"], truth["pitch"]))
    companion = under_offboard(truth["t"], truth["mode"]) & in_flight
    autopilot = in_flight & ~companion
    figures = {
        "min_tool_clearance_m": float(np.nanmin(truth["tool_clearance_m"])),
        "max_contact_speed_mps": float(np.nanmax(truth["contact_speed_mps"])),
        "max_tilt_deg": float(tilt[companion].max()) if companion.any() else 0.0,
        "max_tilt_autopilot_deg": float(tilt[autopilot].max()) if autopilot.any() else 0.0,
    }
    checks = {
        "clearance": figures["min_tool_clearance_m"] >= config.mpc.clearance_m,
        "contact_speed": figures["max_contact_speed_mps"] <= MAX_CONTACT_SPEED_MPS,
        "tilt": figures["max_tilt_deg"] <= MAX_TILT_DEG,
    }
    return figures, checks


def max_along_wall_speed(truth: dict, along_ned: np.ndarray, start: float, end: float) -> float:
    """The vehicle's largest speed along the wall (truth.csv; along_ned: the wall's horizontal
    unit vector, world NED) from scenario time start to end (s), m/s."""
    window = (truth["t"] >= start) & (truth["t"] <= end)
    speed = np.abs(truth["vn"] * along_ned[0] + truth["ve"] * along_ned[1])
    return float(speed[window].max()) if window.any() else math.nan


def lidars_back(faults, truth: dict, ticks: dict) -> list[dict]:
    """For each LIDAR fault that ends BACK_S[1] before the flight does: the fraction of the
    ticks in BACK_S after its end whose estimate used that LIDAR again."""
    end_of_flight = float(truth["t"][-1])
    back = []
    for f in faults:
        if not f.kind.startswith("lidar_") or f.t + f.duration_s + BACK_S[1] > end_of_flight:
            continue
        start, stop = np.interp(f.t + f.duration_s + np.array(BACK_S), truth["t"], truth["t_mono"])
        used = [u[f.index] == "1" for t, u in zip(ticks["t"], ticks["lidars_used"], strict=True)
                if start <= t < stop]  # fmt: skip
        back.append({"kind": f.kind, "index": f.index, "used": float(np.mean(used or [0.0]))})
    return back


def simulator_max_gap_s(truth: dict) -> float:
    return float(np.max(np.diff(truth["t_mono"])))


def exceptions(events: list[dict]) -> list[str]:
    return [e["message"] for e in events if e["kind"] == "exception"]


def log_complete(log: dict) -> bool:
    return log["unparsed_rows"] == 0 and not log["gaps"]


def _thrusters_stopped(truth: dict, case: Case, watchdog_s: float) -> bool:
    """Every thruster command the vehicle got is zero from the watchdog's timeout (plus a
    0.1 s board poll) after the fault to the end."""
    after = truth["t"] >= case.faults[0].t + watchdog_s + 0.1
    commands = np.column_stack([truth[f"u{i}"] for i in range(1, 5)])[after]
    return bool(after.any() and np.all(np.abs(commands) < 1e-9))


def _fault_onset_mono(truth: dict, case: Case) -> float:
    """The monotonic time of the first fault's onset; the scenario's start for none."""
    t = min((f.t for f in case.faults), default=0.0)
    return float(np.interp(t, truth["t"], truth["t_mono"]))


def tick_log(
    path: Path, period_s: float, waits: Path | None = None, bystander: np.ndarray | None = None
) -> tuple[dict, dict]:
    """The tick log's columns and its completeness: rows that do not parse, and gaps longer
    than GAP_PERIODS periods plus the resolution of its time column (the most decimals any
    row has: the log writes 10 significant digits, 0.1 ms on a monotonic clock of 10^4 s).

    A gap that is within the limit once the machine's share is taken out is the machine's
    (``machine_gaps``), not the companion's (``gaps``). The machine's share is the longer of:
    the time the companion's main thread spent runnable but not run (``waits``,
    RunQueueMonitor's file: the CPUs busy elsewhere), and the time an independent process on
    the same clock stood still too (``bystander``: the simulator's log times, rows every
    BYSTANDER_PERIOD_S; both frozen at once is the machine stalling every process, which no
    run queue shows)."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    good = [r for r in body if len(r) == len(header) and _is_number(r[0])]
    ticks = {name: [r[i] for r in good] for i, name in enumerate(header)}
    decimals = max((len(v.partition(".")[2]) for v in ticks["t"]), default=0)
    t = np.array([float(v) for v in ticks["t"]])
    ticks["t"] = t
    limit = GAP_PERIODS * period_s + 10.0**-decimals
    steps = np.diff(t)
    wait_at = _run_queue_waits(waits)
    gaps, machine = [], []
    for i in np.flatnonzero(steps > limit):
        waited = wait_at(t[i], t[i + 1])
        stalled = _stood_still(bystander, t[i], t[i + 1])
        gap = {
            "at": float(t[i]),
            "gap_s": float(steps[i]),
            "run_queue_wait_s": waited,
            "bystander_stall_s": stalled,
        }
        share = max(waited or 0.0, stalled)
        (machine if steps[i] - share <= limit else gaps).append(gap)
    return ticks, {
        "rows": len(body),
        "unparsed_rows": len(body) - len(good),
        "gap_limit_s": limit,
        "max_gap_s": float(steps.max()) if steps.size else math.nan,
        "gaps": gaps,
        "machine_gaps": machine,
    }


def _stood_still(times: np.ndarray | None, a: float, b: float) -> float:
    """How long (s) of a..b a process logging every BYSTANDER_PERIOD_S at ``times`` went
    without a row beyond its period (0 without its times)."""
    if times is None or len(times) < 2:
        return 0.0
    i, j = max(np.searchsorted(times, a) - 1, 0), min(np.searchsorted(times, b) + 1, len(times))
    starts, ends = times[i : j - 1] + BYSTANDER_PERIOD_S, times[i + 1 : j]
    overlap = np.minimum(ends, b) - np.maximum(starts, a)
    return float(np.sum(overlap[overlap > 0]))


def _run_queue_waits(path: Path | None):
    """(a, b) -> the run-queue wait (s) of the companion's main thread between the monitor's
    samples bracketing a..b (None without samples there); at most two sample periods of
    wait beside the gap can be in it."""
    if path is None or not path.exists():
        return lambda a, b: None
    samples = np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)
    t, wait = samples[:, 0], samples[:, 2]

    def waited(a: float, b: float) -> float | None:
        i, j = np.searchsorted(t, a, side="right") - 1, np.searchsorted(t, b)
        return float(wait[j] - wait[i]) if i >= 0 and j < len(t) else None

    return waited


class RunQueueMonitor:
    """While a SITL run lasts, the CPU time and run-queue wait (/proc/PID/schedstat, Linux)
    of the companion's main thread every MONITOR_PERIOD_S, to a CSV ``t_mono,run_s,wait_s``:
    the evidence that a late tick was the machine's (see tick_log). The companion is this
    process's child running ``companion.cli run``."""

    def __init__(self, path: Path):
        self.path = path
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, name="run-queue", daemon=True)

    def __enter__(self) -> RunQueueMonitor:
        self._thread.start()
        return self

    def __exit__(self, *_) -> None:
        self._stop.set()
        self._thread.join()

    def _sample(self) -> None:
        pid = None
        with open(self.path, "w") as out:
            out.write("t_mono,run_s,wait_s\n")
            while not self._stop.wait(MONITOR_PERIOD_S):
                pid = pid or _companion_child()
                try:
                    run_ns, wait_ns, _ = Path(f"/proc/{pid}/schedstat").read_text().split()
                except (OSError, ValueError):
                    pid = None  # not started yet, or gone
                    continue
                out.write(f"{time.monotonic():.4f},{int(run_ns) / 1e9},{int(wait_ns) / 1e9}\n")


def _companion_child() -> int | None:
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
            command = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        ppid = int(stat[stat.rindex(")") + 2 :].split()[1])
        if ppid == os.getpid() and b"companion.cli" in command and b"run" in command:
            return int(entry.name)
    return None


def _is_number(text: str) -> bool:
    try:
        return math.isfinite(float(text))
    except ValueError:
        return False


def _modes_entered(modes: list[str]) -> list[str]:
    return [m for i, m in enumerate(modes) if i == 0 or modes[i - 1] != m]


def read_events(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


# --- the campaign ---------------------------------------------------------------------------


def run_case(case: Case, mode: str, out: Path) -> dict:
    """One SITL run of a case in a horizontal mode, in out (emptied); returns its figures."""
    shutil.rmtree(out, ignore_errors=True)  # the companion's event log appends
    out.mkdir(parents=True)
    load = os.getloadavg()[0]
    config_path = DEFAULT_CONFIG
    if case.config:
        data = tomllib.loads(DEFAULT_CONFIG.read_text())
        for section, values in case.config.items():
            data.setdefault(section, {}).update(values)
        config_path = out / "vehicle.toml"
        config_path.write_text(dump_toml(data))
    config = load_config(config_path)
    scenario = dataclasses.replace(load_scenario(MODES[mode], config), faults=case.faults)
    if case.duration_s is not None:
        scenario = dataclasses.replace(scenario, duration_s=case.duration_s)
    with RunQueueMonitor(out / RUN_QUEUE_CSV):
        run_sitl(scenario, out, config_path=config_path)
    along = along_wall(scenario.world.wall().normal)
    return {
        "case": case.name,
        "mode": mode,
        "injected": case.injected,
        "faults": [dataclasses.asdict(f) for f in case.faults],
        "config": case.config,
        "run_dir": str(out),
        "load_average_1min": load,
        **assess(out, case, config, along),
    }


def campaign(out: Path, quick: bool = False) -> list[dict]:
    """Every case in each horizontal mode (quick: QUICK in Auto-horizontal); writes
    out/faults.json and out/faults.md as it goes, so an interrupted campaign keeps its runs."""
    cases = [c for c in CASES if not quick or c.name in QUICK]
    modes = ["auto_horizontal"] if quick else list(MODES)
    plan = [(mode, case) for mode in modes for case in cases]
    results = []
    for n, (mode, case) in enumerate(plan, 1):
        print(f"[{n}/{len(plan)}] {mode} {case.name}: {case.injected}", file=sys.stderr)
        for attempt in range(1 + RETRIES):
            result = run_case(case, mode, out / mode / case.name)
            result["attempts"] = attempt + 1
            print(f"  -> {verdict(result)}", file=sys.stderr)
            if result["valid"]:
                break
        results.append(result)
        write_reports(results, out, quick)
    return results


def verdict(result: dict) -> str:
    if not result["valid"]:
        return f"INVALID: the simulator fell {result['simulator_max_gap_s'] * 1000:.0f} ms behind"
    failed = [k for k, v in result["checks"].items() if not v]
    return "FAILED: " + ", ".join(failed) if failed else "ok"


def write_reports(results: list[dict], out: Path, quick: bool) -> None:
    clearance = load_config().mpc.clearance_m
    (out / "faults.json").write_text(
        json.dumps({"quick": quick, "fault_t_s": FAULT_T, "results": results}, indent=2)
    )
    valid = [r for r in results if r["valid"]]
    passed = sum(r["passed"] for r in valid)
    lines = [
        f"# Fault campaign{' (--quick)' if quick else ''}: {passed}/{len(valid)} survived"
        f"{f', {len(results) - len(valid)} runs invalid' if len(valid) < len(results) else ''}",
        "",
        f"Faults from {FAULT_T:g} s of each run, holding ~1.2 m from the wall. Targets: tool "
        f"clearance >= {clearance} m, contact speed <= {MAX_CONTACT_SPEED_MPS} m/s, tilt <= "
        f"{MAX_TILT_DEG} deg while the companion flies (the autopilot's own modes in brackets, "
        f"not judged), the speed along the wall from the onset to {ALONG_AFTER_S:g} s after "
        "the fault's end where the case sets a target, every tick row parsed and no gap > "
        f"{GAP_PERIODS} control periods, no exception, exit code 0 (-9 when killed). A run is "
        f"invalid when the simulator itself fell more than {SIM_MAX_GAP_S * 1000:.0f} ms "
        "behind real time.",
        "",
        "| mode | fault | injected | companion's first reaction | modes after | min clearance m "
        "| contact m/s | max tilt deg | max along-wall m/s | log | result |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        reaction = r["first_reaction"]
        took = (
            "none" if reaction is None else f"{reaction['failsafe']} +{reaction['after_s']:.2f} s"
        )
        log = r["log"]
        log_text = f"{log['rows']} rows, max gap {log['max_gap_s'] * 1000:.0f} ms"
        if log["unparsed_rows"] or log["gaps"]:
            log_text += f", {log['unparsed_rows']} unparsed, {len(log['gaps'])} gaps"
        lines.append(
            f"| {r['mode']} | {r['case']} | {r['injected']} | {took} | "
            f"{' > '.join(r['modes_after_fault'])} | {r['min_tool_clearance_m']:.3f} | "
            f"{r['max_contact_speed_mps']:.3f} | {r['max_tilt_deg']:.2f} "
            f"({r['max_tilt_autopilot_deg']:.2f}) | {r['max_along_wall_speed_mps']:.2f} | "
            f"{log_text} | "
            f"{verdict(r)} |"
        )
    (out / "faults.md").write_text("\n".join(lines) + "\n")


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nwps faults", description=__doc__.splitlines()[0])
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--quick", action="store_true", help=f"only {', '.join(QUICK)}")
    args = parser.parse_args(argv)
    out = Path(args.out)
    results = campaign(out, args.quick)
    passed = sum(r["passed"] and r["valid"] for r in results)
    print(f"{passed}/{len(results)} survived; {out}/faults.md, {out}/faults.json")
    return 0 if passed == len(results) else 1
