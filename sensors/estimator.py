"""The NWPS estimator: LIDAR cycles -> wall fit -> fusion with the UWB -> NwpsEstimate.

Pure: every input carries its timestamp and ``estimate(t)`` takes the time it is asked for.
What it adds to the per-snapshot fits of sensors/wallfit.py is history:

- a LIDAR cycle is the set of samples since the last fit; it is fitted as soon as every
  sensor heard from recently has reported (or one reports twice);
- stuck sensors: a valid reading unchanged for ``stuck_cycles`` cycles while another sensor's
  reading changed is dropped until it moves again;
- prediction gate: once the wall is known, the one beam farthest from its predicted range is
  dropped when it is off by more than ``outlier_gate_m`` (a beam through an opening); the
  prediction also breaks the leave-one-out tie of wallfit.reject_one;
- relative yaw: the fit's yaw is filtered as an offset between the autopilot's heading and the
  true one (time constant ``yaw_time_constant_s``), so the vehicle's own yawing passes at once
  while fit noise is averaged; the levelled fit then takes its distance with that normal
  (fit_plane_with_normal), which removes the D cos(yaw error) under-read of a noisy normal;
- health: a source silent for longer than its stale time makes the estimate unhealthy.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass
from functools import partial

import numpy as np

from companion.config import Config, Section
from sensors import wallfit
from sensors.estimate import NwpsEstimate, WallEstimate
from sensors.fusion import CHI2_3DOF_999, FUSIONS, WallPose, make_fusion
from sensors.readings import AttitudeSample, LidarSample, UwbFix

FITS = ("levelled", "free")


@dataclass(frozen=True)
class EstimatorSettings:
    """The [estimator] section (SI units)."""

    fusion: str = "kalman"  # one of sensors.fusion.FUSIONS
    fit: str = "levelled"  # "levelled" (vertical-wall prior) | "free" (the paper's 3-D fit)
    sigma_range_m: float = 0.025  # TFMini: +/-6 cm ~ 3 sigma = 2 cm, plus whole-cm steps, bias
    outlier_gate_m: float = 0.25
    max_incidence_deg: float = 60.0  # beyond it a TFMini gets no return: such a fit is wrong
    stuck_cycles: int = 20
    yaw_time_constant_s: float = 0.5
    accel_noise: float = 0.1  # m^2/s^3: white-acceleration density of the Kalman filter
    uwb_sigma_m: float = 0.10
    uwb_gate_chi2: float = CHI2_3DOF_999
    uwb_reset_after: int = 25
    lidar_stale_s: float = 0.2
    uwb_stale_s: float = 0.5
    attitude_stale_s: float = 0.2
    wall_normal_ned: tuple[float, float, float] = (1.0, 0.0, 0.0)
    wall_offset_m: float = 0.0


def parse_estimator_settings(raw: dict, problems: list[str]) -> EstimatorSettings:
    """Validate the raw [estimator] table (Config.extra["estimator"]); problems name the key."""
    s = Section(raw, "estimator", problems)
    d = EstimatorSettings()
    normal = s.vector("wall_normal_ned", d.wall_normal_ned, unit=True)
    if math.isfinite(normal[2]) and abs(normal[2]) > 1e-6:
        s._fail("wall_normal_ned", f"the wall must be vertical (down component 0), got {normal!r}")
    settings = EstimatorSettings(
        fusion=s.string("fusion", d.fusion, choices=FUSIONS),
        fit=s.string("fit", d.fit, choices=FITS),
        sigma_range_m=s.number("sigma_range_m", d.sigma_range_m, positive=True),
        outlier_gate_m=s.number("outlier_gate_m", d.outlier_gate_m, positive=True),
        max_incidence_deg=s.number("max_incidence_deg", d.max_incidence_deg, min=1.0, max=89.0),
        stuck_cycles=s.integer("stuck_cycles", d.stuck_cycles, min=2),
        yaw_time_constant_s=s.number("yaw_time_constant_s", d.yaw_time_constant_s, min=0.0),
        accel_noise=s.number("accel_noise", d.accel_noise, positive=True),
        uwb_sigma_m=s.number("uwb_sigma_m", d.uwb_sigma_m, positive=True),
        uwb_gate_chi2=s.number("uwb_gate_chi2", d.uwb_gate_chi2, positive=True),
        uwb_reset_after=s.integer("uwb_reset_after", d.uwb_reset_after, min=1),
        lidar_stale_s=s.number("lidar_stale_s", d.lidar_stale_s, positive=True),
        uwb_stale_s=s.number("uwb_stale_s", d.uwb_stale_s, positive=True),
        attitude_stale_s=s.number("attitude_stale_s", d.attitude_stale_s, positive=True),
        wall_normal_ned=normal,
        wall_offset_m=s.number("wall_offset_m", d.wall_offset_m),
    )
    s.finish()
    return settings


def _wrap(angle: float) -> float:
    return (angle + math.pi) % (2 * math.pi) - math.pi


class Estimator:
    """Feeds of LidarSample / UwbFix / AttitudeSample in, NwpsEstimate out (see the module).

    The per-sample work is float arithmetic on tuples and lists: with 4 sensors NumPy's call
    overhead outweighs the arithmetic. What depends only on the configuration is prepared here,
    and the mounts in the levelled frame once per attitude sample.
    """

    def __init__(self, config: Config, settings: EstimatorSettings | None = None):
        self.settings = s = settings or EstimatorSettings()
        self.mounts = wallfit.Mounts.of(
            [m.position_m for m in config.lidars], [m.direction for m in config.lidars]
        )
        tip = tuple(float(x) for x in config.vehicle.tool_tip_m)
        length = max(math.hypot(*tip), 1e-9)
        self.tool_tip, self.tool_axis = tip, tuple(x / length for x in tip)
        self.tag_offset = tuple(float(x) for x in config.uwb.tag_offset_m)
        self.wall = WallPose(s.wall_normal_ned, s.wall_offset_m)
        self.fusion = make_fusion(
            s.fusion,
            self.wall,
            accel_noise=s.accel_noise,
            uwb_sigma_m=s.uwb_sigma_m,
            uwb_gate_chi2=s.uwb_gate_chi2,
            reset_after=s.uwb_reset_after,
            stale_s=max(s.lidar_stale_s, s.uwb_stale_s),
        )
        self._levelled_fit = s.fit == "levelled"
        self._wall_heading = self.wall.heading_rad
        self._max_incidence_rad = math.radians(s.max_incidence_deg)
        self._m = m = len(self.mounts.positions)
        self._pending: dict[int, float] = {}  # sensor -> range (NaN when invalid)
        self._pending_t = -math.inf
        self._heard = [-math.inf] * m  # last sample of each sensor, valid or not
        self._first_t = math.nan  # the first LIDAR sample: until stale, all sensors are alive
        self._previous = [math.nan] * m  # last valid range, for the stuck test
        self._unchanged = [0] * m
        self._attitude: AttitudeSample | None = None
        self._levelled: wallfit.Levelled | None = None  # the mounts at self._attitude
        # True heading - the autopilot's (rad): 0 (trust the autopilot) until the LIDAR fits it.
        self._heading_offset = 0.0
        self._yaw_t = -math.inf
        self._yaw_fits = 0
        self._uwb_t = -math.inf
        self._wall: WallEstimate | tuple | None = None  # see wall_estimate
        self._wall_sigma = math.nan
        self._lidars_used: tuple[bool, ...] = ()
        self._wall_t = -math.inf  # last valid wall estimate
        self.counts = {"lidar_invalid": 0, "lidar_stuck": 0, "lidar_gated": 0, "uwb_gated": 0}

    # --- inputs -----------------------------------------------------------------------

    def on_attitude(self, sample: AttitudeSample) -> None:
        if self._attitude is None:  # keep the heading learnt so far (against a yaw of 0)
            self._heading_offset = _wrap(self._heading_offset - sample.yaw_rad)
        self._attitude = sample
        self._levelled = None

    def on_uwb(self, fix: UwbFix) -> None:
        """A tag position (world NED): moved to the body origin, then fused."""
        x, y, z = self._frame().to_levelled(self.tag_offset)
        heading = self._heading()
        cy, sy = math.cos(heading), math.sin(heading)
        n, e, d = fix.position_ned
        origin = (float(n) - (cy * x - sy * y), float(e) - (sy * x + cy * y), float(d) - z)
        if not self.fusion.on_uwb(fix.t, origin):
            self.counts["uwb_gated"] += 1
        self._uwb_t = fix.t

    def on_lidar(self, sample: LidarSample) -> None:
        self._on_range(sample.t, sample.index, sample.range_m if sample.valid else math.nan)

    def _on_range(self, t: float, index: int, range_m: float) -> None:
        """on_lidar without the sample object: range_m NaN (or inf, <= 0) when invalid."""
        if not 0 <= index < self._m:
            return
        pending = self._pending
        if index in pending:
            self._fit_cycle()
        pending[index] = range_m
        if t > self._pending_t:
            self._pending_t = t
        self._heard[index] = t
        if self._first_t != self._first_t:  # NaN: the first sample
            self._first_t = t
        if len(pending) == self._m:
            self._fit_cycle()
            return
        # Before the first stale time every sensor counts as alive; later, a silent one does
        # not hold the cycle back.
        since = t - self.settings.lidar_stale_s
        if self._first_t >= since:
            return
        for i, heard in enumerate(self._heard):
            if heard >= since and i not in pending:
                return
        self._fit_cycle()

    # --- the LIDAR cycle --------------------------------------------------------------

    def _frame(self) -> wallfit.Levelled:
        """The mounts in the levelled frame of the latest attitude, once per attitude sample."""
        levelled = self._levelled
        if levelled is None:
            a = self._attitude
            roll, pitch = (0.0, 0.0) if a is None else (a.roll_rad, a.pitch_rad)
            levelled = self._levelled = self.mounts.levelled(roll, pitch)
        return levelled

    def _heading(self) -> float:
        """The best heading (rad): the autopilot's, corrected by the filtered offset."""
        a = self._attitude
        return (0.0 if a is None else a.yaw_rad) + self._heading_offset

    def _ranges(self) -> list[float]:
        d = [math.nan] * self._m
        for i, r in self._pending.items():
            if 0.0 < r < math.inf:
                d[i] = r
            else:
                self.counts["lidar_invalid"] += 1
        return d

    def _drop_stuck(self, d: list[float]) -> None:
        previous, unchanged, limit = self._previous, self._unchanged, self.settings.stuck_cycles
        changed = [r == r and r != p for r, p in zip(d, previous, strict=True)]  # r == r: valid
        moved = any(changed)
        for i, r in enumerate(d):
            if r == r:
                if changed[i]:
                    unchanged[i] = 0
                elif moved:
                    unchanged[i] += 1
                previous[i] = r
            if unchanged[i] >= limit:
                if r == r:
                    self.counts["lidar_stuck"] += 1
                d[i] = math.nan

    def _body_normal(self, frame: wallfit.Levelled) -> wallfit.Vec3:
        """The filtered wall normal in body FRD."""
        n, e, d = self.wall.normal_ned
        heading = self._heading()
        cy, sy = math.cos(heading), math.sin(heading)
        return frame.to_body((cy * n + sy * e, cy * e - sy * n, d))

    def _predicted_ranges(self, t: float, normal: wallfit.Vec3):
        """Each beam's expected range (m) and the 1-sigma uncertainty of the wall distance."""
        state = self.fusion.wall_distance(t)
        if state is None:
            return None
        distance, variance = state
        nx, ny, nz = normal
        ranges = []
        for (sx, sy, sz), (ax, ay, az) in zip(
            self.mounts.positions, self.mounts.directions, strict=True
        ):
            facing = ax * nx + ay * ny + az * nz
            gap = distance - (sx * nx + sy * ny + sz * nz)
            ranges.append(gap / facing if facing else math.copysign(math.inf, gap))
        return ranges, math.sqrt(variance)

    def _gate(self, d: list[float], predicted) -> None:
        """Drop the one beam farthest from its prediction if beyond the gate (widened by the
        prediction's own 3-sigma uncertainty, large while only the UWB has spoken)."""
        if predicted is None:
            return
        ranges, uncertainty = predicted
        worst, error = -1, -1.0
        for i, r in enumerate(d):
            if r == r and abs(r - ranges[i]) > error:
                worst, error = i, abs(r - ranges[i])
        if worst >= 0 and error > self.settings.outlier_gate_m + 3 * uncertainty:
            d[worst] = math.nan
            self.counts["lidar_gated"] += 1

    def _fit(self, d: list[float], frame: wallfit.Levelled, predicted) -> wallfit.PlaneFit | None:
        if self._levelled_fit:
            fit_fn = partial(wallfit.fit_levelled, frame)
        else:
            fit_fn = partial(wallfit.fit_free, self.mounts)
        fit = fit_fn(d)
        if fit is not None and not self._believable(fit):
            expected = None if predicted is None else predicted[0]
            fit = wallfit.reject_one(fit_fn, d, self._believable, expected)
        return fit

    def _believable(self, fit: wallfit.PlaneFit) -> bool:
        return wallfit.is_consistent(fit, self.settings.sigma_range_m) and wallfit.faces_beams(
            fit, self.mounts.directions, self._max_incidence_rad
        )

    def _agreeing(self, d: list[float], normal: wallfit.Vec3) -> list[bool]:
        """Beams whose own wall offset (n . p_i, n known) is within the gate of the median:
        with the normal known, each beam measures D alone, and the median outvotes one bad."""
        offsets = wallfit.wall_offsets(self.mounts, d, normal)
        valid = [o == o for o in offsets]
        if not any(valid):
            return valid
        median = statistics.median(o for o in offsets if o == o)
        gate = self.settings.outlier_gate_m
        return [o == o and abs(o - median) <= gate for o in offsets]

    def _update_yaw(self, t: float, fit_yaw: float) -> None:
        autopilot = 0.0 if self._attitude is None else self._attitude.yaw_rad
        measured = _wrap(self._wall_heading - fit_yaw - autopilot)
        # A first-order filter, started as a running mean: the first fit replaces the
        # autopilot's heading, the first n fits weigh 1/n each until the time constant rules.
        self._yaw_fits += 1
        dt = t - self._yaw_t if math.isfinite(self._yaw_t) else 0.0
        alpha = max(dt / (self.settings.yaw_time_constant_s + dt), 1.0 / self._yaw_fits)
        self._heading_offset = _wrap(
            self._heading_offset + alpha * _wrap(measured - self._heading_offset)
        )
        self._yaw_t = t

    def _fit_cycle(self) -> None:
        t = self._pending_t
        d = self._ranges()
        self._pending.clear()
        self._pending_t = -math.inf
        self._drop_stuck(d)
        frame = self._frame()
        predicted = self._predicted_ranges(t, self._body_normal(frame))
        self._gate(d, predicted)
        fit = self._fit(d, frame, predicted)
        if fit is not None:
            self._update_yaw(t, frame.yaw(fit.normal))
        if self._levelled_fit:
            normal = self._body_normal(frame)
            used = fit.used if fit is not None else self._agreeing(d, normal)
            fit = wallfit.fit_with_normal(
                self.mounts, [r if u else math.nan for r, u in zip(d, used, strict=True)], normal
            )
        self._publish(t, fit, frame, d)

    def _publish(self, t: float, fit, frame: wallfit.Levelled, d: list[float]) -> None:
        if fit is None:
            reason = "inconsistent ranges" if any(r == r for r in d) else "no valid ranges"
            self._wall = (t, None, frame, reason)
            self._wall_sigma, self._lidars_used = math.nan, (False,) * self._m
            return
        redundancy = fit.redundancy
        spread = fit.sigma_m**2 / redundancy if redundancy > 0 else 0.0
        variance = max(self.settings.sigma_range_m**2, spread) / sum(fit.used)
        self.fusion.on_wall(t, fit.distance_m, variance, fit.sigma_m)
        self._wall = (t, fit, frame, "")
        self._wall_sigma, self._lidars_used = fit.sigma_m, fit.used
        self._wall_t = t

    @property
    def wall_estimate(self) -> WallEstimate | None:
        """The wall from the latest LIDAR cycle, built when asked for (a cycle needs none)."""
        wall = self._wall
        if isinstance(wall, tuple):
            t, fit, frame, reason = wall
            if fit is None:
                nan = math.nan
                used = (False,) * self._m
                wall = WallEstimate(t, nan, nan, (nan,) * 3, nan, nan, used, False, reason)
            else:
                tool_gap, _ = wallfit.tool_distances(fit, self.tool_tip, self.tool_axis)
                yaw = frame.yaw(fit.normal)
                wall = WallEstimate(
                    t, fit.distance_m, yaw, fit.normal, fit.sigma_m, tool_gap, fit.used, True
                )
            self._wall = wall
        return wall

    # --- output -----------------------------------------------------------------------

    def healthy(self, t: float) -> bool:
        """Every source the chosen fusion relies on has reported within its stale time."""
        s = self.settings
        attitude = self._attitude
        attitude_ok = attitude is not None and t - attitude.t <= s.attitude_stale_s
        if s.fusion != "uwb" and self._levelled_fit and not attitude_ok:
            return False  # the levelled fit needs the attitude
        lidar_ok = t - self._wall_t <= s.lidar_stale_s
        uwb_ok = t - self._uwb_t <= s.uwb_stale_s
        if s.fusion == "uwb":
            return uwb_ok
        return lidar_ok if s.fusion == "lidar" else lidar_ok and uwb_ok

    def _heading_now(self) -> tuple[float, float]:
        """The world heading and the relative yaw (rad), NaN before any attitude or fit."""
        if self._attitude is None and not math.isfinite(self._yaw_t):
            return math.nan, math.nan
        heading = _wrap(self._heading())
        return heading, _wrap(self._wall_heading - heading)

    def estimate(self, t: float) -> NwpsEstimate:
        """The fused estimate at time t (s); NaN where nothing is known yet."""
        fused = self.fusion.fused(t)
        if fused is None:
            nan3 = (math.nan,) * 3
            position, velocity, covariance, distance = nan3, nan3, (nan3,) * 3, math.nan
        else:
            position, velocity, covariance, distance, _ = fused
        heading, wall_yaw = self._heading_now()
        return NwpsEstimate(
            t=t,
            wall_distance_m=distance,
            wall_yaw_rad=wall_yaw,
            sigma_m=self._wall_sigma,
            position_ned=position,
            velocity_ned=velocity,
            covariance_ned=covariance,
            yaw_rad=heading,
            healthy=fused is not None and self.healthy(t),
            reset_counter=self.fusion.resets,
            lidars_used=self._lidars_used,
            source=self.fusion.name,
        )

    def replay_row(self, t: float) -> tuple:
        """estimate(t) as the OUTPUT_COLUMNS of nwps replay, without the fields it leaves out
        (velocity, covariance): a third of the cost."""
        located = self.fusion.position(t)
        position, distance = ((math.nan,) * 3, math.nan) if located is None else located
        wall_yaw = self._heading_now()[1]
        healthy = located is not None and self.healthy(t)
        return (t, distance, wall_yaw, self._wall_sigma, *position, healthy)


OUTPUT_COLUMNS = (
    "t",
    "wall_distance_m",
    "wall_yaw_rad",
    "sigma_m",
    "pos_n_m",
    "pos_e_m",
    "pos_d_m",
    "valid",
)


# One replay row: t (s), the LIDAR samples [(sensor, range m)] (NaN/inf/<= 0: invalid), the
# UWB tag position (world NED, m) or None, the attitude (roll, pitch, yaw, rad) or None.
Event = tuple[float, list[tuple[int, float]], "tuple[float, float, float] | None", "tuple | None"]


def run_events(estimator: Estimator, events: list[Event], progress=None) -> list[tuple]:
    """Feed replay rows to the estimator; one output row (OUTPUT_COLUMNS) per input row.

    progress(k) is called every 10000 rows.
    """
    on_attitude, on_uwb = estimator.on_attitude, estimator.on_uwb
    on_range, replay_row = estimator._on_range, estimator.replay_row
    out = []
    for k, (t, lidars, uwb, attitude) in enumerate(events):
        if attitude is not None:
            on_attitude(AttitudeSample(t, *attitude))
        if uwb is not None:
            on_uwb(UwbFix(t, uwb))
        for i, r in lidars:
            on_range(t, i, r)
        out.append(replay_row(t))
        if progress is not None and k % 10000 == 0:
            progress(k)
    return out


def run_rows(
    estimator: Estimator,
    t: np.ndarray,
    lidar_m: np.ndarray,
    lidar_present: np.ndarray,
    uwb_ned: np.ndarray,
    attitude: np.ndarray,
    progress=None,
) -> np.ndarray:
    """run_events on arrays: one output row (OUTPUT_COLUMNS) per input row.

    t (n,) s; lidar_m (n, m) ranges with NaN/inf/<= 0 an invalid sample; lidar_present (n, m)
    whether the row carries a sample of that sensor; uwb_ned (n, 3) tag positions (world NED)
    and attitude (n, 3) roll, pitch, yaw (rad), rows of NaN where absent.
    """
    has_uwb = (~np.isnan(uwb_ned).any(axis=1)).tolist()
    has_attitude = (~np.isnan(attitude).any(axis=1)).tolist()
    events = [
        (
            tk,
            [(i, r) for i, (r, here) in enumerate(zip(ranges, present, strict=True)) if here],
            tuple(uwb) if with_uwb else None,
            tuple(angles) if with_attitude else None,
        )
        for tk, ranges, present, uwb, with_uwb, angles, with_attitude in zip(
            t.tolist(),
            lidar_m.tolist(),
            lidar_present.tolist(),
            uwb_ned.tolist(),
            has_uwb,
            attitude.tolist(),
            has_attitude,
            strict=True,
        )
    ]
    out = run_events(estimator, events, progress)
    return np.array(out, float).reshape(-1, len(OUTPUT_COLUMNS))
