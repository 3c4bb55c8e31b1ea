"""PNG plots of a run: distance to the wall, tilt, thruster forces, modes and sticks.

Figures are drawn on Agg canvases directly (no pyplot, no global backend switch), so this
works headless and from any thread. Estimates logged by a controller as
``est_<source>_distance_m`` are drawn against the truth.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sim.inprocess import RunResult
from sim.pilot import MODES


def plot_run(result: RunResult, out_dir: str | Path) -> list[Path]:
    """Write distance.png (if the world has a wall), tilt.png, thrusters.png, modes.png."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    c = result.columns
    drawn = []
    if not np.all(np.isnan(c["wall_distance_m"])):
        drawn.append(_save(_distance(c), out / "distance.png", result.scenario))
    drawn.append(_save(_tilt(c), out / "tilt.png", result.scenario))
    drawn.append(_save(_thrusters(c), out / "thrusters.png", result.scenario))
    drawn.append(_save(_modes(c), out / "modes.png", result.scenario))
    return drawn


def _axes(ylabel: str):
    figure = Figure(figsize=(9, 4), layout="constrained")
    axes = figure.add_subplot()
    axes.set_xlabel("time (s)")
    axes.set_ylabel(ylabel)
    axes.grid(True, alpha=0.3)
    return figure, axes


def _save(figure: Figure, path: Path, title: str) -> Path:
    figure.suptitle(title)
    FigureCanvasAgg(figure).print_png(str(path))
    return path


def _distance(c) -> Figure:
    figure, axes = _axes("distance to the wall (m)")
    t = c["t"]
    axes.plot(t, c["wall_distance_m"], "k", lw=2, label="truth (body origin)")
    axes.plot(t, c["tool_gap_m"], "0.6", lw=1, label="truth (tool tip)")
    for name in sorted(k for k in c if k.startswith("est_") and k.endswith("_distance_m")):
        axes.plot(t, c[name], lw=1, label=name[4:-11].upper() or name)
    if "sp_wall_distance_m" in c:
        axes.plot(t, c["sp_wall_distance_m"], "--", lw=1, label="setpoint")
    axes.legend(loc="best")
    return figure


def _tilt(c) -> Figure:
    figure, axes = _axes("angle (deg)")
    for name in ("roll_deg", "pitch_deg", "tilt_deg"):
        axes.plot(c["t"], c[name], lw=1, label=name[:-4])
    axes.legend(loc="best")
    return figure


def _thrusters(c) -> Figure:
    figure, axes = _axes("thruster force (N)")
    for name in (k for k in c if k.startswith("force_")):
        axes.plot(c["t"], c[name], lw=1, label=name[6:-2])
    axes.legend(loc="best")
    return figure


def _modes(c) -> Figure:
    figure, axes = _axes("stick (-1..1)")
    for name in (k for k in c if k.startswith("stick_")):
        axes.plot(c["t"], c[name], lw=1, label=name[6:])
    modes = axes.twinx()
    modes.step(c["t"], [MODES.index(m) for m in c["mode"]], "k", where="post", lw=2)
    modes.set_yticks(range(len(MODES)), MODES)
    modes.set_ylim(-0.5, len(MODES) - 0.5)
    modes.set_ylabel("mode switch (black)")
    axes.legend(loc="upper left")
    return figure
