"""Benchmark: the thruster MPC against do-mpc + IPOPT on the paper's final approach.

`nwps bench mpc [--json FILE] [--plot FILE] [--solvers]`

Closed loop on bench.mpc_plant (with an unmodelled wall attraction): 2.5 m -> 1.0 m from the
wall, hold, a sideways traverse at 0.3 m/s, hold. The same controller runs twice, once with
its QP (mpc.qp, CasADi + DAQP) and once with the same problem written in do-mpc (IPOPT,
bench.mpc_baseline); each tick's step() is timed (perf_counter). Reports median and 99th
percentile per tick, their ratio, and the largest difference between the two trajectories.
Both run with a lenient deadline, so that a tick slowed by another process on this shared
machine does not turn into a PD fallback and spoil the trajectory comparison; the ticks that
would have missed the configured deadline are counted instead (deadline_misses).
--solvers also times every CasADi QP plugin on the same run (open loop, same states).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from bench.mpc_plant import PlantVariation, WallPlant
from companion.config import load_config
from mpc.controller import MpcMode, MpcReference, MpcState, ThrusterMpc
from mpc.settings import SOLVERS, MpcSettings

START_M, HOLD_M, TRAVERSE_MPS = 2.5, 1.0, 0.3
SCHEDULE = ((7.0, 0.0), (11.0, TRAVERSE_MPS), (13.0, 0.0))  # (until s, along speed)
VARIATION = PlantVariation(wall_attraction_n=0.3)


def reference(t: float) -> MpcReference:
    speed = next((v for until, v in SCHEDULE if t < until), 0.0)
    return MpcReference(MpcMode.HOLD, HOLD_M, along_speed_mps=speed)


def closed_loop(controller: ThrusterMpc, label: str) -> dict:
    """Run the scenario; returns per-tick times (s), states (d, y, v_x, v_y), forces."""
    plant = WallPlant(controller.model, VARIATION, START_M)
    tick = controller.settings.tick_s
    n = round(SCHEDULE[-1][0] / tick)
    times, states, forces = [], [], []
    for k in range(n):
        state = plant.state()
        start = time.perf_counter()
        command = controller.step(state, reference(k * tick))
        times.append(time.perf_counter() - start)
        plant.advance(command.forces_n, tick)
        states.append([state.distance_m, state.along_m, state.vx_mps, state.vy_mps])
        forces.append(command.forces_n)
        if k % 50 == 0 or k == n - 1:
            print(
                f"\r  {label}: {k + 1}/{n} ticks, d = {state.distance_m:.3f} m", end="", flush=True
            )
    print()
    return {
        "times": np.array(times),
        "states": np.array(states),
        "forces": np.array(forces),
        "fallbacks": controller.fallback_count,
    }


def solver_medians(config, settings: MpcSettings, states: np.ndarray) -> dict[str, float]:
    """Median step time (ms) of every QP plugin, replaying the recorded states open loop."""
    medians = {}
    for solver in SOLVERS:
        controller = ThrusterMpc.from_config(
            config, replace(settings, solver=solver, deadline_s=1.0)
        )
        times = []
        for k, (d, y, vx, vy) in enumerate(states[::5]):
            state = MpcState(d, y, vx, vy, 0.0, (0.0,) * controller.model.n_thrusters)
            start = time.perf_counter()
            controller.step(state, reference(5 * k * settings.tick_s))
            times.append(time.perf_counter() - start)
        medians[solver] = round(float(np.median(times)) * 1e3, 3)
        print(f"  {solver}: median {medians[solver]:.3f} ms")
    return medians


def plot(result: dict, runs: dict, path: Path, tick: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=False)
    t = np.arange(len(runs["mpc"]["states"])) * tick
    for name, run in runs.items():
        axes[0].plot(t, run["states"][:, 0], label=f"{name}: distance")
        axes[0].plot(t, run["states"][:, 1], "--", label=f"{name}: along wall")
    axes[0].set_ylabel("m")
    axes[0].legend(fontsize=7)
    axes[1].plot(t, runs["mpc"]["forces"])
    axes[1].set_ylabel("thruster forces (N)")
    for name, run in runs.items():
        axes[2].hist(run["times"] * 1e3, bins=60, alpha=0.6, label=name, log=True)
    axes[2].set_xlabel("step time (ms)")
    axes[2].legend(fontsize=7)
    fig.suptitle(
        f"median {result['median_ms']} ms vs {result['baseline_median_ms']} ms "
        f"(x{result['speedup']}), trajectories within {result['max_trajectory_diff_mm']} mm"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="nwps bench mpc", description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, help="write the figures here")
    parser.add_argument("--plot", type=Path, help="PNG plot (default: next to --json)")
    parser.add_argument("--solvers", action="store_true", help="also time every QP plugin")
    parser.add_argument("--config", type=Path, help="configuration file (default: the X930)")
    args = parser.parse_args(argv)

    from bench.mpc_baseline import DoMpcQp

    config = load_config(args.config)
    settings = config.mpc
    print(f"MPC benchmark: {settings.horizon_s:.2f} s horizon at {settings.rate_hz:g} Hz")
    lenient = replace(settings, deadline_s=10.0)
    ours = ThrusterMpc.from_config(config, lenient)
    baseline = ThrusterMpc(ours.model, lenient, qp=DoMpcQp(ours.model, lenient))
    runs = {"mpc": closed_loop(ours, "mpc"), "do-mpc": closed_loop(baseline, "do-mpc (IPOPT)")}
    mine, theirs = runs["mpc"]["times"] * 1e3, runs["do-mpc"]["times"] * 1e3
    diff = np.abs(runs["mpc"]["states"][:, :2] - runs["do-mpc"]["states"][:, :2]).max()
    result = {
        "median_ms": round(float(np.median(mine)), 3),
        "p99_ms": round(float(np.percentile(mine, 99)), 3),
        "baseline_median_ms": round(float(np.median(theirs)), 3),
        "baseline_p99_ms": round(float(np.percentile(theirs, 99)), 3),
        "speedup": round(float(np.median(theirs) / np.median(mine)), 1),
        "horizon_s": settings.horizon_s,
        "rate_hz": settings.rate_hz,
        "max_trajectory_diff_mm": round(float(diff) * 1e3, 3),
        "solver": settings.solver,
        "ticks": len(mine),
        "fallbacks": runs["mpc"]["fallbacks"],
        "deadline_s": settings.deadline_s,
        "deadline_misses": int(np.sum(mine > settings.deadline_s * 1e3)),
        "baseline_fallbacks": runs["do-mpc"]["fallbacks"],
        "final_distance_m": round(float(runs["mpc"]["states"][-1, 0]), 4),
    }
    if args.solvers:
        result["solver_median_ms"] = solver_medians(config, settings, runs["mpc"]["states"])
    for key, value in result.items():
        print(f"  {key}: {value}")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2) + "\n")
        print(f"wrote {args.json}")
    plot_path = args.plot or (args.json.with_suffix(".png") if args.json else None)
    if plot_path:
        plot(result, runs, plot_path, settings.tick_s)
        print(f"wrote {plot_path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
