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


def _rotation_ned_from_body(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """R with v_ned = R @ v_body (ZYX Euler angles, body FRD)."""
    cy, sy = math.cos(yaw), math.sin(yaw)
    yaw_matrix = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    return yaw_matrix @ wallfit.levelling_rotation(roll, pitch)


class Estimator:
    """Feeds of LidarSample / UwbFix / AttitudeSample in, NwpsEstimate out (see the module)."""

    def __init__(self, config: Config, settings: EstimatorSettings | None = None):
        self.settings = s = settings or EstimatorSettings()
        self.positions = np.array([m.position_m for m in config.lidars], float)
        self.directions = np.array([m.direction for m in config.lidars], float)
        self.tool_tip = np.array(config.vehicle.tool_tip_m, float)
        self.tool_axis = self.tool_tip / max(np.linalg.norm(self.tool_tip), 1e-9)
        self.tag_offset = np.array(config.uwb.tag_offset_m, float)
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
        m = len(self.positions)
        self._pending: dict[int, LidarSample] = {}
        self._heard = [-math.inf] * m  # last sample of each sensor, valid or not
        self._first_t = math.nan  # the first LIDAR sample: until stale, all sensors are alive
        self._previous = np.full(m, math.nan)  # last valid range, for the stuck test
        self._unchanged = np.zeros(m, int)
        self._attitude: AttitudeSample | None = None
        # True heading - the autopilot's (rad): 0 (trust the autopilot) until the LIDAR fits it.
        self._heading_offset = 0.0
        self._yaw_t = -math.inf
        self._yaw_fits = 0
        self._uwb_t = -math.inf
        self.wall_estimate: WallEstimate | None = None
        self._wall_t = -math.inf  # last valid wall estimate
        self.counts = {"lidar_invalid": 0, "lidar_stuck": 0, "lidar_gated": 0, "uwb_gated": 0}

    # --- inputs -----------------------------------------------------------------------

    def on_attitude(self, sample: AttitudeSample) -> None:
        if self._attitude is None:  # keep the heading learnt so far (against a yaw of 0)
            self._heading_offset = _wrap(self._heading_offset - sample.yaw_rad)
        self._attitude = sample

    def on_uwb(self, fix: UwbFix) -> None:
        """A tag position (world NED): moved to the body origin, then fused."""
        roll, pitch, yaw = self._attitude_angles()
        offset = _rotation_ned_from_body(roll, pitch, yaw) @ self.tag_offset
        if not self.fusion.on_uwb(fix.t, np.asarray(fix.position_ned, float) - offset):
            self.counts["uwb_gated"] += 1
        self._uwb_t = fix.t

    def on_lidar(self, sample: LidarSample) -> None:
        if not 0 <= sample.index < len(self.positions):
            return
        if sample.index in self._pending:
            self._fit_cycle()
        self._pending[sample.index] = sample
        self._heard[sample.index] = sample.t
        if math.isnan(self._first_t):
            self._first_t = sample.t
        since = sample.t - self.settings.lidar_stale_s
        starting = self._first_t >= since
        if all(
            i in self._pending or (heard < since and not starting)
            for i, heard in enumerate(self._heard)
        ):
            self._fit_cycle()

    # --- the LIDAR cycle --------------------------------------------------------------

    def _attitude_angles(self) -> tuple[float, float, float]:
        """Roll, pitch and the best heading (autopilot's corrected by the filtered offset)."""
        a = self._attitude
        roll, pitch, yaw = (0.0, 0.0, 0.0) if a is None else (a.roll_rad, a.pitch_rad, a.yaw_rad)
        return roll, pitch, yaw + self._heading_offset

    def _ranges(self) -> np.ndarray:
        d = np.full(len(self.positions), math.nan)
        for i, sample in self._pending.items():
            if sample.valid and math.isfinite(sample.range_m) and sample.range_m > 0:
                d[i] = sample.range_m
            else:
                self.counts["lidar_invalid"] += 1
        return d

    def _drop_stuck(self, d: np.ndarray) -> None:
        valid = np.isfinite(d)
        changed = valid & (d != self._previous)
        others_moved = (changed.sum() - changed) > 0
        self._unchanged = np.where(changed, 0, self._unchanged + (valid & others_moved))
        self._previous = np.where(valid, d, self._previous)
        stuck = self._unchanged >= self.settings.stuck_cycles
        self.counts["lidar_stuck"] += int((stuck & valid).sum())
        d[stuck] = math.nan

    def _body_normal(self, roll: float, pitch: float, yaw: float) -> np.ndarray:
        """The filtered wall normal in body FRD."""
        normal_ned = np.asarray(self.wall.normal_ned, float)
        return _rotation_ned_from_body(roll, pitch, yaw).T @ normal_ned

    def _predicted_ranges(self, t: float, normal: np.ndarray) -> tuple[np.ndarray, float] | None:
        """Each beam's expected range (m) and the 1-sigma uncertainty of the wall distance."""
        state = self.fusion.state(t)
        if state is None:
            return None
        ranges = (state.wall_distance_m - self.positions @ normal) / (self.directions @ normal)
        return ranges, math.sqrt(state.wall_distance_var_m2)

    def _gate(self, d: np.ndarray, predicted: tuple[np.ndarray, float] | None) -> None:
        """Drop the one beam farthest from its prediction if beyond the gate (widened by the
        prediction's own 3-sigma uncertainty, large while only the UWB has spoken)."""
        if predicted is None or not np.isfinite(d).any():
            return
        ranges, uncertainty = predicted
        error = np.where(np.isfinite(d), np.abs(d - ranges), -1.0)
        worst = int(np.argmax(error))
        if error[worst] > self.settings.outlier_gate_m + 3 * uncertainty:
            d[worst] = math.nan
            self.counts["lidar_gated"] += 1

    def _fit(self, d: np.ndarray, roll: float, pitch: float, predicted) -> wallfit.PlaneFit | None:
        if self.settings.fit == "levelled":
            fit_fn = partial(
                wallfit.fit_plane_levelled,
                self.positions,
                self.directions,
                roll_rad=roll,
                pitch_rad=pitch,
            )
        else:
            fit_fn = partial(wallfit.fit_plane_lsq, self.positions, self.directions)
        fit = fit_fn(d)
        if fit is not None and not self._believable(fit):
            expected = None if predicted is None else predicted[0]
            fit = wallfit.reject_one(fit_fn, d, self._believable, expected)
        return fit

    def _believable(self, fit: wallfit.PlaneFit) -> bool:
        s = self.settings
        return wallfit.is_consistent(fit, s.sigma_range_m) and wallfit.faces_beams(
            fit, self.directions, math.radians(s.max_incidence_deg)
        )

    def _agreeing(self, d: np.ndarray, normal: np.ndarray) -> np.ndarray:
        """Beams whose own wall offset (n . p_i, n known) is within the gate of the median:
        with the normal known, each beam measures D alone, and the median outvotes one bad."""
        offsets = wallfit.beam_points(self.positions, self.directions, d) @ normal
        valid = np.isfinite(offsets)
        if not valid.any():
            return valid
        median = float(np.median(offsets[valid]))
        with np.errstate(invalid="ignore"):
            return valid & (np.abs(offsets - median) <= self.settings.outlier_gate_m)

    def _update_yaw(self, t: float, fit_yaw: float) -> None:
        autopilot = 0.0 if self._attitude is None else self._attitude.yaw_rad
        measured = _wrap(self.wall.heading_rad - fit_yaw - autopilot)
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
        t = max(sample.t for sample in self._pending.values())
        d = self._ranges()
        self._pending.clear()
        self._drop_stuck(d)
        roll, pitch, yaw = self._attitude_angles()
        predicted = self._predicted_ranges(t, self._body_normal(roll, pitch, yaw))
        self._gate(d, predicted)
        fit = self._fit(d, roll, pitch, predicted)
        if fit is not None:
            self._update_yaw(t, wallfit.relative_yaw(fit.normal, roll, pitch))
        roll, pitch, yaw = self._attitude_angles()
        if self.settings.fit == "levelled":
            normal = self._body_normal(roll, pitch, yaw)
            mask = np.array(fit.used) if fit is not None else self._agreeing(d, normal)
            fit = wallfit.fit_plane_with_normal(
                self.positions, self.directions, np.where(mask, d, math.nan), normal
            )
        self._publish(t, fit, roll, pitch, d)

    def _publish(self, t, fit, roll, pitch, d) -> None:
        if fit is None:
            reason = "no valid ranges" if not np.isfinite(d).any() else "inconsistent ranges"
            used = tuple(False for _ in d)
            self.wall_estimate = WallEstimate(
                t, math.nan, math.nan, (math.nan,) * 3, math.nan, math.nan, used, False, reason
            )
            return
        spread = fit.sigma_m**2 / fit.redundancy if fit.redundancy > 0 else 0.0
        variance = max(self.settings.sigma_range_m**2, spread) / sum(fit.used)
        self.fusion.on_wall(t, fit.distance_m, variance, fit.sigma_m)
        tool_gap, _ = wallfit.tool_distances(fit, self.tool_tip, self.tool_axis)
        self.wall_estimate = WallEstimate(
            t,
            fit.distance_m,
            wallfit.relative_yaw(fit.normal, roll, pitch),
            tuple(float(x) for x in fit.normal),
            fit.sigma_m,
            tool_gap,
            fit.used,
            True,
        )
        self._wall_t = t

    # --- output -----------------------------------------------------------------------

    def healthy(self, t: float) -> bool:
        """Every source the chosen fusion relies on has reported within its stale time."""
        s = self.settings
        lidar_ok = t - self._wall_t <= s.lidar_stale_s
        uwb_ok = t - self._uwb_t <= s.uwb_stale_s
        attitude_ok = self._attitude is not None and t - self._attitude.t <= s.attitude_stale_s
        needs_attitude = s.fit == "levelled" and s.fusion != "uwb"
        if needs_attitude and not attitude_ok:
            return False
        return {"uwb": uwb_ok, "lidar": lidar_ok}.get(s.fusion, lidar_ok and uwb_ok)

    def estimate(self, t: float) -> NwpsEstimate:
        """The fused estimate at time t (s); NaN where nothing is known yet."""
        state = self.fusion.state(t)
        nan3 = (math.nan,) * 3
        if state is None:
            position, velocity, covariance, distance = nan3, nan3, (nan3,) * 3, math.nan
        else:
            position = tuple(float(x) for x in state.position_ned)
            velocity = tuple(float(x) for x in state.velocity_ned)
            covariance = tuple(tuple(float(x) for x in row) for row in state.covariance_ned)
            distance = state.wall_distance_m
        heading = math.nan
        if self._attitude is not None or math.isfinite(self._yaw_t):
            heading = _wrap(self._attitude_angles()[2])
        wall = self.wall_estimate
        return NwpsEstimate(
            t=t,
            wall_distance_m=distance,
            wall_yaw_rad=_wrap(self.wall.heading_rad - heading)
            if math.isfinite(heading)
            else math.nan,
            sigma_m=math.nan if wall is None else wall.sigma_m,
            position_ned=position,
            velocity_ned=velocity,
            covariance_ned=covariance,
            yaw_rad=heading,
            healthy=state is not None and self.healthy(t),
            reset_counter=self.fusion.resets,
            lidars_used=() if wall is None else wall.used,
            source=self.fusion.name,
        )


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


def run_rows(
    estimator: Estimator,
    t: np.ndarray,
    lidar_m: np.ndarray,
    lidar_present: np.ndarray,
    uwb_ned: np.ndarray,
    attitude: np.ndarray,
    progress=None,
) -> np.ndarray:
    """Feed replay rows to the estimator; one output row (OUTPUT_COLUMNS) per input row.

    t (n,) s; lidar_m (n, m) ranges with NaN/inf/<= 0 an invalid sample; lidar_present (n, m)
    whether the row carries a sample of that sensor; uwb_ned (n, 3) tag positions (world NED)
    and attitude (n, 3) roll, pitch, yaw (rad), rows of NaN where absent. progress(k) is
    called every 10000 rows.
    """
    out = np.empty((len(t), len(OUTPUT_COLUMNS)))
    has_uwb = ~np.isnan(uwb_ned).any(axis=1)
    has_attitude = ~np.isnan(attitude).any(axis=1)
    for k in range(len(t)):
        tk = float(t[k])
        if has_attitude[k]:
            estimator.on_attitude(AttitudeSample(tk, *(float(x) for x in attitude[k])))
        if has_uwb[k]:
            estimator.on_uwb(UwbFix(tk, tuple(float(x) for x in uwb_ned[k])))
        for i in np.flatnonzero(lidar_present[k]):
            r = float(lidar_m[k, i])
            valid = math.isfinite(r) and r > 0
            estimator.on_lidar(
                LidarSample(tk, int(i), r, 0, True)
                if valid
                else LidarSample.invalid(tk, int(i), 0, "")
            )
        e = estimator.estimate(tk)
        out[k] = (tk, e.wall_distance_m, e.wall_yaw_rad, e.sigma_m, *e.position_ned, e.healthy)
        if progress is not None and k % 10000 == 0:
            progress(k)
    return out
