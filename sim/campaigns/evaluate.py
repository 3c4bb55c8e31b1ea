"""`nwps evaluate paper --out DIR [--quick] [--seeds N] [--jobs N] [--no-sitl]`: section 5.

Every test of the paper's section 5, in simulated time, with the truth beside each number:
- static (5.2.1): 1 to 3 m from the wall in 0.5 m steps, 5000 LIDAR samples each;
- dynamic (5.2.2): the conveyor approach from 3 m to 1 m at five speeds from 0.2 to 0.5 m/s,
  square to the wall and yawed 20 deg, each twice (20 runs);
- horizontal movement (5.3-5.4): the outdoor traverse with the thrusters, then by tilting,
  flown by the companion's core against the mock PX4 in simulated time (sim.simtime); pitch
  and the tool's vertical displacement (0.85 m * sin(pitch), the paper's arm);
- final test (5.5-5.6): the real companion in real-time SITL (sim.sitl_command.run_sitl),
  and the same core flight in simulated time, which stands in for it with --quick or
  --no-sitl;
- beyond the paper: every fusion (kalman, fuzzy, lidar, uwb) with both wall fits, Monte Carlo
  over seeds with 95 % confidence intervals (Student t over the per-seed values), and the
  sensitivity to the LIDAR noise, the UWB multipath bias and the wall effect.

The sensor tests are sim/estimator_data.py recordings replayed through sensors.Estimator.
Jobs run in a process pool (--jobs); the SITL run goes first, alone, as it runs in real
time. DIR gets results.json, report.md (sim/campaigns/report.py) and the figures.
"""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from functools import partial
from pathlib import Path

import numpy as np

from companion.config import CompanionConfig
from sensors.estimator import Estimator, EstimatorSettings
from sim import estimator_data
from sim.estimator_data import Recording, SensorModels
from sim.physics.aero import X930_AERO, AeroParams
from sim.physics.sensor_models import TfminiModel, UwbModel
from sim.physics.world import World
from sim.scenario import Scenario, load_scenario
from sim.simtime import SimTimeRun, run_simtime
from sim.summary import read_csv

# The paper's numbers (section 5), for the tables beside ours.
PAPER = {
    "static_uwb_mean_error_m": 0.122,
    "traverse_speed_mps": [2.87, 2.8],
    "thrusters_pitch_deg": 1.0,
    "tilt_pitch_start_deg": 8.0,
    "tilt_pitch_steady_deg": 6.0,
    "tool_arm_m": 0.85,
    "tool_displacement_start_m": 0.118,
    "tool_displacement_steady_m": 0.089,
    "final_hold_distance_m": 1.0,
    "final_tool_gap_m": 0.2,
}
TOOL_ARM_M = PAPER["tool_arm_m"]

# Estimators: fusion/fit. The UWB alone does not use the wall fit, so it has one entry.
VARIANTS: dict[str, EstimatorSettings] = {
    "kalman/levelled": EstimatorSettings(),
    "kalman/free": EstimatorSettings(fit="free"),
    "fuzzy/levelled": EstimatorSettings(fusion="fuzzy"),
    "fuzzy/free": EstimatorSettings(fusion="fuzzy", fit="free"),
    "lidar/levelled": EstimatorSettings(fusion="lidar"),
    "lidar/free": EstimatorSettings(fusion="lidar", fit="free"),
    "uwb": EstimatorSettings(fusion="uwb"),
}
NWPS = "kalman/levelled"  # this project's NWPS: the default configuration
PAPER_NWPS = "fuzzy/free"  # the paper's method: fuzzy fusion of the free 3-D fit
UWB = "uwb"
SENSITIVITY_VARIANTS = ("kalman/levelled", "fuzzy/levelled", "lidar/levelled", "uwb")
WARMUP_S = 0.2  # the filter's start, as Recording.wall_errors
AIRBORNE_M = 0.2  # final test: errors count once the vehicle is this far above its start
HOLD_SETTLE_S = 3.0  # a hold starts once the distance setpoint has been still this long
REPLAY_ROWS_PER_S = 8000.0  # progress weights: estimator replay rate on this machine
SIM_SECONDS_PER_S = 2.7  # and the simulated-time flight's


def replay_cost_s(duration_s: float, estimators: int) -> float:
    """Expected CPU time of replaying a recording of duration_s through the estimators."""
    hz = estimator_data.LIDAR_HZ + estimator_data.UWB_HZ + estimator_data.ATTITUDE_HZ
    return duration_s * hz * estimators / REPLAY_ROWS_PER_S


@dataclass(frozen=True)
class Plan:
    """What a campaign runs. The default is the paper's; QUICK is the reduced one of the tests."""

    static_samples: int = 5000
    distances_m: tuple[float, ...] = (1.0, 1.5, 2.0, 2.5, 3.0)
    speeds_mps: tuple[float, ...] = (0.2, 0.275, 0.35, 0.425, 0.5)
    yaws_deg: tuple[float, ...] = (0.0, 20.0)
    repeats: int = 2
    seeds: int = 5
    sensitivity_samples: int = 1000
    sensitivity_distances_m: tuple[float, ...] = (1.0, 2.0, 3.0)
    sitl: bool = True
    traverse_seeds: int | None = None  # wind seeds of the traverses (None: seeds)
    wall_effects: tuple[float, ...] = (1.0, 0.0, 2.0)  # the final test's, the first primary

    @property
    def flight_seeds(self) -> int:
        return self.seeds if self.traverse_seeds is None else self.traverse_seeds


QUICK = Plan(  # the simulated-time flights are the costly part: one wind seed, wall effect x1
    static_samples=400,
    speeds_mps=(0.2, 0.5),
    repeats=1,
    seeds=2,
    sensitivity_samples=200,
    sensitivity_distances_m=(1.0, 3.0),
    sitl=False,
    traverse_seeds=1,
    wall_effects=(1.0,),
)


# --- statistics ---------------------------------------------------------------------------

# Student t 97.5 % quantiles for 1..30 degrees of freedom (any statistics table).
_T975 = (12.706, 4.303, 3.182, 2.776, 2.571, 2.447, 2.365, 2.306, 2.262, 2.228)
_T975 += (2.201, 2.179, 2.160, 2.145, 2.131, 2.120, 2.110, 2.101, 2.093, 2.086)
_T975 += (2.080, 2.074, 2.069, 2.064, 2.060, 2.056, 2.052, 2.048, 2.045, 2.042)


def t975(dof: int) -> float:
    """Two-sided 95 % Student t quantile; beyond 30 dof the first-order Cornish-Fisher term."""
    if dof <= len(_T975):
        return _T975[dof - 1]
    z = 1.959964
    return z + (z**3 + z) / (4 * dof)


def ci95(values: Sequence[float]) -> list[float] | None:
    """95 % confidence interval of the mean of independent values (t); None below 2."""
    v = np.asarray(values, float)
    if v.size < 2:
        return None
    half = t975(v.size - 1) * float(np.std(v, ddof=1)) / math.sqrt(v.size)
    return [float(v.mean() - half), float(v.mean() + half)]


def error_stats(errors: np.ndarray) -> dict[str, float]:
    """mean / p95 / max of |error| (m)."""
    a = np.abs(errors)
    return {"mean": float(a.mean()), "p95": float(np.percentile(a, 95)), "max": float(a.max())}


# --- sensor tests ---------------------------------------------------------------------------


@dataclass(frozen=True)
class SensorFactors:
    """Scales of the sensor models' defaults: LIDAR noise, UWB multipath bias at the wall."""

    lidar_sigma: float = 1.0
    uwb_multipath: float = 1.0

    def models(self) -> SensorModels:
        lidar = partial(
            TfminiModel,
            sigma_near_m=TfminiModel.sigma_near_m * self.lidar_sigma,
            relative_sigma_far=TfminiModel.relative_sigma_far * self.lidar_sigma,
        )
        uwb = partial(UwbModel, bias_at_wall_m=UwbModel.bias_at_wall_m * self.uwb_multipath)
        return SensorModels(lidar=lidar, uwb=uwb)


@dataclass(frozen=True)
class SensorTest:
    """One generated recording: a static stand (speed 0) or a conveyor approach."""

    seed: int
    distance_m: float = math.nan  # static
    samples: int = 0  # static
    speed_mps: float = 0.0  # approach
    yaw_deg: float = 0.0  # approach
    factors: SensorFactors = SensorFactors()
    variants: tuple[str, ...] = tuple(VARIANTS)

    def recording(self, config: CompanionConfig) -> Recording:
        models = self.factors.models()
        if self.speed_mps == 0:
            return estimator_data.static(
                config, self.distance_m, self.samples, self.seed, models=models
            )
        return estimator_data.approach(
            config, self.speed_mps, self.yaw_deg, self.seed, models=models
        )

    def cost_s(self) -> float:
        if self.speed_mps == 0:
            duration = self.samples / estimator_data.LIDAR_HZ
        else:
            duration = estimator_data.approach_path(self.speed_mps)[1]
        return replay_cost_s(duration, len(self.variants))


@dataclass
class Series:
    """Wall-distance estimates (m) of several estimators beside the truth, at LIDAR rows."""

    t: np.ndarray
    truth_m: np.ndarray
    estimates_m: dict[str, np.ndarray]

    def errors(self, variant: str) -> np.ndarray:
        """Estimated - true wall distance (m)."""
        return self.estimates_m[variant] - self.truth_m


def replay(config: CompanionConfig, rec: Recording, variants: Sequence[str], rows=None) -> Series:
    """Each estimator over a recording; rows (bool mask) narrows the LIDAR rows kept."""
    keep = rec.has_lidar & (rec.t >= rec.t[0] + WARMUP_S)
    if rows is not None:
        keep &= rows
    estimates = {}
    for name in variants:
        out = rec.replay(Estimator(config, VARIANTS[name]))
        estimates[name] = out[keep, 1].astype(np.float32)
    return Series(rec.t[keep], rec.truth_distance_m[keep], estimates)


def run_sensor_test(config: CompanionConfig, test: SensorTest) -> Series:
    return replay(config, test.recording(config), test.variants)


def pooled(runs_by_seed: Sequence[Sequence[Series]], variant: str) -> dict:
    """Error stats over every run and seed, with the 95 % CI of the mean across seeds."""
    per_seed = [np.concatenate([s.errors(variant) for s in runs]) for runs in runs_by_seed]
    result = error_stats(np.concatenate(per_seed))
    result["mean_ci95"] = ci95([np.mean(np.abs(e)) for e in per_seed])
    return result


# --- flights ------------------------------------------------------------------------------

# Outdoors (the traverses) the LIDARs have no wall: the estimate is the UWB's alone, and the
# paper's full-thrust traverse is full stick with the speed limits above the drag-limited
# speed (about 3 m/s): the stick's (manual-horizontal) and the MPC's; Position mode's full
# stick (the mock PX4's MPC_VEL_MANUAL) is the scenario's 3 m/s.
OUTDOOR_SPEED_MPS = 4.0  # outdoor_settings: the modes' and the MPC's max_speed_mps
OUTDOOR_AUTOPILOT = {"MPC_VEL_MANUAL": 3.0}


def wall_effect(factor: float, base: AeroParams = X930_AERO) -> AeroParams:
    """The wall-effect coefficients of sim.physics.aero scaled by factor (ground effect
    unchanged)."""
    return replace(
        base,
        wall_attraction=base.wall_attraction * factor,
        wall_repulsion=base.wall_repulsion * factor,
        wall_tilt_gain=base.wall_tilt_gain * factor,
        wall_moment=base.wall_moment * factor,
    )


@dataclass(frozen=True)
class Flight:
    """One flight of a scenario by the companion's core in simulated time (sim.simtime)."""

    scenario: str
    seed_offset: int = 0
    wall_effect: float = 1.0

    def cost_s(self, config: CompanionConfig) -> float:
        return load_scenario(self.scenario, config).duration_s / SIM_SECONDS_PER_S


def flight_config(
    config: CompanionConfig, scenario: Scenario
) -> tuple[CompanionConfig, dict | None]:
    """The configuration a scenario is flown with, and the mock autopilot's parameters:
    outdoor_settings and OUTDOOR_AUTOPILOT where the world has no wall."""
    if scenario.world.find("wall") is not None:
        return config, None
    return outdoor_settings(config), dict(OUTDOOR_AUTOPILOT)


def outdoor_settings(config: CompanionConfig) -> CompanionConfig:
    """The settings outdoors: the UWB alone ([estimator].fusion = "uwb") and the speed limits
    ([modes].max_speed_mps, [mpc].max_speed_mps) raised to OUTDOOR_SPEED_MPS."""
    modes = replace(config.modes.modes, max_speed_mps=OUTDOOR_SPEED_MPS)
    return replace(
        config,
        estimator=replace(config.estimator, fusion="uwb"),
        modes=replace(config.modes, modes=modes),
        mpc=replace(config.mpc, max_speed_mps=OUTDOOR_SPEED_MPS),
    )


def fly(config: CompanionConfig, flight: Flight) -> dict[str, np.ndarray]:
    scenario = load_scenario(flight.scenario, config)
    scenario = replace(scenario, seed=scenario.seed + flight.seed_offset)
    config, autopilot = flight_config(config, scenario)
    run = run_simtime(
        scenario, config, aero=wall_effect(flight.wall_effect), autopilot_params=autopilot
    )
    return flight_columns(run, scenario.world)


def flight_columns(run: SimTimeRun, world: World) -> dict[str, np.ndarray]:
    """A simulated-time flight as columns (one row per companion tick): the truth (position,
    velocity, pitch and tilt in deg, the tool tip's down, the distances of the body origin
    and the tool tip to the wall: NaN with no wall), the companion's mode and distance
    reference (NaN outside a hold), the pilot's pitch stick."""
    rows = run.rows
    wall = world.find("wall")
    position = np.array([r["position_ned"] for r in rows], float)
    tool = np.array([r["tool_tip_ned"] for r in rows], float)
    rpy = np.array([r["attitude_rpy"] for r in rows], float)
    velocity = np.array([r["velocity_ned"] for r in rows], float)

    def to_wall(points: np.ndarray) -> np.ndarray:
        if wall is None:
            return np.full(len(points), np.nan)
        return np.array([wall.signed_distance(p) for p in points])

    reference = [r["ref_distance_m"] for r in rows]
    return {
        "t": np.array([r["t"] for r in rows], float),
        "north": position[:, 0],
        "east": position[:, 1],
        "down": position[:, 2],
        "v_north": velocity[:, 0],
        "v_east": velocity[:, 1],
        "pitch_deg": np.degrees(rpy[:, 1]),
        "tilt_deg": np.degrees(np.arccos(np.clip(np.cos(rpy[:, 0]) * np.cos(rpy[:, 1]), -1, 1))),
        "tool_down": tool[:, 2],
        "wall_distance_m": to_wall(position),
        "tool_gap_m": to_wall(tool),
        "contact": np.array([r["contact"] for r in rows], bool),
        "mode": np.array([r["mode"] for r in rows]),
        "stick_pitch": np.array([r["pilot"].pitch for r in rows], float),
        "sp_wall_distance_m": np.array([np.nan if d is None else d for d in reference], float),
    }


def legs(t: np.ndarray, stick: np.ndarray) -> list[tuple[float, float]]:
    """Spans (start, end) in s of a constant, non-zero pitch stick: the traverse's legs."""
    change = np.flatnonzero(np.diff(stick) != 0) + 1
    bounds = [0, *change.tolist(), len(t)]
    return [
        (float(t[a]), float(t[b - 1]))
        for a, b in zip(bounds[:-1], bounds[1:], strict=True)
        if stick[a] != 0 and b - a > 1
    ]


def traverse_metrics(c: dict[str, np.ndarray]) -> dict:
    """The largest tilt from the first leg's start to the last leg's end (the take-off
    aside); per leg: cruise speed and mean |pitch| over its second half (steady), peak |pitch|
    over its first half (the start), the tool displacement 0.85 m * sin(pitch) of both, and
    the tool tip's own vertical excursion in the world (height-hold errors included)."""
    t, pitch = c["t"], np.abs(c["pitch_deg"])
    speed = np.hypot(c["v_north"], c["v_east"])
    spans = legs(t, c["stick_pitch"])
    traverse = (t >= spans[0][0]) & (t <= spans[-1][1])
    out: dict = {"max_tilt_deg": float(np.max(c["tilt_deg"][traverse])), "legs": []}
    for t0, t1 in spans:
        half = (t0 + t1) / 2
        start, steady, leg = (t >= t0) & (t < half), (t >= half) & (t <= t1), (t >= t0) & (t <= t1)
        peak, level = float(pitch[start].max()), float(pitch[steady].mean())
        tool = c["tool_down"]
        out["legs"].append(
            {
                "start_s": t0,
                "end_s": t1,
                "speed_mps": float(speed[steady].mean()),
                "pitch_peak_deg": peak,
                "pitch_steady_deg": level,
                "tool_displacement_peak_m": TOOL_ARM_M * math.sin(math.radians(peak)),
                "tool_displacement_steady_m": TOOL_ARM_M * math.sin(math.radians(level)),
                "tool_vertical_excursion_m": float(np.max(np.abs(tool[leg] - tool[leg][0]))),
            }
        )
    return out


def hold_rows(t: np.ndarray, setpoint: np.ndarray, settle_s: float = HOLD_SETTLE_S) -> np.ndarray:
    """Rows of a hold: the distance setpoint (NaN = none) still within 1 mm for settle_s."""
    moved = np.ones(len(t), bool)
    moved[1:] = ~(np.abs(np.diff(setpoint)) < 1e-3)
    moved |= ~np.isfinite(setpoint)
    last_move = np.maximum.accumulate(np.where(moved, t, -np.inf))
    return np.isfinite(setpoint) & (t - last_move >= settle_s)


def hold_metrics(c: dict[str, np.ndarray]) -> dict:
    """The final test's hold: truth distance - setpoint (m), tilt, the tool's closest gap."""
    hold = hold_rows(c["t"], c["sp_wall_distance_m"])
    error = (c["wall_distance_m"] - c["sp_wall_distance_m"])[hold]
    horizontal = np.isin(c["mode"], ("manual_horizontal", "auto_horizontal"))
    return {
        "hold_s": float(np.count_nonzero(hold) * np.median(np.diff(c["t"]))),
        "hold_distance_m": float(np.median(c["sp_wall_distance_m"][hold])),
        "hold_error_mean_m": float(error.mean()),
        "hold_error_rms_m": float(np.sqrt(np.mean(error**2))),
        "hold_error_max_m": float(np.max(np.abs(error))),
        "max_tilt_hold_deg": float(np.max(c["tilt_deg"][hold])),
        "max_tilt_horizontal_deg": float(np.max(c["tilt_deg"][horizontal])),
        "min_tool_gap_m": float(np.nanmin(c["tool_gap_m"])),
    }


def replay_flight(config: CompanionConfig, c: dict[str, np.ndarray], seed: int) -> Series:
    """The sensors along a flown path (facing the wall, as the final test does), replayed
    through every estimator; rows once airborne."""
    t = c["t"]
    path = np.column_stack([c["north"], c["east"], c["down"]])

    def position(s: float) -> np.ndarray:
        return np.array([np.interp(s, t, path[:, i]) for i in range(3)])

    rec = estimator_data.record("final test (flown path)", config, position, t[-1], seed=seed)
    airborne = rec.truth_position_ned[:, 2] < path[0, 2] - AIRBORNE_M
    return replay(config, rec, tuple(VARIANTS), rows=airborne)


# --- running jobs --------------------------------------------------------------------------


@dataclass(frozen=True)
class Job:
    label: str
    cost_s: float
    fn: Callable
    args: tuple


class Progress:
    """A one-line bar on stderr, weighted by the jobs' expected cost."""

    def __init__(self, total: float, width: int = 30):
        self.total, self.done, self.width = max(total, 1e-9), 0.0, width
        self.started = time.monotonic()

    def advance(self, cost: float, label: str) -> None:
        self.done += cost
        filled = int(self.width * min(self.done / self.total, 1.0))
        bar = "#" * filled + "." * (self.width - filled)
        elapsed = time.monotonic() - self.started
        share = 100 * self.done / self.total
        print(
            f"\revaluate [{bar}] {share:3.0f}% {elapsed:5.0f} s  {label:28.28s}",
            end="",
            file=sys.stderr,
            flush=True,
        )

    def close(self) -> None:
        print(file=sys.stderr)


def run_jobs(jobs: Sequence[Job], workers: int, progress: Progress) -> list:
    """Results in the jobs' order; a process pool when workers > 1."""
    if workers <= 1:
        results = []
        for job in jobs:
            results.append(job.fn(*job.args))
            progress.advance(job.cost_s, job.label)
        return results
    results: list = [None] * len(jobs)
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(job.fn, *job.args): k for k, job in enumerate(jobs)}
        for future in as_completed(futures):
            k = futures[future]
            results[k] = future.result()
            progress.advance(jobs[k].cost_s, jobs[k].label)
    return results


# --- the campaign --------------------------------------------------------------------------


@dataclass
class Campaign:
    """Everything a report needs: the JSON-ready numbers and the series behind the figures."""

    plan: Plan
    results: dict
    static: dict[float, list[Series]]  # distance -> one series per seed
    dynamic: dict[tuple[float, float], list[list[Series]]]  # (yaw, speed) -> seeds x repeats
    traverses: dict[str, dict[str, np.ndarray]]  # "thrusters" / "tilt" -> seed 0's columns
    final_flight: dict[str, np.ndarray]  # the simulated-time final test (wall effect x1)
    final_series: Series  # the estimators along it (seed 0)
    sitl_dir: Path | None = None


Tagged = tuple[int, SensorTest]  # (Monte Carlo seed index, test)


def static_tests(plan: Plan) -> list[Tagged]:
    return [
        (s, SensorTest(seed=10_000 * s + k, distance_m=d, samples=plan.static_samples))
        for s in range(plan.seeds)
        for k, d in enumerate(plan.distances_m)
    ]


def dynamic_tests(plan: Plan) -> list[Tagged]:
    """Every speed both ways, `repeats` times, each run on its own seed."""
    runs = [(y, v) for y in plan.yaws_deg for v in plan.speeds_mps for _ in range(plan.repeats)]
    return [
        (s, SensorTest(seed=10_000 * s + 100 + k, speed_mps=v, yaw_deg=y))
        for s in range(plan.seeds)
        for k, (y, v) in enumerate(runs)
    ]


def sensitivity_tests(plan: Plan) -> list[tuple[str, float, int, SensorTest]]:
    """(parameter, factor, seed index, test): a suite (static at a few distances, the fastest
    approach both ways) under each factor, on common seeds so that only the factor differs."""
    conditions = [("lidar_sigma", f, SensorFactors(lidar_sigma=f)) for f in (0.5, 1.0, 2.0)]
    conditions += [("uwb_multipath", f, SensorFactors(uwb_multipath=f)) for f in (0.0, 2.0)]
    suite = [
        dict(distance_m=d, samples=plan.sensitivity_samples) for d in plan.sensitivity_distances_m
    ]
    suite += [dict(speed_mps=max(plan.speeds_mps), yaw_deg=y) for y in plan.yaws_deg]
    return [
        (
            name,
            f,
            s,
            SensorTest(10_000 * s + 500 + k, factors=factors, variants=SENSITIVITY_VARIANTS, **kw),
        )
        for name, f, factors in conditions
        for s in range(plan.seeds)
        for k, kw in enumerate(suite)
    ]


def flights(plan: Plan) -> list[Flight]:
    """The traverses on every wind seed, then the final test with each wall-effect scale."""
    traverses = [
        Flight(n, s)
        for n in ("traverse_thrusters", "traverse_tilt")
        for s in range(plan.flight_seeds)
    ]
    return traverses + [Flight("final_test", 0, f) for f in plan.wall_effects]


def _label(test: SensorTest) -> str:
    if test.speed_mps == 0:
        return f"static {test.distance_m:g} m"
    return f"approach {test.speed_mps:g} m/s {test.yaw_deg:g} deg"


def run_campaign(config: CompanionConfig, plan: Plan, out: Path, workers: int = 2) -> Campaign:
    """Run every test of the plan; the SITL final test (if planned) first and alone."""
    out.mkdir(parents=True, exist_ok=True)
    sitl = None
    if plan.sitl:
        from sim.sitl_command import run_sitl

        sitl = sitl_results(run_sitl("final_test", out / "final"), out / "final")
    static, dynamic, sensitivity, flown = (
        static_tests(plan),
        dynamic_tests(plan),
        sensitivity_tests(plan),
        flights(plan),
    )
    tests = [t for _, t in static] + [t for _, t in dynamic] + [x[3] for x in sensitivity]
    jobs = [
        Job(f"{f.scenario} x{f.wall_effect:g}", f.cost_s(config), fly, (config, f)) for f in flown
    ]
    jobs += [Job(_label(t), t.cost_s(), run_sensor_test, (config, t)) for t in tests]
    final_duration = load_scenario("final_test", config).duration_s
    replay_cost = replay_cost_s(final_duration, len(VARIANTS))
    progress = Progress(sum(j.cost_s for j in jobs) + plan.seeds * replay_cost)
    done = iter(run_jobs(jobs, workers, progress))
    columns = [next(done) for _ in flown]
    static_series = [next(done) for _ in static]
    dynamic_series = [next(done) for _ in dynamic]
    sensitivity_series = [next(done) for _ in sensitivity]
    n, finals = plan.flight_seeds, len(plan.wall_effects)
    final_flight = columns[2 * n]
    replays = [
        Job(
            "final test replay",
            replay_cost,
            replay_flight,
            (config, final_flight, 10_000 * s + 900),
        )
        for s in range(plan.seeds)
    ]
    final_series = run_jobs(replays, workers, progress)
    progress.close()

    by_distance = {d: [] for d in plan.distances_m}
    for (_, test), series in zip(static, static_series, strict=True):
        by_distance[test.distance_m].append(series)
    by_run: dict[tuple[float, float], list[list[Series]]] = {}
    for (s, test), series in zip(dynamic, dynamic_series, strict=True):
        seeds = by_run.setdefault((test.yaw_deg, test.speed_mps), [[] for _ in range(plan.seeds)])
        seeds[s].append(series)
    traverses = {"thrusters": columns[0], "tilt": columns[n]}
    results = {
        "paper": PAPER,
        "static": static_results(by_distance, plan),
        "dynamic": dynamic_results(by_run, plan),
        "traverse": {
            "thrusters": traverse_results(columns[:n]),
            "tilt": traverse_results(columns[n : 2 * n]),
        },
        "final": final_results(sitl, final_flight, final_series),
        "sensitivity": {
            **sensor_sensitivity(sensitivity, sensitivity_series, plan),
            "wall_effect": {
                f"x{f.wall_effect:g}": hold_metrics(c)
                for f, c in zip(flown[-finals:], columns[-finals:], strict=True)
            },
        },
    }
    return Campaign(
        plan,
        results,
        by_distance,
        by_run,
        traverses,
        final_flight,
        final_series[0],
        out / "final" if sitl is not None else None,
    )


# --- results -------------------------------------------------------------------------------


def _per_estimator(runs_by_seed: Sequence[Sequence[Series]], variants=tuple(VARIANTS)) -> dict:
    return {v: pooled(runs_by_seed, v) for v in variants}


def static_results(by_distance: dict[float, list[Series]], plan: Plan) -> dict:
    """Per distance and over all five: error stats per estimator, and the estimates' spread."""
    distances = {}
    for d, per_seed in by_distance.items():
        row = _per_estimator([[s] for s in per_seed])
        for v in VARIANTS:
            estimates = np.concatenate([s.estimates_m[v] for s in per_seed])
            row[v]["estimate_mean_m"] = float(estimates.mean())
            row[v]["estimate_std_m"] = float(estimates.std())
        distances[f"{d:g}"] = row
    overall = [[by_distance[d][s] for d in plan.distances_m] for s in range(plan.seeds)]
    return {"by_distance_m": distances, "overall": _per_estimator(overall)}


def dynamic_results(by_run: dict[tuple[float, float], list[list[Series]]], plan: Plan) -> dict:
    runs = {f"{yaw:g} deg {v:g} m/s": _per_estimator(seeds) for (yaw, v), seeds in by_run.items()}
    speeds = {
        f"{v:g}": _per_estimator(
            [sum((by_run[(yaw, v)][s] for yaw in plan.yaws_deg), []) for s in range(plan.seeds)]
        )
        for v in plan.speeds_mps
    }
    overall = [sum((seeds[s] for seeds in by_run.values()), []) for s in range(plan.seeds)]
    return {"by_run": runs, "by_speed_mps": speeds, "overall": _per_estimator(overall)}


def traverse_results(columns_by_seed: Sequence[dict[str, np.ndarray]]) -> dict:
    """Seed 0's figures, and each figure's mean and 95 % CI over the wind seeds."""
    per_seed = [traverse_metrics(c) for c in columns_by_seed]

    def over_seeds(values: list[float]) -> dict:
        return {"mean": float(np.mean(values)), "ci95": ci95(values)}

    legs_mc = [
        {k: over_seeds([m["legs"][i][k] for m in per_seed]) for k in per_seed[0]["legs"][i]}
        for i in range(len(per_seed[0]["legs"]))
    ]
    return {
        "seed0": per_seed[0],
        "monte_carlo": {
            "max_tilt_deg": over_seeds([m["max_tilt_deg"] for m in per_seed]),
            "legs": legs_mc,
            "seeds": len(per_seed),
        },
    }


SITL_KEYS = (
    "wall_distance_error_nwps_m",
    "wall_distance_error_uwb_m",
    "hold_distance_error_m",
    "max_tilt_deg",
    "min_tool_clearance_m",
    "max_contact_speed_mps",
    "companion_exit_code",
)


def sitl_results(summary: dict, run_dir: Path) -> dict:
    """The SITL summary's figures, and the distance the companion held (its reference)."""
    ticks = read_csv(run_dir / "companion" / "ticks.csv")
    hold = hold_rows(ticks["t"], ticks["ref_distance_m"])
    held = float(np.median(ticks["ref_distance_m"][hold])) if hold.any() else math.nan
    return {k: summary.get(k) for k in SITL_KEYS} | {
        "failsafes": len(summary.get("failsafes", [])),
        "hold_distance_m": held,
    }


def final_results(sitl: dict | None, flight: dict[str, np.ndarray], series: list[Series]) -> dict:
    return {
        "source": "sitl" if sitl is not None else "simtime",
        "sitl": sitl,
        "simtime": {
            "flight": hold_metrics(flight),
            "estimators": _per_estimator([[s] for s in series]),
        },
    }


def sensor_sensitivity(tests, series: list[Series], plan: Plan) -> dict:
    """Per parameter and factor, per estimator: static and approach error stats (CI over seeds)."""
    grouped: dict[tuple[str, float, bool], list[list[Series]]] = {}
    for (name, factor, s, test), one in zip(tests, series, strict=True):
        key = (name, factor, test.speed_mps == 0)
        grouped.setdefault(key, [[] for _ in range(plan.seeds)])[s].append(one)
    out: dict[str, dict] = {}
    for (name, factor, is_static), runs in grouped.items():
        cell = out.setdefault(name, {}).setdefault(f"x{factor:g}", {})
        cell["static" if is_static else "approach"] = _per_estimator(runs, SENSITIVITY_VARIANTS)
    out["uwb_multipath"]["x1"] = out["lidar_sigma"]["x1"]  # the same runs: both at x1
    return out


def _finite(value):
    """JSON-ready: NaN and inf become null, numpy scalars plain numbers."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float | np.floating):
        return float(value) if math.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def write_results(campaign: Campaign, path: Path, meta: dict) -> None:
    path.write_text(json.dumps(_finite({"meta": meta, **campaign.results}), indent=1) + "\n")
