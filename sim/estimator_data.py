"""The paper's NWPS tests (section 5.1) as generated sensor logs, with the truth beside them.

A ``Recording`` holds the rows of a replay CSV (``companion/replay.py``): one row per event,
LIDAR cycles at 100 Hz (all sensors of a cycle in one row), UWB fixes at 25 Hz and attitude
at 50 Hz, each at its own instant. Sensors follow sim/physics/sensor_models.py, the geometry the
configuration's LIDAR mounts and sim.physics.world.paper_lab() (the wall north = 0). The vehicle
wobbles about 1 deg in roll and pitch, and the autopilot's heading is off by a constant
``heading_error_rad`` (an indoor magnetometer) that the estimator has to learn.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from sensors.config import Config
from sensors.estimator import Estimator
from sensors.estimator_batch import run_rows
from sensors.geometry import rotation_from_rpy
from sensors.tfmini import MODELS, classify
from sim.physics.sensor_models import TfminiModel, UwbModel
from sim.physics.world import Box, Feature, World, paper_lab

CSV_COLUMNS = [
    "t",
    "lidar1_m",
    "lidar2_m",
    "lidar3_m",
    "lidar4_m",
    "uwb_n_m",
    "uwb_e_m",
    "uwb_d_m",
    "roll_rad",
    "pitch_rad",
    "yaw_rad",
]
LIDAR_HZ, UWB_HZ, ATTITUDE_HZ = 100.0, 25.0, 50.0
HEIGHT_M = 1.5  # flight height above the floor: body origin at down = -1.5 m


@dataclass(frozen=True)
class Recording:
    """Replay rows plus truth. Row arrays (n, ...) use NaN for "no sample in this row"; a
    LIDAR row with an invalid sample has NaN in ``lidar_m`` and True in ``has_lidar``."""

    name: str
    t: np.ndarray  # (n,) s
    has_lidar: np.ndarray  # (n,) bool
    lidar_m: np.ndarray  # (n, m) ranges, NaN = invalid sample
    uwb_ned: np.ndarray  # (n, 3) tag position, NaN = no fix in this row
    attitude: np.ndarray  # (n, 3) roll, pitch, yaw (autopilot's), NaN = no sample
    truth_distance_m: np.ndarray  # (n,) body origin to wall
    truth_position_ned: np.ndarray  # (n, 3) body origin
    beams_on_wall: np.ndarray  # (n, m) whether each beam of a LIDAR row meets the wall itself

    def cells(self) -> Iterator[list[str]]:
        """The CSV rows (without the header): empty cells where a row has no sample."""

        def text(values: np.ndarray, present: bool) -> list[str]:
            return [repr(float(v)) for v in values] if present else [""] * len(values)

        for k in range(len(self.t)):
            yield (
                [repr(float(self.t[k]))]
                + text(self.lidar_m[k], bool(self.has_lidar[k]))
                + text(self.uwb_ned[k], not np.isnan(self.uwb_ned[k, 0]))
                + text(self.attitude[k], not np.isnan(self.attitude[k, 0]))
            )

    def replay(self, estimator: Estimator) -> np.ndarray:
        """Run the rows through an estimator: one row of OUTPUT_COLUMNS per input row."""
        present = np.repeat(self.has_lidar[:, None], self.lidar_m.shape[1], axis=1)
        return run_rows(estimator, self.t, self.lidar_m, present, self.uwb_ned, self.attitude)

    def wall_errors(self, out: np.ndarray, warmup_s: float = 0.2) -> np.ndarray:
        """|estimated - true| wall distance (m) at the LIDAR rows, after the filter's start."""
        rows = self.has_lidar & (self.t >= self.t[0] + warmup_s)
        return np.abs(out[rows, 1] - self.truth_distance_m[rows])

    def write_csv(self, path) -> None:
        with open(path, "w") as f:
            f.write(",".join(CSV_COLUMNS) + "\n")
            for row in self.cells():
                f.write(",".join(row) + "\n")


@dataclass(frozen=True)
class SensorModels:
    """How record() builds its sensors from the run's generator; a sensitivity study passes
    e.g. functools.partial(TfminiModel, sigma_near_m=0.04)."""

    lidar: Callable[[np.random.Generator], TfminiModel] = TfminiModel
    uwb: Callable[[np.random.Generator], UwbModel] = UwbModel


Trajectory = Callable[[float], tuple[np.ndarray, np.ndarray]]  # t -> (position NED, rpy)


def _wobble(rng: np.random.Generator, yaw: float) -> Callable[[float], np.ndarray]:
    """Roll and pitch of a hovering multirotor: ~1 deg sines at 0.3-1 Hz, random phases."""
    freq = rng.uniform(0.3, 1.0, 4)
    phase = rng.uniform(0, 2 * math.pi, 4)
    amp = np.radians([0.8, 0.4, 0.8, 0.4])

    def rpy(t: float) -> np.ndarray:
        s = amp * np.sin(2 * math.pi * freq * t + phase)
        return np.array([s[0] + s[1], s[2] + s[3], yaw + 0.2 * s[0]])

    return rpy


def record(
    name: str,
    config: Config,
    position: Callable[[float], np.ndarray],
    duration_s: float,
    *,
    yaw_rad: float = 0.0,
    seed: int = 0,
    world: World | None = None,
    dead_lidars: tuple[int, ...] = (),
    heading_error_rad: float = 0.05,
    models: SensorModels = SensorModels(),
) -> Recording:
    """Simulate the sensors along a body-origin path position(t) (world NED, m)."""
    rng = np.random.default_rng(seed)
    world = world or paper_lab()
    wall = world.wall()
    rules = MODELS["tfmini"]
    lidars = [models.lidar(rng) for _ in config.lidars]
    uwb = models.uwb(rng)
    rpy_of = _wobble(rng, yaw_rad)
    mounts = [(np.array(m.position_m), np.array(m.direction)) for m in config.lidars]
    tag_offset = np.array(config.uwb.tag_offset_m)

    events = [(k / LIDAR_HZ, 0) for k in range(int(duration_s * LIDAR_HZ))]
    events += [(0.005 + k / UWB_HZ, 1) for k in range(int(duration_s * UWB_HZ))]
    events += [(0.002 + k / ATTITUDE_HZ, 2) for k in range(int(duration_s * ATTITUDE_HZ))]
    events.sort()
    n, m = len(events), len(mounts)
    out = {
        "t": np.array([e[0] for e in events]),
        "has_lidar": np.array([e[1] == 0 for e in events]),
        "lidar_m": np.full((n, m), math.nan),
        "uwb_ned": np.full((n, 3), math.nan),
        "attitude": np.full((n, 3), math.nan),
        "truth_distance_m": np.empty(n),
        "truth_position_ned": np.empty((n, 3)),
        "beams_on_wall": np.zeros((n, m), bool),
    }
    for k, (t, kind) in enumerate(events):
        p, rpy = position(t), rpy_of(t)
        out["truth_position_ned"][k] = p
        out["truth_distance_m"][k] = wall.signed_distance(p)
        rotation = rotation_from_rpy(*rpy)
        if kind == 0:
            for i, (s, a) in enumerate(mounts):
                hit = world.raycast(p + rotation @ s, rotation @ a)
                true_range, cos_inc = (
                    (math.inf, 0.0) if hit is None else (hit.range_m, hit.cos_incidence)
                )
                out["beams_on_wall"][k, i] = hit is not None and hit.plane is wall
                cm, strength = lidars[i].measure(true_range, cos_inc)
                if i not in dead_lidars and not classify(cm, strength, rules):
                    out["lidar_m"][k, i] = cm / 100.0
        elif kind == 1:
            fix = uwb.measure(p + rotation @ tag_offset, wall, t)
            if fix is not None:
                out["uwb_ned"][k] = fix
        else:
            noise = rng.normal(0.0, math.radians(0.1), 3)
            out["attitude"][k] = rpy + noise - np.array([0.0, 0.0, heading_error_rad])
    return Recording(name, **out)


def _at(north: float) -> np.ndarray:
    return np.array([north, 0.0, -HEIGHT_M])


def static(
    config: Config,
    distance_m: float,
    samples: int = 5000,
    seed: int = 0,
    models: SensorModels = SensorModels(),
) -> Recording:
    """The vehicle still, square to the wall at distance_m, for `samples` LIDAR cycles."""
    return record(
        f"static {distance_m:.1f} m",
        config,
        lambda t: _at(-distance_m),
        samples / LIDAR_HZ,
        seed=seed,
        models=models,
    )


def approach_path(
    speed_mps: float,
    start_m: float = 3.0,
    stop_m: float = 1.0,
    accel: float = 1.0,
    hold_s: float = 1.0,
) -> tuple[Callable[[float], np.ndarray], float]:
    """Conveyor approach along the wall normal: hold, accelerate, cruise, brake, hold.

    Returns the path (world NED) and its duration (s).
    """
    ramp_s = speed_mps / accel
    ramp_m = speed_mps * ramp_s / 2
    cruise_s = (start_m - stop_m - 2 * ramp_m) / speed_mps
    moving_s = 2 * ramp_s + cruise_s

    def travelled(t: float) -> float:
        t = min(max(t - hold_s, 0.0), moving_s)
        if t < ramp_s:
            return accel * t * t / 2
        if t < ramp_s + cruise_s:
            return ramp_m + speed_mps * (t - ramp_s)
        left = moving_s - t
        return start_m - stop_m - accel * left * left / 2

    return (lambda t: _at(-start_m + travelled(t))), moving_s + 2 * hold_s


def approach(
    config: Config,
    speed_mps: float,
    yaw_deg: float = 0.0,
    seed: int = 0,
    models: SensorModels = SensorModels(),
) -> Recording:
    """The paper's dynamic test: approach from 3 m to 1 m at speed_mps, yawed yaw_deg."""
    path, duration = approach_path(speed_mps)
    name = f"approach {speed_mps:.1f} m/s {yaw_deg:.0f} deg"
    yaw = math.radians(yaw_deg)
    return record(name, config, path, duration, yaw_rad=yaw, seed=seed, models=models)


def faults(config: Config, speed_mps: float = 0.3, seed: int = 0) -> Recording:
    """A square approach with s4 dead and s2 (body y = -0.2 m, z = 0) looking through an
    opening in the wall: its beam reads the surface 3 m behind the wall."""
    opening = Box((-0.05, -0.45, -HEIGHT_M - 0.1), (0.05, -0.05, -HEIGHT_M + 0.1))
    path, duration = approach_path(speed_mps)
    return record(
        "faults: s4 dead, s2 through an opening",
        config,
        path,
        duration,
        seed=seed,
        world=paper_lab(wall_holes=(opening,)),
        dead_lidars=(3,),
    )


# The wall of along_wall(): 6 m long, a doorway, a pillar and a recess on the way to its end.
EDGES_WALL_EAST_M = (-3.0, 3.0)
EDGES_OPENING = Box((-0.05, -1.6, -2.2), (0.05, -1.0, 0.0))  # a doorway, 0.6 m wide
EDGES_FEATURES = (Feature((-0.25, 0.35), 0.3), Feature((1.0, 1.6), -0.3))  # pillar, recess


def edges_world() -> World:
    """The lab with along_wall()'s wall: ends at east +/-3 m, the doorway, pillar and recess."""
    return paper_lab(
        wall_holes=(EDGES_OPENING,), wall_east_m=EDGES_WALL_EAST_M, features=EDGES_FEATURES
    )


def along_wall(
    config: Config,
    distance_m: float = 1.0,
    speed_mps: float = 0.3,
    yaw_deg: float = 0.0,
    seed: int = 0,
    stop_m: float = 3.6,
) -> Recording:
    """Sliding along edges_world()'s wall at distance_m, east at speed_mps from east -2.5 m:
    past the doorway, the pillar and the recess, then (stop_m > 3) off the wall's end at
    east 3 m."""
    start, stop = -2.5, stop_m
    duration = (stop - start) / speed_mps

    def path(t: float) -> np.ndarray:
        return np.array([-distance_m, start + speed_mps * t, -HEIGHT_M])

    name = f"along the wall at {distance_m:.1f} m, {speed_mps:.1f} m/s, {yaw_deg:.0f} deg"
    world = edges_world()
    yaw = math.radians(yaw_deg)
    return record(name, config, path, duration, yaw_rad=yaw, seed=seed, world=world)
