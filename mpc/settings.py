"""The [mpc] section of the configuration: horizon, constraints, weights, solver, fallback."""

from __future__ import annotations

from dataclasses import dataclass

from sensors.config import Config, ConfigError, Section

SOLVERS = ("daqp", "qpoases", "osqp", "proxqp", "highs", "qrqp")


@dataclass(frozen=True)
class MpcSettings:
    """Controller settings (SI units). Distances are along the wall normal."""

    rate_hz: float = 50.0  # control tick: step() is called at this rate
    stage_dt_s: float = 0.04  # prediction interval
    horizon_stages: int = 25  # stage_dt_s * horizon_stages = horizon (s)
    move_blocks: int = 10  # distinct commands over the horizon (move blocking)
    clearance_m: float = 0.15  # tool tip to wall, outside the contact sub-mode
    contact_speed_mps: float = 0.1  # max approach speed of the tool at the wall (contact)
    approach_gain_per_s: float = 1.0  # approach speed allowed per metre of remaining gap
    max_speed_mps: float = 1.0  # horizontal speed limit
    weight_distance: float = 40.0  # per m^2, hold mode
    weight_velocity: float = 8.0  # per (m/s)^2
    weight_force: float = 0.05  # per N^2, deviation from the steady-state forces
    weight_force_rate: float = 0.5  # per N^2, change between consecutive stages
    weight_terminal: float = 5.0  # multiplies the tracking weights at the last stage
    weight_slack: float = 1e4  # soft state constraints: linear and quadratic penalty
    observer_gain: float = 0.05  # disturbance observer, per tick (0..1)
    # The rates the MPC acts on are the autopilot's velocity less its slow bias, which the
    # NWPS velocity measures over these time constants (s; companion/core.py VelocityBlend).
    # Along the wall normal the NWPS's own (the LIDARs') is the better one: a short time.
    # Along the wall it rests on the UWB, noisier than the autopilot's IMU-smoothed one.
    rate_blend_normal_s: float = 0.5
    rate_blend_along_s: float = 2.0
    solver: str = "daqp"
    deadline_s: float = 0.01  # a later solution is discarded for the PD fallback
    fallback_kp_per_s2: float = 4.0  # PD fallback, acceleration per metre of error
    fallback_kd_per_s: float = 4.0  # PD fallback, acceleration per m/s of error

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


def read_settings(section: Section) -> MpcSettings:
    """Validate a [mpc] table; problems are appended to the section's list (keys named)."""
    d = MpcSettings()
    settings = MpcSettings(
        rate_hz=section.number("rate_hz", d.rate_hz, positive=True),
        stage_dt_s=section.number("stage_dt_s", d.stage_dt_s, positive=True),
        horizon_stages=section.integer("horizon_stages", d.horizon_stages, min=2),
        move_blocks=section.integer("move_blocks", d.move_blocks, min=1),
        clearance_m=section.number("clearance_m", d.clearance_m, min=0.0),
        contact_speed_mps=section.number("contact_speed_mps", d.contact_speed_mps, min=0.0),
        approach_gain_per_s=section.number(
            "approach_gain_per_s", d.approach_gain_per_s, positive=True
        ),
        max_speed_mps=section.number("max_speed_mps", d.max_speed_mps, positive=True),
        weight_distance=section.number("weight_distance", d.weight_distance, min=0.0),
        weight_velocity=section.number("weight_velocity", d.weight_velocity, min=0.0),
        weight_force=section.number("weight_force", d.weight_force, positive=True),
        weight_force_rate=section.number("weight_force_rate", d.weight_force_rate, min=0.0),
        weight_terminal=section.number("weight_terminal", d.weight_terminal, min=1.0),
        weight_slack=section.number("weight_slack", d.weight_slack, positive=True),
        observer_gain=section.number("observer_gain", d.observer_gain, min=0.0, max=1.0),
        rate_blend_normal_s=section.number(
            "rate_blend_normal_s", d.rate_blend_normal_s, positive=True
        ),
        rate_blend_along_s=section.number(
            "rate_blend_along_s", d.rate_blend_along_s, positive=True
        ),
        solver=section.string("solver", d.solver, choices=SOLVERS),
        deadline_s=section.number("deadline_s", d.deadline_s, positive=True),
        fallback_kp_per_s2=section.number("fallback_kp_per_s2", d.fallback_kp_per_s2, min=0.0),
        fallback_kd_per_s=section.number("fallback_kd_per_s", d.fallback_kd_per_s, min=0.0),
    )
    if settings.move_blocks > settings.horizon_stages:
        section.fail("move_blocks", f"expected at most horizon_stages, got {settings.move_blocks}")
    section.finish()
    return settings


def load_settings(config: Config) -> MpcSettings:
    """The [mpc] section of a loaded configuration (defaults where absent); ConfigError if bad."""
    problems: list[str] = []
    settings = read_settings(Section(config.extra.get("mpc", {}), "mpc", problems))
    if problems:
        raise ConfigError(config.source, problems)
    return settings
