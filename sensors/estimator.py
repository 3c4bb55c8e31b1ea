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
  (wallfit.mean_offset), which removes the D cos(yaw error) under-read of a noisy normal;
- health: a source silent for longer than its stale time makes the estimate unhealthy;
- wall edges: a beam whose footprint is off the surveyed wall (``wall_extent_m``, from the
  UWB + IMU along-wall position) or whose range is off the prediction (another surface: the
  wall's end, an opening, a pillar, a recess) is dropped, every such beam in a cycle; a cycle
  left with none is a wall lost, not a fit; ``wall_lost_cycles`` of them in a row (or no fit
  for ``lidar_stale_s``) and the estimate says so (``NwpsEstimate.wall_valid``, its reason).

The cycle works in the levelled frame: beam i's hit point p_i = (x, y) and direction (ax, ay)
there, and the filtered wall normal n = (c, s), so that n . p_i is beam i's own wall offset.

The Estimator orchestrates; its parts are sensors/lidar_cycles.py (samples into cycles),
beam_gate.py (stuck, prediction gate), wall_survey.py (footprints, surveyed ends),
wall_fitter.py (believability, the distance with the filtered normal), heading_tracker.py
(attitude, heading offset), wall_track.py (held or lost) and source_health.py (stale times).
The batch replay of logs (thousands of rows at once) is sensors/estimator_batch.py.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from sensors import wallfit
from sensors.beam_gate import BeamGate
from sensors.config import Config, Section, read_settings, setting
from sensors.estimate import NwpsEstimate, WallEstimate
from sensors.fusion import CHI2_3DOF_999, FUSIONS, WallPose, make_fusion
from sensors.geometry import GRAVITY_MPS2
from sensors.heading_tracker import HeadingTracker
from sensors.lidar_cycles import LidarCycles
from sensors.readings import AccelSample, AttitudeSample, LidarSample, UwbFix
from sensors.source_health import SourceHealth
from sensors.wall_fitter import WallFitter, wall_estimate_of
from sensors.wall_survey import WallSurvey, predicted_ranges
from sensors.wall_track import WALL_JUMPED, WALL_OFF_SURVEY, WallTrack

FITS = ("levelled", "free")
# The free fit's distance under-reads (D = d cos(tilt) with a noisy tilt: up to 9 cm in the
# bench's approaches), and the prediction gate measures the beams against it: with the free
# fit the gate is at least the 0.25 m it was before the wall edges' 0.10 m.
FREE_FIT_GATE_M = 0.25


@dataclass(frozen=True)
class EstimatorSettings:
    """The [estimator] section (SI units)."""

    fusion: str = setting("kalman", choices=FUSIONS, help="the fusion of the wall fit and the UWB")
    fit: str = setting(
        "levelled",
        choices=FITS,
        help="levelled (vertical-wall prior) or free (the paper's 3-D fit)",
    )
    sigma_range_m: float = setting(
        0.025,
        unit="m",
        positive=True,
        help="TFMini range noise: +/-6 cm ~ 3 sigma = 2 cm, plus whole-cm steps, bias",
    )
    outlier_gate_m: float = setting(
        0.10, unit="m", positive=True, help="a beam farther from its predicted range is dropped"
    )
    max_incidence_deg: float = setting(
        60.0, unit="deg", min=1.0, max=89.0, help="beyond it a TFMini gets no return: a wrong fit"
    )
    stuck_cycles: int = setting(
        20, min=2, help="cycles a valid reading may stay unchanged while another's changes"
    )
    yaw_time_constant_s: float = setting(
        0.5, unit="s", min=0.0, help="the fit's relative yaw, filtered as a heading offset"
    )
    accel_noise: float = setting(
        0.1, unit="m^2/s^3", positive=True, help="white-acceleration density of the Kalman filter"
    )
    # ... and what is left of it when the autopilot's accelerometer gives the acceleration:
    # its white noise, vibration and timing (its bias is a state of the filter; see docs).
    # The real PX4 SIH's 50 Hz HIGHRES_IMU has 0.34-1.15 m/s^2 of white noise per message
    # (sigma^2 * 0.02 s = 0.002-0.026); 0.01 also keeps the IMU's hold on a UWB multipath burst.
    imu_accel_noise: float = setting(
        0.01, unit="m^2/s^3", positive=True, help="the same with the autopilot's accelerometer"
    )
    imu_stale_s: float = setting(
        0.1, unit="s", positive=True, help="an accelerometer sample older than this is not used"
    )
    imu_bias_sigma_mps2: float = setting(
        0.2, unit="m/s^2", positive=True, help="the accelerometer's bias (world frame) at a start"
    )
    # Its random walk. Mostly the autopilot's attitude error: 1 deg is g sin(1 deg) =
    # 0.17 m/s^2 in the world frame, and the real PX4 SIH's wanders over about 3 s.
    imu_bias_drift: float = setting(
        3e-3, unit="m^2/s^5", positive=True, help="the accelerometer bias's random walk"
    )
    uwb_sigma_m: float = setting(0.10, unit="m", positive=True, help="UWB fix noise")
    uwb_gate_chi2: float = setting(
        CHI2_3DOF_999, positive=True, help="a UWB fix farther (squared Mahalanobis) is gated out"
    )
    uwb_reset_after: int = setting(25, min=1, help="gated UWB fixes in a row: the filter restarts")
    uwb_robust_k: float = setting(
        1.0, min=0.0, help="a fix more sigma off than this counts less (0: off): multipath"
    )
    lidar_stale_s: float = setting(0.2, unit="s", positive=True, help="LIDAR silence: unhealthy")
    uwb_stale_s: float = setting(0.5, unit="s", positive=True, help="UWB silence: unhealthy")
    attitude_stale_s: float = setting(
        0.2, unit="s", positive=True, help="attitude silence: unhealthy"
    )
    wall_normal_ned: tuple[float, float, float] = setting(
        (1.0, 0.0, 0.0), normalise=True, help="the surveyed wall's normal, world NED, vertical"
    )
    wall_offset_m: float = setting(0.0, unit="m", help="the surveyed wall: n . p = offset (NED)")
    wall_extent_m: tuple[float, float] = setting(
        (-math.inf, math.inf),
        unit="m",
        help="the surveyed wall's ends along it, [lo, hi] (+ to the right facing the wall)",
    )
    wall_edge_margin_m: float = setting(
        0.05, unit="m", min=0.0, help="along_limits_m keep the footprints this far inside"
    )
    wall_lost_cycles: int = setting(
        5, min=1, help="LIDAR cycles in a row without a fit: the wall is lost"
    )


def read_estimator_settings(s: Section) -> EstimatorSettings:
    """Validate an [estimator] table; problems go to the section's list (keys named)."""
    settings = read_settings(s, EstimatorSettings)
    normal = settings.wall_normal_ned
    if math.isfinite(normal[2]) and abs(normal[2]) > 1e-6:
        s.fail("wall_normal_ned", f"the wall must be vertical (down component 0), got {normal!r}")
    lo, hi = settings.wall_extent_m
    if not lo < hi:
        s.fail("wall_extent_m", f"expected [lo, hi] with lo < hi, got {[lo, hi]!r}")
    s.finish()
    return settings


def body_to_ned(specific_force_frd, roll: float, pitch: float, yaw: float) -> tuple:
    """An accelerometer's specific force (body FRD, m/s^2) as the acceleration (world NED,
    m/s^2) at that attitude (rad, FRD w.r.t. NED, Z-Y-X): R(roll, pitch, yaw) f + g."""
    fx, fy, fz = specific_force_frd
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    # the body vector levelled (pitch, roll), then turned to the heading
    x = cp * fx + sp * (sr * fy + cr * fz)
    y = cr * fy - sr * fz
    down = -sp * fx + cp * (sr * fy + cr * fz)
    return (cy * x - sy * y, sy * x + cy * y, down + GRAVITY_MPS2)


def _fusion_of(s: EstimatorSettings, wall: WallPose):
    """The fusion the settings choose, of the wall fit and the UWB, for the surveyed wall."""
    return make_fusion(
        s.fusion,
        wall,
        accel_noise=s.accel_noise,
        uwb_sigma_m=s.uwb_sigma_m,
        uwb_gate_chi2=s.uwb_gate_chi2,
        reset_after=s.uwb_reset_after,
        uwb_robust_k=s.uwb_robust_k,
        stale_s=max(s.lidar_stale_s, s.uwb_stale_s),
        imu_accel_noise=s.imu_accel_noise,
        imu_stale_s=s.imu_stale_s,
        imu_bias_sigma_mps2=s.imu_bias_sigma_mps2,
        imu_bias_drift=s.imu_bias_drift,
    )


def body_origin(position_ned, tag_levelled, heading: float) -> tuple[float, float, float]:
    """The body origin (world NED, m) of a UWB tag at position_ned with its offset from the
    origin tag_levelled (levelled frame, m), at heading (rad)."""
    x, y, z = tag_levelled
    cy, sy = math.cos(heading), math.sin(heading)
    n, e, d = position_ned
    return float(n) - (cy * x - sy * y), float(e) - (sy * x + cy * y), float(d) - z


# The estimator's counters (Estimator.counts).
COUNTS = (
    "lidar_invalid",
    "lidar_stuck",
    "lidar_gated",
    "lidar_off_survey",
    "uwb_gated",
    "heading_resets",
)


class Estimator:
    """Feeds of LidarSample / UwbFix / AttitudeSample in, NwpsEstimate out (see the module).

    The per-sample work is float arithmetic on tuples and lists: with 4 sensors NumPy's call
    overhead outweighs the arithmetic. What depends only on the configuration is prepared here,
    and the mounts in the levelled frame once per attitude sample (when a cycle needs them).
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
        self.fusion = _fusion_of(s, self.wall)
        self._levelled_fit = s.fit == "levelled"
        self._sources = SourceHealth(
            s.fusion, self._levelled_fit, s.attitude_stale_s, s.uwb_stale_s
        )
        self._wall_normal = self.wall.normal_ned[:2]
        self._m = m = len(self.mounts.positions)
        self._levelled: wallfit.Levelled | None = None  # the mounts at self.attitude
        self._heading = HeadingTracker(
            self._wall_normal, self.wall.heading_rad, s.yaw_time_constant_s
        )
        self._track = WallTrack(m, s.lidar_stale_s, s.wall_lost_cycles)
        self._edge_side = 0
        self._survey = WallSurvey(self._wall_normal, s.wall_extent_m, s.wall_edge_margin_m)
        self.counts = dict.fromkeys(COUNTS, 0)
        gate_m = s.outlier_gate_m if self._levelled_fit else max(s.outlier_gate_m, FREE_FIT_GATE_M)
        self._beam_gate = BeamGate(m, s.stuck_cycles, gate_m, self.counts)
        self._fitter = WallFitter(
            self.mounts, s.sigma_range_m, s.max_incidence_deg, s.outlier_gate_m
        )
        self._cycles = LidarCycles(m, s.lidar_stale_s, self.counts)

    # --- inputs -----------------------------------------------------------------------

    def on_attitude(self, sample: AttitudeSample) -> None:
        if self._heading.on_attitude(sample):
            self.counts["heading_resets"] += 1
        self._levelled = None

    def on_accel(self, sample: AccelSample) -> None:
        """The autopilot's accelerometer (specific force, body FRD) as the vehicle's
        acceleration in world NED (gravity added back), rotated by the latest attitude with
        the heading the estimator believes; ignored before any attitude."""
        attitude = self.attitude
        if attitude is None:
            return
        self.fusion.on_accel(
            sample.t,
            body_to_ned(
                sample.specific_force_frd,
                attitude.roll_rad,
                attitude.pitch_rad,
                self._heading.best(),
            ),
        )

    def on_uwb(self, fix: UwbFix) -> None:
        """A tag position (world NED): moved to the body origin, then fused."""
        self.on_uwb_levelled(fix.t, fix.position_ned, self._frame().to_levelled(self.tag_offset))

    def on_lidar(self, sample: LidarSample) -> None:
        self.on_range(sample.t, sample.index, sample.range_m if sample.valid else math.nan)

    # --- the batch replay's entries (sensors/estimator_batch.py) ----------------------
    # The online inputs without their sample objects, with what does not depend on the
    # estimator's state (the tag offset, a whole cycle's beams and fit) computed in advance.

    @property
    def attitude(self) -> AttitudeSample | None:
        """The latest attitude sample, None before any."""
        return self._heading.attitude

    @property
    def levelled_fit(self) -> bool:
        """Whether the wall is fitted as vertical in the levelled frame (else the free fit)."""
        return self._levelled_fit

    def on_uwb_levelled(self, t: float, position_ned, tag_levelled) -> None:
        """on_uwb with the tag offset in the levelled frame of the current attitude (m)."""
        if not self.fusion.on_uwb(t, body_origin(position_ned, tag_levelled, self._heading.best())):
            self.counts["uwb_gated"] += 1
        self._sources.uwb_t = t

    def on_range(self, t: float, index: int, range_m: float) -> None:
        """on_lidar without the sample object: range_m NaN (or inf, <= 0) when invalid."""
        for cycle_t, d in self._cycles.add(t, index, range_m):
            self._fit_samples(cycle_t, d)

    def on_cycle(self, t: float, d: list[float], invalid: int, beams, fit_of=None) -> None:
        """A sample of every sensor at t, as on_range would take them one by one in sensor
        order, with what the cycle needs computed in advance: the ranges d (m, NaN for the
        invalid, a list on_cycle may change), how many are invalid, their beams (as _beams
        gives them) and fit_of(d), their fit (as _fit_of gives it; None: fitted here)."""
        if not self._cycles.take_whole(t, invalid):
            for i, r in enumerate(d):  # not one cycle: the general path
                self.on_range(t, i, r)
            return
        self._fit_cycle(t, d, beams, fit_of or self._fit_of)

    # --- the LIDAR cycle --------------------------------------------------------------

    def _frame(self) -> wallfit.Levelled:
        """The mounts in the levelled frame of the latest attitude, once per attitude sample."""
        levelled = self._levelled
        if levelled is None:
            a = self.attitude
            roll, pitch = (0.0, 0.0) if a is None else (a.roll_rad, a.pitch_rad)
            levelled = self._levelled = self.mounts.levelled(roll, pitch)
        return levelled

    def _beams(self, d: list[float]) -> list:
        """Each beam's hit point and direction in the levelled frame (x, y, ax, ay)."""
        return wallfit.levelled_beams(self._frame().horizontal, d)

    def _along(self, t: float) -> tuple[float, float] | None:
        """The body origin along the wall (m, wall frame) and its 3-sigma (m), or None."""
        along = self.fusion.along_wall(t)
        return None if along is None else (along[0], 3.0 * math.sqrt(along[1]))

    def _off_survey(self, t: float, d: list[float], beams) -> list[int]:
        """Drop the beams whose hit point (UWB + IMU along-wall position, the beam's measured
        footprint) is off the surveyed wall or within 3 sigma of its ends; the dropped ones."""
        if not self._survey.surveyed:
            return []
        along = self._along(t)
        if along is None:
            return []
        off = self._survey.off_survey(d, beams, along, self._heading.best())
        self.counts["lidar_off_survey"] += len(off)
        return off

    def _footprints(self, distance: float) -> list[float]:
        """Each beam's footprint on a wall at distance (m, the filtered normal), along the wall
        from the body origin (m); NaN for a beam that does not meet it."""
        normal, heading = self._heading.levelled_normal(), self._heading.best()
        return self._survey.footprints(distance, normal, self._frame().horizontal, heading)

    def _side(self, dropped: list[int], predicted) -> int:
        """+1 / -1 when the dropped beams' footprints lie right / left of the body origin."""
        if predicted is None:
            return 0
        return self._survey.side(dropped, self._footprints(predicted[0]))

    def along_limits(self, t: float) -> tuple[float, float]:
        """The body origin's along-wall range (m) that keeps every beam's footprint on the
        wall at its current distance wall_edge_margin_m + 3 sigma (along) inside the surveyed
        ends; (-inf, inf) without a survey, the wall or the along-wall position."""
        located, along = self.fusion.wall_distance(t), self._along(t)
        if not self._survey.surveyed or located is None or along is None:
            return -math.inf, math.inf
        return self._survey.along_limits(self._footprints(located[0]), along[1])

    def _fit(self, d: list[float], beams, predicted, fit_of):
        """The believable fit of d (wallfit.LineFit or PlaneFit), None without one; fit_of(d):
        the fit of d (see _fit_cycle)."""

        def expected():
            if predicted is None:
                return None
            return predicted_ranges(d, beams, predicted[0], self._heading.levelled_normal())

        return self._fitter.refit(d, fit_of(d), self._fit_of, expected)

    def _fit_of(self, d: list[float]):
        """The chosen fit of one cycle's ranges at the current attitude."""
        if self._levelled_fit:
            return wallfit.fit_line(self._frame().horizontal, d)
        return wallfit.fit_free(self.mounts, d)

    def _fit_samples(self, t: float, d: list[float]) -> None:
        """Fit a cycle LidarCycles made of the samples (a sensor that did not report: NaN)."""
        self._fit_cycle(t, d, self._beams(d), self._fit_of)

    def _fit_cycle(self, t: float, d: list[float], beams, fit_of) -> None:
        """Fit one cycle's ranges d (m, NaN invalid) at t (s), with their beams (_beams) and
        fit_of(d), their fit (_fit_of, or the batch replay's computed in advance): used unless
        a reading is dropped, when the cycle refits with _fit_of."""
        dropped = self._beam_gate.drop_stuck(d)
        predicted = self.fusion.wall_distance(t)
        off = self._off_survey(t, d, beams)
        # After the LIDARs fell silent with the wall in view and nothing else (no UWB fix) to
        # carry the prediction, the first cycle back fits as at the start; after cycles
        # without a fit (another surface), or with the UWB heard since, the prediction rules.
        resumed = self._track.resumed(t, self._sources.uwb_t)
        gated = (
            []
            if resumed
            else self._beam_gate.gate(d, beams, self._heading.levelled_normal(), predicted)
        )
        self._edge_side = 0
        if off or gated:
            if not any(r == r for r in d):  # every beam left the wall: none to fit
                self._publish(t, None, d, WALL_JUMPED if gated else WALL_OFF_SURVEY)
                return
            self._edge_side = self._side(off + gated, predicted)
            dropped = True
        fit = self._fit(d, beams, predicted, self._fit_of if dropped else fit_of)
        if fit is not None:
            levelled = isinstance(fit, wallfit.LineFit)
            yaw = fit.yaw if levelled else self._frame().yaw(fit.normal)
            self._heading.on_fit(t, yaw)
        if self._levelled_fit:
            fit = self._fitter.with_normal(d, beams, fit, self._heading.levelled_normal())
        self._publish(t, fit, d)

    def _publish(self, t: float, fit, d: list[float], reason: str = "") -> None:
        """Fuse the cycle's fit (None: the wall lost, for reason) and keep it."""
        if fit is None:
            self._track.lose(t, d, self.attitude, reason)
            return
        self.fusion.on_wall(t, fit.distance_m, self._fitter.variance(fit), fit.sigma_m)
        self._track.hold(t, fit, self.attitude)

    @property
    def heading_offset_rad(self) -> float:
        """The estimate's heading minus the autopilot's (rad): what the LIDAR wall fit has
        learnt of the autopilot's heading error. A yaw in the estimate's frame minus this is
        the same heading in the autopilot's frame, the one its yaw setpoint is held in."""
        return self._heading.offset_rad

    @property
    def wall_estimate(self) -> WallEstimate | None:
        """The wall from the latest LIDAR cycle, built when asked for (a cycle needs none)."""
        track = self._track
        if isinstance(track.latest, tuple):
            track.latest = wall_estimate_of(
                *track.latest, self.mounts, self.tool_tip, self.tool_axis
            )
        return track.latest

    # --- output -----------------------------------------------------------------------

    def healthy(self, t: float) -> bool:
        """Every source the chosen fusion relies on has reported within its stale time."""
        return self._sources.healthy(t, self.attitude, self._track)

    def position_measured(self, t: float) -> bool:
        """The world position's fix is fresh: the UWB's (the LIDARs' without a UWB)."""
        return self._sources.position_measured(t, self._track)

    def wall_status(self, t: float) -> tuple[bool, str]:
        """Whether the LIDARs hold the wall at t (s), and if not why (a WALL_* reason): lost
        after wall_lost_cycles cycles in a row without a fit, or no fit for lidar_stale_s."""
        return self._track.status(t)

    def estimate(self, t: float) -> NwpsEstimate:
        """The fused estimate at time t (s); NaN where nothing is known yet."""
        fused = self.fusion.fused(t)
        if fused is None:
            nan3 = (math.nan,) * 3
            position, velocity, covariance, distance = nan3, nan3, (nan3,) * 3, math.nan
        else:
            position, velocity, covariance, distance, _ = fused
        heading, wall_yaw = self._heading.now()
        wall_valid, wall_reason = self.wall_status(t)
        along = self.fusion.along_wall(t)
        return NwpsEstimate(
            t=t,
            wall_distance_m=distance,
            wall_yaw_rad=wall_yaw,
            sigma_m=self._track.sigma_m,
            position_ned=position,
            velocity_ned=velocity,
            covariance_ned=covariance,
            yaw_rad=heading,
            healthy=fused is not None and self.healthy(t),
            reset_counter=self.fusion.resets,
            lidars_used=self._track.lidars_used,
            source=self.fusion.name,
            wall_valid=wall_valid,
            wall_reason=wall_reason,
            along_wall_m=math.nan if along is None else along[0],
            along_limits_m=self.along_limits(t),
            edge_side=self._edge_side if wall_valid else 0,
            position_measured=self.position_measured(t),
        )

    def replay_row(self, t: float) -> tuple:
        """estimate(t) as the batch replay's OUTPUT_COLUMNS (sensors/estimator_batch.py),
        without the fields it leaves out (velocity, covariance): a third of the cost."""
        located = self.fusion.position(t)
        position, distance = ((math.nan,) * 3, math.nan) if located is None else located
        wall_yaw = self._heading.now()[1]
        healthy = located is not None and self.healthy(t)
        wall_valid = self.wall_status(t)[0]
        return (t, distance, wall_yaw, self._track.sigma_m, *position, healthy, wall_valid)
