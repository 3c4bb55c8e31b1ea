"""The report of `nwps evaluate paper`: figures like the paper's, report.md, the headline table.

Figures are drawn on Agg canvases (no pyplot), as sim/plots.py does. Numbers come from the
campaign's results (the same as results.json); distances are shown in mm, angles in deg.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sim.campaigns.evaluate import (
    NWPS,
    PAPER,
    PAPER_NWPS,
    SENSITIVITY_VARIANTS,
    UWB,
    VARIANTS,
    Campaign,
    Plan,
    Series,
)
from sim.summary import read_csv

LABELS = {NWPS: "NWPS (kalman/levelled)", PAPER_NWPS: "paper's NWPS (fuzzy/free)", UWB: "UWB"}
COLOURS = {NWPS: "tab:blue", PAPER_NWPS: "tab:green", UWB: "tab:red"}
SHOWN = (UWB, PAPER_NWPS, NWPS)  # the estimators drawn in the paper-like figures


def _save(figure: Figure, path: Path) -> Path:
    FigureCanvasAgg(figure).print_png(str(path))
    return path


def _mm(value: float | None) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{1000 * value:.1f}"


def _ci_mm(interval: list[float] | None) -> str:
    return "" if not interval else f" [{_mm(interval[0])}, {_mm(interval[1])}]"


def _deg(value: float | None) -> str:
    return "n/a" if value is None or not math.isfinite(value) else f"{value:.2f}"


# --- figures -------------------------------------------------------------------------------


def fig_static(c: Campaign, out: Path) -> Path:
    """Fig. 4: the estimates (mean and std over every sample) against the true distance,
    and each estimator's mean error by distance."""
    figure = Figure(figsize=(11, 4.5), layout="constrained")
    left, right = figure.subplots(1, 2)
    rows = c.results["static"]["by_distance_m"]
    distances = np.array([float(d) for d in rows])
    left.plot(distances, distances, "k--", lw=1, label="truth")
    for k, v in enumerate(SHOWN):
        mean = [rows[d][v]["estimate_mean_m"] for d in rows]
        std = [rows[d][v]["estimate_std_m"] for d in rows]
        x = distances + 0.04 * (k - 1)
        left.errorbar(x, mean, yerr=std, fmt="o", capsize=3, color=COLOURS[v], label=LABELS[v])
    left.set(xlabel="true distance (m)", ylabel="estimated distance (m)")
    left.set_title(f"static tests, {c.plan.static_samples} samples per distance, seeds pooled")
    for v in VARIANTS:
        right.plot(distances, [1000 * rows[d][v]["mean"] for d in rows], "o-", label=v)
    right.set(xlabel="true distance (m)", ylabel="mean |error| (mm)", yscale="log")
    right.set_title("mean error by estimator")
    for axes in (left, right):
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize=8)
    return _save(figure, out / "fig4_static.png")


def _time_series(axes, series: Series, title: str) -> None:
    axes.plot(series.t, series.truth_m, "k", lw=2, label="truth (conveyor)")
    for v in SHOWN:
        axes.plot(series.t, series.estimates_m[v], lw=0.9, color=COLOURS[v], label=LABELS[v])
    axes.set(ylabel="distance to the wall (m)", title=title)
    axes.grid(True, alpha=0.3)
    axes.legend(fontsize=8)


def fig_approaches(c: Campaign, out: Path) -> list[Path]:
    """Figs. 5 and 6: the fastest approach, square and yawed, first seed and repeat."""
    speed = max(c.plan.speeds_mps)
    paths = []
    for number, yaw in zip((5, 6), c.plan.yaws_deg, strict=False):
        series = c.dynamic[(yaw, speed)][0][0]
        figure = Figure(figsize=(9, 4.5), layout="constrained")
        errors = figure.subplots(2, 1, sharex=True, height_ratios=(3, 1))
        _time_series(errors[0], series, f"approach at {speed:g} m/s, yawed {yaw:g} deg")
        for v in SHOWN:
            errors[1].plot(series.t, 1000 * series.errors(v), lw=0.8, color=COLOURS[v])
        errors[1].set(xlabel="time (s)", ylabel="error (mm)")
        errors[1].grid(True, alpha=0.3)
        name = "square" if yaw == 0 else f"{yaw:g}deg"
        paths.append(_save(figure, out / f"fig{number}_approach_{name}.png"))
    return paths


def fig_dynamic_boxes(c: Campaign, out: Path) -> Path:
    """Fig. 7: |error| by speed (both approaches, every repeat and seed), per estimator."""
    figure = Figure(figsize=(10, 4.5), layout="constrained")
    axes = figure.add_subplot()
    speeds = c.plan.speeds_mps
    width = 0.8 / len(SHOWN)
    for k, v in enumerate(SHOWN):
        data = []
        for speed in speeds:
            runs = [s for yaw in c.plan.yaws_deg for seed in c.dynamic[(yaw, speed)] for s in seed]
            data.append(1000 * np.abs(np.concatenate([s.errors(v) for s in runs])))
        positions = np.arange(len(speeds)) + (k - (len(SHOWN) - 1) / 2) * width
        boxes = axes.boxplot(
            data,
            positions=positions,
            widths=width * 0.9,
            patch_artist=True,
            flierprops={"markersize": 1.5, "alpha": 0.3},
            manage_ticks=False,
        )
        for patch in boxes["boxes"]:
            patch.set_facecolor(COLOURS[v])
            patch.set_alpha(0.6)
        axes.plot([], [], "s", color=COLOURS[v], label=LABELS[v])
    axes.set_xticks(range(len(speeds)), [f"{v:g}" for v in speeds])
    axes.set(xlabel="speed (m/s)", ylabel="|error| (mm)", yscale="log", ylim=(0.1, None))
    axes.set_title("dynamic tests: wall-distance error against the conveyor truth")
    axes.grid(True, alpha=0.3, axis="y")
    axes.legend(fontsize=8)
    return _save(figure, out / "fig7_dynamic_errors.png")


def fig_traverse(c: Campaign, out: Path) -> Path:
    """5.4: pitch over time with the thrusters and by tilting; the tool's displacement."""
    figure = Figure(figsize=(10, 6), layout="constrained")
    pitch_axes, tool_axes = figure.subplots(2, 1, sharex=True)
    arm = PAPER["tool_arm_m"]
    for name, colour in (("thrusters", "tab:blue"), ("tilt", "tab:orange")):
        columns = c.traverses[name]
        label = "thrusters (manual horizontal)" if name == "thrusters" else "tilting (manual)"
        pitch = np.abs(columns["pitch_deg"])
        pitch_axes.plot(columns["t"], pitch, color=colour, label=label)
        tool = 1000 * arm * np.sin(np.radians(pitch))
        tool_axes.plot(columns["t"], tool, color=colour, label=label)
    for value, text in ((1.0, "paper: 1 deg"), (6.0, "paper: 6 deg"), (8.0, "paper: 8 deg")):
        pitch_axes.axhline(value, ls=":", color="grey")
        pitch_axes.text(0.2, value + 0.2, text, fontsize=8, color="grey")
    for value in (PAPER["tool_displacement_steady_m"], PAPER["tool_displacement_start_m"]):
        tool_axes.axhline(1000 * value, ls=":", color="grey")
        tool_axes.text(0.2, 1000 * value + 2, f"paper: {1000 * value:.0f} mm", fontsize=8)
    pitch_axes.set(ylabel="|pitch| (deg)", title="outdoor traverse, out and back")
    tool_axes.set(xlabel="time (s)", ylabel=f"tool displacement at {arm} m (mm)")
    for axes in (pitch_axes, tool_axes):
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize=8)
    return _save(figure, out / "traverse_pitch.png")


def _sitl_distance(run_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Truth, UWB and the companion's NWPS on the scenario's clock (the companion's ticks
    mapped through the monotonic clock both logs carry)."""
    truth = read_csv(run_dir / "truth.csv")
    ticks = read_csv(run_dir / "companion" / "ticks.csv")
    t, tick_t = truth["t"], np.interp(ticks["t"], truth["t_mono"], truth["t"])
    run, ticking = t >= 0, tick_t >= 0  # t < 0: waiting for the companion
    return {
        "truth": (t[run], truth["wall_distance_m"][run]),
        UWB: (t[run], truth["uwb_wall_distance_m"][run]),
        NWPS: (tick_t[ticking], ticks["wall_distance_m"][ticking]),
    }


def fig_final(c: Campaign, out: Path) -> Path:
    """Fig. 9: distance to the wall in the final test, NWPS and UWB against the truth."""
    panels = []
    if c.sitl_dir is not None:
        panels.append(("SITL: the real companion, real time", _sitl_distance(c.sitl_dir)))
    s = c.final_series
    simtime = {"truth": (s.t, s.truth_m)} | {v: (s.t, s.estimates_m[v]) for v in SHOWN}
    panels.append(("the companion's core in simulated time, estimators replayed", simtime))
    figure = Figure(figsize=(10, 4 * len(panels)), layout="constrained")
    for axes, (title, lines) in zip(
        np.atleast_1d(figure.subplots(len(panels), 1)), panels, strict=True
    ):
        for name, (t, values) in lines.items():
            style = (
                {"color": "k", "lw": 2} if name == "truth" else {"color": COLOURS[name], "lw": 0.9}
            )
            axes.plot(t, values, label=LABELS.get(name, name), **style)
        axes.set(xlabel="time (s)", ylabel="distance to the wall (m)", title=f"final test: {title}")
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize=8)
    return _save(figure, out / "fig9_final.png")


def fig_sensitivity(c: Campaign, out: Path) -> Path:
    """Error against the LIDAR noise and the UWB multipath scale; hold error against the
    wall-effect scale."""
    sens = c.results["sensitivity"]
    figure = Figure(figsize=(13, 4), layout="constrained")
    lidar, uwb, wall = figure.subplots(1, 3)
    for axes, name, title in (
        (lidar, "lidar_sigma", "LIDAR noise"),
        (uwb, "uwb_multipath", "UWB multipath bias"),
    ):
        factors = sorted(sens[name], key=lambda k: float(k[1:]))
        x = [float(f[1:]) for f in factors]
        for v in SENSITIVITY_VARIANTS:
            axes.plot(
                x, [1000 * sens[name][f]["approach"][v]["p95"] for f in factors], "o-", label=v
            )
        axes.set(xlabel=f"{title} (x default)", ylabel="approach p95 |error| (mm)", yscale="log")
        axes.set_title(f"sensitivity to the {title}")
    factors = sorted(sens["wall_effect"], key=lambda k: float(k[1:]))
    x = [float(f[1:]) for f in factors]
    for key, label in (("hold_error_mean_m", "mean"), ("hold_error_max_m", "max |.|")):
        wall.plot(x, [1000 * sens["wall_effect"][f][key] for f in factors], "o-", label=label)
    wall.set(xlabel="wall effect (x default)", ylabel="hold error, truth - setpoint (mm)")
    wall.set_title("final-test hold vs the wall effect (simulated time)")
    for axes in (lidar, uwb, wall):
        axes.grid(True, alpha=0.3)
        axes.legend(fontsize=8)
    return _save(figure, out / "sensitivity.png")


# --- tables --------------------------------------------------------------------------------


def _stat_cells(s: dict) -> str:
    return f"{_mm(s['mean'])}{_ci_mm(s.get('mean_ci95'))} | {_mm(s['p95'])} | {_mm(s['max'])}"


def estimator_table(per_estimator: dict) -> str:
    lines = ["| estimator | mean [95 % CI] (mm) | p95 (mm) | max (mm) |", "|---|---|---|---|"]
    lines += [f"| {v} | {_stat_cells(s)} |" for v, s in per_estimator.items()]
    return "\n".join(lines)


def static_table(results: dict) -> str:
    rows = results["static"]["by_distance_m"]
    lines = ["| D (m) | " + " | ".join(VARIANTS) + " |", "|---" * (len(VARIANTS) + 1) + "|"]
    for d, row in rows.items():
        lines.append(f"| {d} | " + " | ".join(_mm(row[v]["mean"]) for v in VARIANTS) + " |")
    return "\n".join(lines)


def by_speed_table(results: dict) -> str:
    rows = results["dynamic"]["by_speed_mps"]
    lines = ["| speed (m/s) | " + " | ".join(VARIANTS) + " |", "|---" * (len(VARIANTS) + 1) + "|"]
    for speed, row in rows.items():
        cells = [f"{_mm(row[v]['mean'])} / {_mm(row[v]['p95'])}" for v in VARIANTS]
        lines.append(f"| {speed} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def traverse_table(results: dict) -> str:
    head = "| run | leg | speed (m/s) | pitch start (deg) | pitch steady (deg) |"
    head += " tool at 0.85 m start / steady (mm) | tool tip vertical excursion (mm) |"
    lines = [head, "|---|---|---|---|---|---|---|"]
    for name in ("thrusters", "tilt"):
        legs = results["traverse"][name]["monte_carlo"]["legs"]
        for k, leg in enumerate(legs):

            def cell(key, scale=1.0, leg=leg):
                ci, digits = leg[key]["ci95"], 1 if scale == 1000 else 2
                text = f"{scale * leg[key]['mean']:.{digits}f}"
                if not ci:
                    return text
                return f"{text} [{scale * ci[0]:.{digits}f}, {scale * ci[1]:.{digits}f}]"

            lines.append(
                f"| {name} | {'out' if k == 0 else 'back'} | {cell('speed_mps')} | "
                f"{cell('pitch_peak_deg')} | {cell('pitch_steady_deg')} | "
                f"{cell('tool_displacement_peak_m', 1000)} / "
                f"{cell('tool_displacement_steady_m', 1000)} | "
                f"{cell('tool_vertical_excursion_m', 1000)} |"
            )
    return "\n".join(lines)


def sensitivity_table(results: dict) -> str:
    sens = results["sensitivity"]
    lines = ["| parameter | scale | " + " | ".join(SENSITIVITY_VARIANTS) + " |"]
    lines.append("|---|---" + "|---" * len(SENSITIVITY_VARIANTS) + "|")
    for name in ("lidar_sigma", "uwb_multipath"):
        for f in sorted(sens[name], key=lambda k: float(k[1:])):
            cell = sens[name][f]
            values = [
                f"{_mm(cell['static'][v]['mean'])} / {_mm(cell['approach'][v]['p95'])}"
                for v in SENSITIVITY_VARIANTS
            ]
            lines.append(f"| {name} | {f} | " + " | ".join(values) + " |")
    return "\n".join(lines)


def wall_table(results: dict) -> str:
    lines = [
        "| wall effect | hold error mean (mm) | RMS (mm) | max (mm) | max tilt in hold (deg) |"
    ]
    lines.append("|---|---|---|---|---|")
    wall = results["sensitivity"]["wall_effect"]
    for f in sorted(wall, key=lambda k: float(k[1:])):
        w = wall[f]
        lines.append(
            f"| {f} | {_mm(w['hold_error_mean_m'])} | {_mm(w['hold_error_rms_m'])} | "
            f"{_mm(w['hold_error_max_m'])} | {_deg(w['max_tilt_hold_deg'])} |"
        )
    return "\n".join(lines)


def _final_figures(results: dict) -> dict:
    """The final test's headline numbers from its primary source (SITL or simulated time)."""
    final = results["final"]
    if final["sitl"] is not None:
        s = final["sitl"]
        return {
            "source": "SITL, real companion",
            "nwps": s["wall_distance_error_nwps_m"],
            "uwb": s["wall_distance_error_uwb_m"],
            "hold_m": s["hold_distance_m"],
            "hold_rms_m": s["hold_distance_error_m"]["rms"],
            "tool_m": s["min_tool_clearance_m"],
            "tilt_deg": s["max_tilt_deg"],
        }
    flight, estimators = final["simtime"]["flight"], final["simtime"]["estimators"]
    return {
        "source": "companion core, simulated time (no SITL)",
        "nwps": estimators[NWPS],
        "uwb": estimators[UWB],
        "hold_m": flight["hold_distance_m"],
        "hold_rms_m": flight["hold_error_rms_m"],
        "tool_m": flight["min_tool_gap_m"],
        "tilt_deg": flight["max_tilt_horizontal_deg"],
    }


def headline_table(results: dict, plan: Plan) -> str:
    """This project's numbers beside the paper's (markdown), for the README."""
    st = results["static"]["overall"]
    dy = results["dynamic"]["overall"]
    thr = results["traverse"]["thrusters"]["monte_carlo"]
    tilt = results["traverse"]["tilt"]["monte_carlo"]["legs"][0]
    thr_out = thr["legs"][0]
    fin = _final_figures(results)
    runs = len(plan.yaws_deg) * len(plan.speeds_mps) * plan.repeats
    rows = [
        ("Test (paper section)", "Paper", "This project (simulated)"),
        (
            "Static 1-3 m, UWB mean error (5.2.1)",
            "122 mm",
            f"{_mm(st[UWB]['mean'])} mm{_ci_mm(st[UWB]['mean_ci95'])}",
        ),
        (
            "Static 1-3 m, NWPS mean error (5.2.1)",
            "better than UWB (no number)",
            f"{_mm(st[NWPS]['mean'])} mm{_ci_mm(st[NWPS]['mean_ci95'])}; "
            f"paper's method {_mm(st[PAPER_NWPS]['mean'])} mm",
        ),
        (
            f"Dynamic, {runs} runs 0.2-0.5 m/s: mean / p95 error (5.2.2)",
            "UWB worse, spikes (Fig. 7)",
            f"NWPS {_mm(dy[NWPS]['mean'])} / {_mm(dy[NWPS]['p95'])} mm; "
            f"paper's method {_mm(dy[PAPER_NWPS]['mean'])} / {_mm(dy[PAPER_NWPS]['p95'])} mm; "
            f"UWB {_mm(dy[UWB]['mean'])} / {_mm(dy[UWB]['p95'])} mm",
        ),
        (
            "Traverse with thrusters: speed, pitch (5.4)",
            "2.87 m/s, 1 deg",
            f"{thr_out['speed_mps']['mean']:.2f} m/s, "
            f"max tilt {thr['max_tilt_deg']['mean']:.2f} deg",
        ),
        (
            "Traverse by tilting: pitch start / steady (5.4)",
            "8 / 6 deg",
            f"{tilt['pitch_peak_deg']['mean']:.1f} / {tilt['pitch_steady_deg']['mean']:.1f} deg "
            f"at {tilt['speed_mps']['mean']:.2f} m/s",
        ),
        (
            "Tool displacement at 0.85 m, start / steady (5.4)",
            "118 / 89 mm",
            f"{_mm(tilt['tool_displacement_peak_m']['mean'])} / "
            f"{_mm(tilt['tool_displacement_steady_m']['mean'])} mm (thrusters: "
            f"{_mm(thr_out['tool_displacement_peak_m']['mean'])} mm)",
        ),
        (
            "Final test: hold at 1 m, tool 0.2 m (5.6)",
            "held (Figs. 8-9)",
            f"held {fin['hold_m']:.3f} m, RMS error {_mm(fin['hold_rms_m'])} mm, closest tool gap "
            f"{_mm(fin['tool_m'])} mm, max tilt {_deg(fin['tilt_deg'])} deg ({fin['source']})",
        ),
        (
            "Final test: wall-distance error NWPS / UWB, mean (p95) (5.6)",
            "UWB spikes, under-reads near the wall",
            f"{_mm(fin['nwps']['mean'])} ({_mm(fin['nwps']['p95'])}) / "
            f"{_mm(fin['uwb']['mean'])} ({_mm(fin['uwb']['p95'])}) mm",
        ),
    ]
    lines = [f"| {a} | {b} | {c} |" for a, b, c in rows]
    lines.insert(1, "|---|---|---|")
    return "\n".join(lines)


# --- report.md -----------------------------------------------------------------------------


def write_report(c: Campaign, out: Path, meta: dict) -> Path:
    figures = {
        "static": fig_static(c, out),
        "approaches": fig_approaches(c, out),
        "boxes": fig_dynamic_boxes(c, out),
        "traverse": fig_traverse(c, out),
        "final": fig_final(c, out),
        "sensitivity": fig_sensitivity(c, out),
    }
    r, plan = c.results, c.plan
    final = r["final"]
    source = (
        "the real companion in real-time SITL (`nwps sim final_test`)"
        if final["sitl"] is not None
        else "the companion's core against the mock PX4 in simulated time (no SITL run)"
    )

    def image(path: Path) -> str:
        return f"![{path.stem}]({path.name})"

    text = f"""# Reproduction of Orjales et al. 2021, section 5

Command: `{meta["command"]}`, {meta["elapsed_s"]:.0f} s with {meta["jobs"]} processes.
Everything is simulated (sim/): the sensors of sim/physics/sensor_models.py, the vehicle and
wall aerodynamics of sim/physics/vehicle.py and sim/physics/aero.py, the truth known exactly.
Monte Carlo over {plan.seeds} seeds; 95 % confidence intervals (Student t over the per-seed
means) in brackets.
Estimators are named fusion/fit: **{NWPS}** is this project's NWPS (the default
configuration), **{PAPER_NWPS}** the paper's method (fuzzy fusion of the free 3-D fit),
**uwb** the UWB alone. Errors are |estimated - true| distance from the body origin to the
wall, at every LIDAR cycle (100 Hz) after the filter's first 0.2 s.

## Headline: this project beside the paper

{headline_table(r, plan)}

## 5.2.1 Static tests

{plan.static_samples} samples at each of {", ".join(f"{d:g}" for d in plan.distances_m)} m.

{image(figures["static"])}

Mean |error| (mm) by distance:

{static_table(r)}

Over all distances:

{estimator_table(r["static"]["overall"])}

## 5.2.2 Dynamic tests

The conveyor approach from 3 m to 1 m at {", ".join(f"{v:g}" for v in plan.speeds_mps)} m/s,
square to the wall and yawed {max(plan.yaws_deg):g} deg (the belt along the wall normal),
{plan.repeats} runs each on their own seeds, per Monte Carlo seed.

{image(figures["approaches"][0])}

{image(figures["approaches"][-1])}

{image(figures["boxes"])}

Mean / p95 |error| (mm) by speed:

{by_speed_table(r)}

Over all runs:

{estimator_table(r["dynamic"]["overall"])}

## 5.3-5.4 Horizontal movement: the outdoor traverse

Full stick out and back in Manual horizontal (the thrusters, level; the speed limits above
the drag-limited speed, so full stick is full thrust), then the same path at 2.87 / 2.8 m/s
in the autopilot's Position mode (tilting); light wind with gusts. Both flown by the
companion's core against the mock PX4 in simulated time, on the UWB alone (no wall
outdoors). "Start" is the peak |pitch| over a leg's first half, "steady" the mean over its
second half; the tool displacement is 0.85 m x sin(pitch), the paper's arm (this vehicle's
tool is 0.8 m long: its tip's own vertical excursion in the world, height-hold errors
included, is the last column). Means over {plan.flight_seeds} wind seeds [95 % CI].

{image(figures["traverse"])}

{traverse_table(r)}

## 5.5-5.6 Final test

Take-off 2.5 m from the wall, approach with the thrusters, hold 1 m (tool 0.2 m), return,
land. Source of the first figure panel: {source}.

{image(figures["final"])}

{_final_text(final)}

In simulated time (the companion's core against the mock PX4), the same flight with every
estimator replayed along the flown path (sensor seeds as the Monte Carlo seeds), while
airborne:

{estimator_table(final["simtime"]["estimators"])}

## Beyond the paper: sensitivity

The sensor suite (static at {", ".join(f"{d:g}" for d in plan.sensitivity_distances_m)} m,
{plan.sensitivity_samples} samples, and the {max(plan.speeds_mps):g} m/s approaches) with the
LIDAR noise (sigma) and the UWB multipath bias towards the wall scaled, on common seeds.
Cells: static mean / approach p95 |error| (mm).

{image(figures["sensitivity"])}

{sensitivity_table(r)}

The wall effect (attraction, repulsion, tilt gain and moment of sim.physics.aero, scaled) on the
final test's hold, flown by the companion's core in simulated time:

{wall_table(r)}

## What differs from the paper

- The sensors are models. The UWB model's multipath bias and spikes are sized to the paper's
  description (0.12 m near the wall, spike bursts), so its static error is an input of the
  model's order of magnitude rather than an independent reproduction.
- The 20 deg approach yaws the vehicle 20 deg with the belt along the wall normal
  (sim/estimator_data.approach).
- The pitch at the start of the tilting traverse is the mock PX4's Position mode's, which
  steps its velocity setpoint with the stick (no jerk limit) and tilts up to
  MPC_TILTMAX_AIR; the paper's autopilot took 8 deg.
- The traverse pitch with the thrusters is the mock PX4's attitude-estimate error (the real
  PX4 SIH's, measured: the autopilot holds level on its own estimate): the model's wind
  makes no moments. The paper measured 1 deg outdoors.
- The models have no latency or clock offset between the sensors, so the error hardly grows
  with the speed; the paper saw it grow (Fig. 7).
- The flights in simulated time run the companion's core (estimator, modes, MPC) against
  the mock PX4, without the companion's processes and links; the SITL final test runs the
  whole companion in real time. The hold distance is the companion's own reference, which
  the pitch stick moves.
"""
    path = out / "report.md"
    path.write_text(text)
    return path


def _final_text(final: dict) -> str:
    flight = final["simtime"]["flight"]
    lines = [
        f"Simulated time: hold at {_mm(flight['hold_distance_m'])} mm for "
        f"{flight['hold_s']:.1f} s, "
        f"truth - setpoint mean {_mm(flight['hold_error_mean_m'])} mm, RMS "
        f"{_mm(flight['hold_error_rms_m'])} mm; closest tool gap {_mm(flight['min_tool_gap_m'])} "
        f"mm; max tilt in the horizontal modes {_deg(flight['max_tilt_horizontal_deg'])} deg."
    ]
    s = final["sitl"]
    if s is not None:
        nwps, uwb = s["wall_distance_error_nwps_m"], s["wall_distance_error_uwb_m"]
        lines.append(
            f"SITL (real companion): held {_mm(s['hold_distance_m'])} mm from the wall; "
            f"wall-distance error NWPS mean {_mm(nwps['mean'])} mm, p95 "
            f"{_mm(nwps['p95'])} mm, max {_mm(nwps['max'])} mm; UWB mean {_mm(uwb['mean'])} mm, "
            f"p95 {_mm(uwb['p95'])} mm, max {_mm(uwb['max'])} mm; hold RMS "
            f"{_mm(s['hold_distance_error_m']['rms'])} mm, max "
            f"{_mm(s['hold_distance_error_m']['max'])} mm; min tool clearance "
            f"{_mm(s['min_tool_clearance_m'])} mm; max tilt {_deg(s['max_tilt_deg'])} deg; "
            f"failsafes {s['failsafes']}; companion exit code {s['companion_exit_code']}."
        )
    return "\n\n".join(lines)
