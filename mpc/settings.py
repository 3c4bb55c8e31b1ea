"""The [mpc] section of the configuration: horizon, constraints, weights, solver, fallback."""

from __future__ import annotations

from dataclasses import dataclass

from sensors.config import Section, read_settings, setting

SOLVERS = ("daqp", "qpoases", "osqp", "proxqp", "highs", "qrqp")


@dataclass(frozen=True)
class MpcSettings:
    """Controller settings (SI units). Distances are along the wall normal."""

    rate_hz: float = setting(
        50.0, unit="Hz", positive=True, help="control tick: step() is called at this rate"
    )
    stage_dt_s: float = setting(0.04, unit="s", positive=True, help="prediction interval")
    horizon_stages: int = setting(25, min=2, help="stage_dt_s * horizon_stages = horizon (s)")
    move_blocks: int = setting(
        10, min=1, help="distinct commands over the horizon (move blocking), <= horizon_stages"
    )
    clearance_m: float = setting(
        0.15, unit="m", min=0.0, help="tool tip to wall (not in contact); the modes' clearance too"
    )
    contact_speed_mps: float = setting(
        0.1, unit="m/s", min=0.0, help="max approach speed of the tool at the wall (contact)"
    )
    approach_gain_per_s: float = setting(
        1.0, unit="1/s", positive=True, help="approach speed allowed per metre of remaining gap"
    )
    max_speed_mps: float = setting(1.0, unit="m/s", positive=True, help="horizontal speed limit")
    weight_distance: float = setting(40.0, unit="1/m^2", min=0.0, help="hold mode")
    weight_velocity: float = setting(8.0, unit="1/(m/s)^2", min=0.0)
    weight_force: float = setting(
        0.05, unit="1/N^2", positive=True, help="deviation from the steady-state forces"
    )
    weight_force_rate: float = setting(
        0.5, unit="1/N^2", min=0.0, help="change between consecutive stages"
    )
    weight_terminal: float = setting(
        5.0, min=1.0, help="multiplies the tracking weights at the last stage"
    )
    weight_slack: float = setting(
        1e4, positive=True, help="soft state constraints: linear and quadratic penalty"
    )
    observer_gain: float = setting(0.05, min=0.0, max=1.0, help="disturbance observer, per tick")
    # The rates the MPC acts on are the autopilot's velocity less its slow bias, which the
    # NWPS velocity measures over these time constants (s; companion/core.py VelocityBlend).
    # Along the wall normal the NWPS's own (the LIDARs') is the better one: a short time.
    # Along the wall it rests on the UWB, noisier than the autopilot's IMU-smoothed one.
    rate_blend_normal_s: float = setting(
        0.5, unit="s", positive=True, help="the NWPS velocity's time constant along the normal"
    )
    rate_blend_along_s: float = setting(
        2.0, unit="s", positive=True, help="the NWPS velocity's time constant along the wall"
    )
    solver: str = setting("daqp", choices=SOLVERS, help="the QP solver")
    deadline_s: float = setting(
        0.01, unit="s", positive=True, help="a later solution is discarded for the PD fallback"
    )
    fallback_kp_per_s2: float = setting(
        4.0, unit="1/s^2", min=0.0, help="PD fallback, acceleration per metre of error"
    )
    fallback_kd_per_s: float = setting(
        4.0, unit="1/s", min=0.0, help="PD fallback, acceleration per m/s of error"
    )

    @property
    def tick_s(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def horizon_s(self) -> float:
        return self.stage_dt_s * self.horizon_stages

    @property
    def input_blocks(self) -> tuple[int, ...]:
        """Stages each command is held for: half the moves one stage each, the others one
        stage plus a share of the rest of the horizon growing in proportion 1, 2, 3, ..."""
        singles = self.move_blocks - self.move_blocks // 2
        coarse = self.move_blocks - singles
        extra = self.horizon_stages - self.move_blocks
        if coarse == 0:
            return (1,) * (singles - 1) + (1 + extra,)
        total = coarse * (coarse + 1) // 2
        cumulative = [round(extra * i * (i + 1) / 2 / total) for i in range(coarse + 1)]
        growth = [b - a for a, b in zip(cumulative, cumulative[1:], strict=False)]
        return (1,) * singles + tuple(1 + g for g in growth)


def read_mpc_settings(section: Section) -> MpcSettings:
    """Validate a [mpc] table; problems are appended to the section's list (keys named)."""
    settings = read_settings(section, MpcSettings)
    if settings.move_blocks > settings.horizon_stages:
        section.fail("move_blocks", f"expected at most horizon_stages, got {settings.move_blocks}")
    section.finish()
    return settings
