"""`nwps sim SCENARIO --out DIR`: the real companion against the simulator, in real time.

The simulator (vehicle, mock autopilot on loopback UDP, sensors on pseudo-terminals, the
scripted transmitter) runs in this process. The mock is PX4, or ArduCopter when the
configuration says `[link].autopilot = "ardupilot"` (`--config
sitl_configs/x930_ardupilot.toml`). The companion runs as `nwps run` in a child process with
the vehicle's configuration, only its serial paths and link URL swapped for the simulator's.
At the end the companion is stopped with SIGINT (it zeroes the thrusters and hands the
autopilot back, as on a vehicle) and DIR gets summary.json and PNG plots beside the logs:
DIR/truth.csv (simulator), DIR/companion/ticks.csv and events.jsonl (companion).

`nwps demo` is this with the paper's final test.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from companion.config import DEFAULT_CONFIG, load_config
from companion.usage import UsageError
from sim.plots import plot_sitl
from sim.scenario import Scenario, load_scenario, scenario_names
from sim.sitl import SitlWorld
from sim.summary import summarise
from sim.virtual_world import VirtualWorldError, require_tilt

COMPANION_STOP_TIMEOUT_S = 10.0


def run_sitl(
    scenario: str | Scenario,
    out: Path,
    *,
    seed: int | None = None,
    config_path=None,
    virtual_world: bool = False,
):
    """One SITL run (a scenario by name, file or object); returns the summary dict.

    ``virtual_world``: the simulator makes no sensors; the companion runs with
    ``--virtual-world`` and synthesises them from the mock PX4's telemetry (a named scenario).
    """
    config_path = Path(config_path or DEFAULT_CONFIG)
    config = load_config(config_path)
    if not isinstance(scenario, Scenario):
        scenario = load_scenario(scenario, config)
    if scenario.pilot is None:
        raise UsageError(f"{scenario.name} is a conveyor run: it has no flight to fly in SITL")
    if virtual_world:
        try:
            require_tilt(config)
        except VirtualWorldError as e:
            raise UsageError(str(e)) from None
    out.mkdir(parents=True, exist_ok=True)
    world = SitlWorld(scenario, config, out, seed=seed, sensors=not virtual_world)
    runtime = out / "companion.toml"
    runtime.write_text(world.runtime_config(config_path))
    command = [sys.executable, "-m", "companion.cli", "run", "--config", str(runtime)]
    command += ["--log-dir", str(out / "companion")]
    command += ["--virtual-world", scenario.name] if virtual_world else []
    with open(out / "companion.out", "w") as companion_log:
        companion = subprocess.Popen(command, stdout=companion_log, stderr=subprocess.STDOUT)
        started = time.monotonic()
        try:
            world.run(
                threading.Event(),
                on_progress=_progress(scenario.name),
                on_fault=lambda kind: _signal_companion(companion, kind),
            )
        finally:
            print(file=sys.stderr)
            cpu_s = _stop_companion(companion)
            vision = world.autopilot.received.get("VISION_POSITION_ESTIMATE", 0)
            world.close()
    elapsed = time.monotonic() - started
    events = _events(out / "companion" / "events.jsonl")
    summary = summarise(
        out,
        scenario.name,
        events,
        {
            "vision_rate_hz": vision / elapsed,
            "vision_messages": vision,
            "companion_cpu_percent": 100.0 * cpu_s / elapsed,
            "companion_exit_code": companion.returncode,
        },
        towards_wall=scenario.world.wall().normal,
    )
    plot_sitl(out)
    return summary


def _signal_companion(companion: subprocess.Popen, kind: str) -> None:
    _signal(companion, signal.SIGKILL if kind == "companion_sigkill" else signal.SIGTERM)


def _signal(companion: subprocess.Popen, sig: int) -> None:
    """os.kill, not Popen.send_signal: that one reaps an exited child, and the CPU time of a
    reaped child is lost to os.wait4."""
    with contextlib.suppress(ProcessLookupError):
        os.kill(companion.pid, sig)


def _stop_companion(companion: subprocess.Popen) -> float:
    """SIGINT (it zeroes the thrusters and hands back, as on a vehicle), SIGKILL if it has not
    exited within COMPANION_STOP_TIMEOUT_S (after SIGUSR1, which has it print its threads'
    stacks into companion.out); returns the CPU time (user + system, s) it used over its whole
    life, start-up included."""
    _signal(companion, signal.SIGINT)
    deadline = time.monotonic() + COMPANION_STOP_TIMEOUT_S
    while True:
        pid, status, usage = os.wait4(companion.pid, os.WNOHANG)
        if pid:
            companion.returncode = os.waitstatus_to_exitcode(status)
            return usage.ru_utime + usage.ru_stime
        if time.monotonic() > deadline:
            _signal(companion, signal.SIGUSR1)
            time.sleep(0.5)
            _signal(companion, signal.SIGKILL)
            deadline = math.inf
        time.sleep(0.05)


def _events(path: Path) -> list[dict]:
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def _progress(name: str):
    shown = [-1]

    def show(t: float, duration: float) -> None:
        done = int(30 * t / duration)
        if int(t) == shown[0]:
            return
        shown[0] = int(t)
        print(
            f"\r{name} [{'#' * done}{'.' * (30 - done)}] {t:5.1f}/{duration:.0f} s",
            end="",
            file=sys.stderr,
        )

    return show


def print_summary(summary: dict, out: Path) -> None:
    def f(value) -> str:
        return "n/a" if value is None or value != value else f"{value:.3f}"

    nwps, uwb = summary["wall_distance_error_nwps_m"], summary["wall_distance_error_uwb_m"]
    hold, solve = summary["hold_distance_error_m"], summary["mpc_solve_ms"]
    lines = [
        f"scenario {summary['scenario']}: {summary['duration_s']:.0f} s, "
        f"modes {' -> '.join(summary['modes'])}",
        f"  wall distance error: NWPS mean {f(nwps['mean'])} m, p95 {f(nwps['p95'])} m; "
        f"UWB alone mean {f(uwb['mean'])} m, p95 {f(uwb['p95'])} m",
        f"  hold: RMS {f(hold['rms'])} m, max {f(hold['max'])} m; "
        f"min tool clearance {f(summary['min_tool_clearance_m'])} m",
        f"  max tilt in the horizontal modes {f(summary['max_tilt_deg'])} deg",
        f"  vision {f(summary['vision_rate_hz'])} Hz; MPC solve median {f(solve['median'])} ms; "
        f"loop latency p99 {f(summary['loop_latency_ms']['p99'])} ms; "
        f"companion CPU {f(summary['companion_cpu_percent'])} % of a core",
        f"  failsafes: {len(summary['failsafes'])}",
        f"logs, summary.json and plots in {out}/",
    ]
    print("\n".join(lines))


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="nwps sim", description=__doc__.splitlines()[0])
    parser.add_argument("scenario", help=f"one of: {', '.join(scenario_names())}, or a file")
    parser.add_argument("--out", required=True, help="output directory")
    parser.add_argument("--seed", type=int, help="override the scenario's seed")
    parser.add_argument(
        "--config",
        help="vehicle configuration (default: sitl_configs/x930.toml; its [link].autopilot picks "
        "the mock: sitl_configs/x930_ardupilot.toml flies against the mock ArduCopter)",
    )
    parser.add_argument(
        "--virtual-world",
        action="store_true",
        help="the companion synthesises its sensors from the mock PX4's pose (nwps run "
        '--virtual-world; needs propulsion = "tilt")',
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    summary = run_sitl(
        args.scenario,
        out,
        seed=args.seed,
        config_path=args.config,
        virtual_world=args.virtual_world,
    )
    print_summary(summary, out)
    return 0 if summary.get("companion_exit_code") == 0 else 1


def demo(argv: list[str]) -> int:
    """`nwps demo`: the paper's final test in SITL, summarised."""
    if argv and argv[0] in ("-h", "--help"):
        print("usage: nwps demo [--out DIR]  (the paper's final test in SITL)")
        return 0
    out = Path(argv[1]) if len(argv) == 2 and argv[0] == "--out" else Path("runs/demo")
    if argv and len(argv) != 2:
        raise UsageError("usage: nwps demo [--out DIR]")
    summary = run_sitl("final_test", out)
    print_summary(summary, out)
    return 0
