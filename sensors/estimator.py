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

The batch replay of logs (thousands of rows at once) is sensors/estimator_batch.py.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass

from sensors import wallfit
from sensors.config import Config, Section, read_settings, setting
from sensors.estimate import NwpsEstimate, WallEstimate
from sensors.fusion import CHI2_3DOF_999, FUSIONS, WallPose, make_fusion
from sensors.geometry import GRAVITY_MPS2, wrap_angle
from sensors.readings import AccelSample, AttitudeSample, LidarSample, UwbFix

FITS = ("levelled", "free")
# The free fit's distance under-reads (D = d cos(tilt) with a noisy tilt: up to 9 cm in the
# bench's approaches), and the prediction gate measures the beams against it: with the free
# fit the gate is at least the 0.25 m it was before the wall edges' 0.10 m.
FREE_FIT_GATE_M = 0.25
# Why the wall is lost (NwpsEstimate.wall_reason).
WALL_JUMPED = "ranges off the predicted wall"  # every beam: another surface, or none
WALL_OFF_SURVEY = "beams off the surveyed wall"
WALL_INCONSISTENT = "inconsistent ranges"
WALL_NO_RANGES = "no valid ranges"
WALL_STALE = "no wall fit"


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


# A yaw change between two attitude samples faster than this is the autopilot resetting its
# heading estimate, not a turn: the real PX4 SIH's EKF2 jumped 0.89 rad in one sample on the
# ground ("heading estimate not stable"), and the LIDAR fit, predicted on the old heading,
# was gated out for the rest of the flight.
HEADING_RESET_RATE_RAD_S = 10.0
HEADING_RESET_MIN_RAD = 0.1


def _heading_reset(previous: AttitudeSample, sample: AttitudeSample) -> bool:
    jump = abs(wrap_angle(sample.yaw_rad - previous.yaw_rad))
    return jump > max(HEADING_RESET_MIN_RAD, HEADING_RESET_RATE_RAD_S * (sample.t - previous.t))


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
        self.fusion = make_fusion(
            s.fusion,
            self.wall,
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
        self._levelled_fit = s.fit == "levelled"
        self._gate_m = (
            s.outlier_gate_m if self._levelled_fit else max(s.outlier_gate_m, FREE_FIT_GATE_M)
        )
        # The sources healthy() requires: the levelled fit needs the attitude, and the fusion
        # the LIDAR, the UWB or both.
        self._needs_attitude = s.fusion != "uwb" and self._levelled_fit
        self._needs_lidar, self._needs_uwb = s.fusion != "uwb", s.fusion != "lidar"
        self._wall_heading = self.wall.heading_rad
        self._wall_normal = self.wall.normal_ned[:2]
        self._max_incidence_rad = math.radians(s.max_incidence_deg)
        self._min_facing = math.cos(self._max_incidence_rad)
        self._m = m = len(self.mounts.positions)
        self._pending: dict[int, float] = {}  # sensor -> range (NaN when invalid)
        self._pending_t = -math.inf
        self._heard = [-math.inf] * m  # last sample of each sensor, valid or not
        # The first LIDAR sample, or the first after every sensor fell silent: for a stale time
        # from then every sensor counts as alive, so the first cycle waits for all of them.
        self._first_t = -math.inf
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
        self._without_fit = 0  # LIDAR cycles in a row without a fit
        self._lost_reason = WALL_STALE
        self._edge_side = 0
        # Each beam's error (m) while it sees another surface than the wall, NaN on the wall.
        self._other = [math.nan] * m
        lo, hi = s.wall_extent_m
        self._surveyed = math.isfinite(lo) or math.isfinite(hi)
        self.counts = {
            "lidar_invalid": 0,
            "lidar_stuck": 0,
            "lidar_gated": 0,
            "lidar_off_survey": 0,
            "uwb_gated": 0,
            "heading_resets": 0,
        }

    # --- inputs -----------------------------------------------------------------------

    def on_attitude(self, sample: AttitudeSample) -> None:
        previous = self._attitude
        if previous is None:  # keep the heading learnt so far (against a yaw of 0)
            self._heading_offset = wrap_angle(self._heading_offset - sample.yaw_rad)
        elif _heading_reset(previous, sample):  # the world heading stays where it was
            jump = wrap_angle(sample.yaw_rad - previous.yaw_rad)
            self._heading_offset = wrap_angle(self._heading_offset - jump)
            self.counts["heading_resets"] += 1
        self._attitude = sample
        self._levelled = None

    def on_accel(self, sample: AccelSample) -> None:
        """The autopilot's accelerometer (specific force, body FRD) as the vehicle's
        acceleration in world NED (gravity added back), rotated by the latest attitude with
        the heading the estimator believes; ignored before any attitude."""
        attitude = self._attitude
        if attitude is None:
            return
        self.fusion.on_accel(
            sample.t,
            body_to_ned(
                sample.specific_force_frd, attitude.roll_rad, attitude.pitch_rad, self._heading()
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
        return self._attitude

    @property
    def levelled_fit(self) -> bool:
        """Whether the wall is fitted as vertical in the levelled frame (else the free fit)."""
        return self._levelled_fit

    def on_uwb_levelled(self, t: float, position_ned, tag_levelled) -> None:
        """on_uwb with the tag offset in the levelled frame of the current attitude (m)."""
        x, y, z = tag_levelled
        heading = self._heading()
        cy, sy = math.cos(heading), math.sin(heading)
        n, e, d = position_ned
        origin = (float(n) - (cy * x - sy * y), float(e) - (sy * x + cy * y), float(d) - z)
        if not self.fusion.on_uwb(t, origin):
            self.counts["uwb_gated"] += 1
        self._uwb_t = t

    def on_range(self, t: float, index: int, range_m: float) -> None:
        """on_lidar without the sample object: range_m NaN (or inf, <= 0) when invalid."""
        if not 0 <= index < self._m:
            return
        pending = self._pending
        if index in pending:
            self._fit_pending()
        pending[index] = range_m
        if t > self._pending_t:
            self._pending_t = t
        if max(self._heard) < t - self.settings.lidar_stale_s:  # a (re)start: see _first_t
            self._first_t = t
        self._heard[index] = t
        if len(pending) == self._m:
            self._fit_pending()
            return
        # Before the first stale time every sensor counts as alive; later, a silent one does
        # not hold the cycle back.
        since = t - self.settings.lidar_stale_s
        if self._first_t >= since:
            return
        for i, heard in enumerate(self._heard):
            if heard >= since and i not in pending:
                return
        self._fit_pending()

    def on_cycle(self, t: float, d: list[float], invalid: int, beams, fit_of=None) -> None:
        """A sample of every sensor at t, as on_range would take them one by one in sensor
        order, with what the cycle needs computed in advance: the ranges d (m, NaN for the
        invalid, a list on_cycle may change), how many are invalid, their beams (as _beams
        gives them) and fit_of(d), their fit (as _fit_of gives it; None: fitted here)."""
        m = self._m
        # One cycle when every prefix of the samples would wait for the last sensor.
        since = t - self.settings.lidar_stale_s
        if max(self._heard) < since:
            self._first_t = t
        if self._pending or not (m == 1 or self._first_t >= since or self._heard[-1] >= since):
            for i, r in enumerate(d):  # not one cycle: the general path
                self.on_range(t, i, r)
            return
        self._heard = [t] * m
        if invalid:
            self.counts["lidar_invalid"] += invalid
        self._fit_cycle(t, d, beams, fit_of or self._fit_of)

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

    def _drop_stuck(self, d: list[float]) -> bool:
        """Drop the stuck readings from d; whether there were any."""
        previous, unchanged, limit = self._previous, self._unchanged, self.settings.stuck_cycles
        moved, same = False, []  # whether a valid reading changed; the valid unchanged ones
        for i, r in enumerate(d):
            if r != previous[i]:
                if r == r:  # valid
                    previous[i], unchanged[i], moved = r, 0, True
            else:
                same.append(i)
        if moved:
            for i in same:
                unchanged[i] += 1
        dropped = False
        if max(unchanged) >= limit:
            for i, count in enumerate(unchanged):
                if count >= limit:
                    if d[i] == d[i]:
                        self.counts["lidar_stuck"] += 1
                        dropped = True
                    d[i] = math.nan
        return dropped

    def _levelled_normal(self) -> tuple[float, float]:
        """The filtered wall normal in the levelled frame (x, y; a vertical wall has no z)."""
        n, e = self._wall_normal
        heading = self._heading()
        cy, sy = math.cos(heading), math.sin(heading)
        return cy * n + sy * e, cy * e - sy * n

    def _beams(self, d: list[float]) -> list:
        """Each beam's hit point and direction in the levelled frame (x, y, ax, ay)."""
        return wallfit.levelled_beams(self._frame().horizontal, d)

    def _gate(self, d: list[float], beams, normal, predicted) -> list[int]:
        """Drop every beam farther from its prediction than the gate (widened by the
        prediction's own 3-sigma uncertainty, large while only the UWB has spoken): a beam
        through an opening, past the wall's end, on a pillar or in a recess. Returns the
        dropped ones. predicted: the wall distance (m) and its variance (m^2), or None.

        Beam i's error |d_i - predicted range_i| is |n . p_i - D| / |n . a_i| (levelled)."""
        if predicted is None:
            return []
        distance, variance = predicted
        fixed = self._gate_m
        gate = fixed + 3 * math.sqrt(variance)
        c, s = normal
        other = self._other
        errors, on_wall = [math.nan] * self._m, [False] * self._m
        for i, ((x, y, ax, ay), r) in enumerate(zip(beams, d, strict=True)):
            if r == r:
                error = errors[i] = c * x + s * y - distance
                previous = other[i]
                if previous == previous and abs(error - previous) <= 2 * fixed:
                    continue  # no jump: still the other surface (unless the kept beams say)
                on_wall[i] = abs(error) <= gate * abs(c * ax + s * ay)
        kept = [e for e, on in zip(errors, on_wall, strict=True) if on]
        wall = statistics.median(kept) if kept else math.nan
        gated = []
        for i, error in enumerate(errors):
            if error == error:
                if on_wall[i] or abs(error - wall) <= fixed:
                    other[i] = math.nan
                else:
                    other[i] = error
                    gated.append(i)
                    d[i] = math.nan
        self.counts["lidar_gated"] += len(gated)
        return gated

    def _along(self, t: float) -> tuple[float, float] | None:
        """The body origin along the wall (m, wall frame) and its 3-sigma (m), or None."""
        along = self.fusion.along_wall(t)
        return None if along is None else (along[0], 3.0 * math.sqrt(along[1]))

    def _along_axis(self) -> tuple[float, float]:
        """(a, b) such that a x + b y is a levelled-frame offset (x, y) from the body origin
        (m) along the wall (wall frame y, + right facing it), at the current heading."""
        heading = self._heading()
        c, s = math.cos(heading), math.sin(heading)
        n, e = self._wall_normal
        return n * s - e * c, n * c + e * s

    def _off_survey(self, t: float, d: list[float], beams) -> list[int]:
        """Drop the beams whose hit point (UWB + IMU along-wall position, the beam's measured
        footprint) is off the surveyed wall or within 3 sigma of its ends; the dropped ones."""
        if not self._surveyed:
            return []
        along = self._along(t)
        if along is None:
            return []
        position, three_sigma = along
        lo, hi = self.settings.wall_extent_m
        a, b = self._along_axis()
        off = []
        for i, ((x, y, _, _), r) in enumerate(zip(beams, d, strict=True)):
            if r == r:
                foot = position + a * x + b * y
                if not lo + three_sigma <= foot <= hi - three_sigma:
                    off.append(i)
                    d[i] = math.nan
        self.counts["lidar_off_survey"] += len(off)
        return off

    def _footprints(self, distance: float) -> list[float]:
        """Each beam's footprint on a wall at distance (m, the filtered normal), along the wall
        from the body origin (m); NaN for a beam that does not meet it."""
        c, s = self._levelled_normal()
        a, b = self._along_axis()
        feet = []
        for sx, sy, ax, ay in self._frame().horizontal:
            facing = c * ax + s * ay
            r = (distance - c * sx - s * sy) / facing if facing > 0.0 else math.nan
            feet.append(a * (sx + r * ax) + b * (sy + r * ay) if r > 0.0 else math.nan)
        return feet

    def _side(self, dropped: list[int], predicted) -> int:
        """+1 / -1 when the dropped beams' footprints lie right / left of the body origin."""
        if predicted is None:
            return 0
        feet = self._footprints(predicted[0])
        offset = sum(feet[i] for i in dropped if feet[i] == feet[i])
        return int(offset > 0.0) - int(offset < 0.0)

    def along_limits(self, t: float) -> tuple[float, float]:
        """The body origin's along-wall range (m) that keeps every beam's footprint on the
        wall at its current distance wall_edge_margin_m + 3 sigma (along) inside the surveyed
        ends; (-inf, inf) without a survey, the wall or the along-wall position."""
        located, along = self.fusion.wall_distance(t), self._along(t)
        if not self._surveyed or located is None or along is None:
            return -math.inf, math.inf
        feet = [f for f in self._footprints(located[0]) if f == f]
        if not feet:
            return -math.inf, math.inf
        margin = self.settings.wall_edge_margin_m + along[1]
        lo, hi = self.settings.wall_extent_m
        return lo - min(feet) + margin, hi - max(feet) - margin

    def _predicted_ranges(self, d: list[float], beams, predicted) -> list[float] | None:
        """Each valid beam's expected range (m), NaN for the others (see _gate)."""
        if predicted is None:
            return None
        distance = predicted[0]
        c, s = self._levelled_normal()
        ranges = []
        for (x, y, ax, ay), r in zip(beams, d, strict=True):
            facing = c * ax + s * ay
            off = (c * x + s * y - distance) / facing if facing else math.inf
            ranges.append(r - off if r == r else math.nan)
        return ranges

    def _fit(self, d: list[float], beams, predicted, fit_of):
        """The believable fit of d (wallfit.LineFit or PlaneFit), None without one; fit_of(d):
        the fit of d (see _fit_cycle)."""
        fit = fit_of(d)
        if fit is not None and not self._believable(fit):
            expected = self._predicted_ranges(d, beams, predicted)
            fit = wallfit.reject_one(self._fit_of, d, self._believable, expected)
        return fit

    def _fit_of(self, d: list[float]):
        """The chosen fit of one cycle's ranges at the current attitude."""
        if self._levelled_fit:
            return wallfit.fit_line(self._frame().horizontal, d)
        return wallfit.fit_free(self.mounts, d)

    def _believable(self, fit) -> bool:
        if not wallfit.is_consistent(fit, self.settings.sigma_range_m):
            return False
        if isinstance(fit, wallfit.LineFit):
            return fit.facing >= self._min_facing
        return wallfit.faces_beams(fit, self.mounts.directions, self._max_incidence_rad)

    def _agreeing(self, offsets: list[float]) -> list[bool]:
        """Beams whose own wall offset (n . p_i, n known) is within the gate of the median:
        with the normal known, each beam measures D alone, and the median outvotes one bad."""
        valid = [o == o for o in offsets]
        if not any(valid):
            return valid
        median = statistics.median(o for o in offsets if o == o)
        gate = self.settings.outlier_gate_m
        return [o == o and abs(o - median) <= gate for o in offsets]

    def _with_normal(self, d: list[float], beams, fit) -> wallfit.LineFit | None:
        """The wall offset D with the filtered normal n (levelled): the mean of n . p_i over
        the fit's beams (or, without a fit, the agreeing ones); sigma as the paper's."""
        c, s = normal = self._levelled_normal()
        if fit is not None:  # its beams are valid ones
            used = fit.used
            known = wallfit.mean_offset(
                [c * x + s * y for (x, y, _, _), u in zip(beams, used, strict=True) if u]
            )
        else:
            offsets = [
                c * x + s * y if r == r else math.nan
                for (x, y, _, _), r in zip(beams, d, strict=True)
            ]
            used = tuple(self._agreeing(offsets))
            known = wallfit.mean_offset([o for o, u in zip(offsets, used, strict=True) if u])
        if known is None:
            return None
        distance, sigma = known
        return wallfit.LineFit(normal, distance, sigma, used, math.nan, 1)

    def _update_yaw(self, t: float, fit_yaw: float) -> None:
        autopilot = 0.0 if self._attitude is None else self._attitude.yaw_rad
        measured = wrap_angle(self._wall_heading - fit_yaw - autopilot)
        # A first-order filter, started as a running mean: the first fit replaces the
        # autopilot's heading, the first n fits weigh 1/n each until the time constant rules.
        self._yaw_fits += 1
        dt = t - self._yaw_t if math.isfinite(self._yaw_t) else 0.0
        alpha = max(dt / (self.settings.yaw_time_constant_s + dt), 1.0 / self._yaw_fits)
        self._heading_offset = wrap_angle(
            self._heading_offset + alpha * wrap_angle(measured - self._heading_offset)
        )
        self._yaw_t = t

    def _fit_pending(self) -> None:
        """Fit the samples since the last cycle (a sensor that did not report: NaN)."""
        d = [math.nan] * self._m
        for i, r in self._pending.items():
            if 0.0 < r < math.inf:
                d[i] = r
            else:
                self.counts["lidar_invalid"] += 1
        t = self._pending_t
        self._pending.clear()
        self._pending_t = -math.inf
        self._fit_cycle(t, d, self._beams(d), self._fit_of)

    def _fit_cycle(self, t: float, d: list[float], beams, fit_of) -> None:
        """Fit one cycle's ranges d (m, NaN invalid) at t (s), with their beams (_beams) and
        fit_of(d), their fit (_fit_of, or the batch replay's computed in advance): used unless
        a reading is dropped, when the cycle refits with _fit_of."""
        dropped = self._drop_stuck(d)
        predicted = self.fusion.wall_distance(t)
        off = self._off_survey(t, d, beams)
        # After the LIDARs fell silent with the wall in view and nothing else (no UWB fix) to
        # carry the prediction, the first cycle back fits as at the start; after cycles
        # without a fit (another surface), or with the UWB heard since, the prediction rules.
        resumed = (
            self._without_fit == 0
            and t - self._wall_t > self.settings.lidar_stale_s
            and self._uwb_t <= self._wall_t
        )
        gated = [] if resumed else self._gate(d, beams, self._levelled_normal(), predicted)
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
            self._update_yaw(t, fit.yaw if levelled else self._frame().yaw(fit.normal))
        if self._levelled_fit:
            fit = self._with_normal(d, beams, fit)
        self._publish(t, fit, d)

    def _publish(self, t: float, fit, d: list[float], reason: str = "") -> None:
        attitude = self._attitude
        if fit is None:
            if not reason:
                reason = WALL_INCONSISTENT if any(r == r for r in d) else WALL_NO_RANGES
            self._wall = (t, None, attitude, reason)
            self._wall_sigma, self._lidars_used = math.nan, (False,) * self._m
            self._without_fit += 1
            self._lost_reason = reason
            return
        self._without_fit = 0
        used = sum(fit.used)
        redundancy = used - fit.parameters
        spread = fit.sigma_m**2 / redundancy if redundancy > 0 else 0.0
        variance = max(self.settings.sigma_range_m**2, spread) / used
        self.fusion.on_wall(t, fit.distance_m, variance, fit.sigma_m)
        self._wall = (t, fit, attitude, "")
        self._wall_sigma, self._lidars_used = fit.sigma_m, fit.used
        self._wall_t = t

    @property
    def heading_offset_rad(self) -> float:
        """The estimate's heading minus the autopilot's (rad): what the LIDAR wall fit has
        learnt of the autopilot's heading error. A yaw in the estimate's frame minus this is
        the same heading in the autopilot's frame, the one its yaw setpoint is held in."""
        return self._heading_offset

    @property
    def wall_estimate(self) -> WallEstimate | None:
        """The wall from the latest LIDAR cycle, built when asked for (a cycle needs none)."""
        wall = self._wall
        if isinstance(wall, tuple):
            t, fit, attitude, reason = wall
            if fit is None:
                nan = math.nan
                used = (False,) * self._m
                wall = WallEstimate(t, nan, nan, (nan,) * 3, nan, nan, used, False, reason)
            else:
                a = attitude
                frame = self.mounts.levelled(
                    *((0.0, 0.0) if a is None else (a.roll_rad, a.pitch_rad))
                )
                if isinstance(fit, wallfit.LineFit):
                    normal = frame.to_body((*fit.normal, 0.0))
                    fit = wallfit.PlaneFit(normal, fit.distance_m, fit.sigma_m, fit.used, 1)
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
        if self._needs_attitude:
            attitude = self._attitude
            if attitude is None or not t - attitude.t <= s.attitude_stale_s:
                return False
        if self._needs_lidar and not t - self._wall_t <= s.lidar_stale_s:
            return False
        return not self._needs_uwb or t - self._uwb_t <= s.uwb_stale_s

    def position_measured(self, t: float) -> bool:
        """The world position's fix is fresh: the UWB's (the LIDARs' without a UWB)."""
        if self._needs_uwb:
            return t - self._uwb_t <= self.settings.uwb_stale_s
        return t - self._wall_t <= self.settings.lidar_stale_s

    def wall_status(self, t: float) -> tuple[bool, str]:
        """Whether the LIDARs hold the wall at t (s), and if not why (a WALL_* reason): lost
        after wall_lost_cycles cycles in a row without a fit, or no fit for lidar_stale_s."""
        if self._without_fit >= self.settings.wall_lost_cycles:
            return False, self._lost_reason
        if not t - self._wall_t <= self.settings.lidar_stale_s:
            return False, WALL_STALE
        return True, ""

    def _heading_now(self) -> tuple[float, float]:
        """The world heading and the relative yaw (rad), NaN before any attitude or fit."""
        if self._attitude is None and not math.isfinite(self._yaw_t):
            return math.nan, math.nan
        heading = wrap_angle(self._heading())
        return heading, wrap_angle(self._wall_heading - heading)

    def estimate(self, t: float) -> NwpsEstimate:
        """The fused estimate at time t (s); NaN where nothing is known yet."""
        fused = self.fusion.fused(t)
        if fused is None:
            nan3 = (math.nan,) * 3
            position, velocity, covariance, distance = nan3, nan3, (nan3,) * 3, math.nan
        else:
            position, velocity, covariance, distance, _ = fused
        heading, wall_yaw = self._heading_now()
        wall_valid, wall_reason = self.wall_status(t)
        along = self.fusion.along_wall(t)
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
        wall_yaw = self._heading_now()[1]
        healthy = located is not None and self.healthy(t)
        wall_valid = self.wall_status(t)[0]
        return (t, distance, wall_yaw, self._wall_sigma, *position, healthy, wall_valid)
