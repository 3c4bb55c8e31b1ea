"""PNG plots of a run: distance to the wall, tilt, thruster forces, modes.

Two sources, the same four figures: an in-process ``RunResult`` (``plot_run``), and a SITL
run directory (``plot_sitl``: the simulator's truth.csv and, if present, the companion's
companion/ticks.csv, aligned on the monotonic clock both carry). Figures are drawn on Agg
canvases directly (no pyplot, no global backend switch), so this works headless and from
any thread. Estimates logged in process as ``est_<source>_distance_m`` are drawn against
the truth.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from sim.inprocess import RunResult

Series = tuple[str, np.ndarray, np.ndarray]  # label, t, values


def plot_run(result: RunResult, out_dir: str | Path) -> list[Path]:
    """distance.png (if the world has a wall), tilt.png, thrusters.png, modes.png."""
    c, t = result.columns, result.columns["t"]
    distance = []
    if not np.all(np.isnan(c["wall_distance_m"])):
        distance = [("truth (body origin)", t, c["wall_distance_m"])]
        distance.append(("truth (tool tip)", t, c["tool_gap_m"]))
        for name in sorted(k for k in c if k.startswith("est_") and k.endswith("_distance_m")):
            distance.append((name[4:-11].upper(), t, c[name]))
        if "sp_wall_distance_m" in c:
            distance.append(("setpoint", t, c["sp_wall_distance_m"]))
    return _draw(
        Path(out_dir),
        result.scenario,
        distance=distance,
        tilt=[(a, t, c[f"{a}_deg"]) for a in ("roll", "pitch", "tilt")],
        thrusters=[(k[6:-2], t, c[k]) for k in c if k.startswith("force_")],
        modes=[("pilot's switch", t, c["mode"])],
    )


def plot_sitl(run_dir: str | Path, out_dir: str | Path | None = None) -> list[Path]:
    """The same figures from a SITL run directory (into it, or out_dir); missing columns are
    left out."""
    run_dir = Path(run_dir)
    truth = _read_csv(run_dir / "truth.csv")
    ticks_path = run_dir / "companion" / "ticks.csv"
    ticks = _read_csv(ticks_path) if ticks_path.exists() else {}
    t0 = truth["t_mono"][0] if len(truth.get("t_mono", ())) else 0.0
    tt = truth.get("t_mono", np.array([])) - t0
    tc = ticks["t"] - t0 if "t" in ticks else np.array([])

    def pick(columns, t, names):
        return [(label, t, columns[key]) for label, key in names if key in columns]

    distance = pick(truth, tt, [("truth", "wall_distance_m"), ("UWB", "uwb_wall_distance_m")])
    distance += pick(ticks, tc, [("NWPS", "wall_distance_m"), ("reference", "ref_distance_m")])
    distance += pick(truth, tt, [("tool tip (truth)", "tool_clearance_m")])
    tilt = [
        (label, tt, np.degrees(truth[k])) for label, k in (("roll", "roll"), ("pitch", "pitch"))
    ]
    return _draw(
        Path(out_dir) if out_dir is not None else run_dir,
        run_dir.name,
        distance=distance,
        tilt=tilt,
        thrusters=pick(truth, tt, [(f"thruster {i}", f"f{i}") for i in range(1, 5)]),
        modes=pick(truth, tt, [("autopilot", "mode")]) + pick(ticks, tc, [("companion", "mode")]),
    )


def plot_ticks(ticks_path: str | Path, out_dir: str | Path) -> list[Path]:
    """The figures from a companion's ticks.csv alone (a flight log: no truth): the NWPS
    distance and its reference, the attitude setpoints, the thruster forces, the modes."""
    ticks = _read_csv(Path(ticks_path))
    if "t" not in ticks or not len(ticks["t"]):
        raise ValueError(f"{ticks_path}: not a companion tick log (no rows or no 't' column)")
    t = ticks["t"] - ticks["t"][0]

    def pick(names):
        return [(label, t, ticks[key]) for label, key in names if key in ticks]

    setpoints = [
        (label, t, np.degrees(ticks[k]))
        for label, k in (("roll setpoint", "sp_roll"), ("pitch setpoint", "sp_pitch"))
        if k in ticks
    ]
    return _draw(
        Path(out_dir),
        Path(ticks_path).parent.name,
        distance=pick([("NWPS", "wall_distance_m"), ("reference", "ref_distance_m")]),
        tilt=setpoints,
        thrusters=pick([(f"thruster {i}", f"f{i}") for i in range(1, 5)]),
        modes=pick([("companion", "mode"), ("autopilot", "px4_mode")]),
    )


def main(argv: list[str]) -> int:
    """`nwps plot LOG --out DIR`: PNGs of a SITL run directory or of a companion ticks.csv."""
    import argparse

    from companion.usage import UsageError

    parser = argparse.ArgumentParser(prog="nwps plot", description=main.__doc__)
    parser.add_argument("log", help="a `nwps sim` output directory, or a ticks.csv")
    parser.add_argument("--out", required=True, help="directory for the PNGs")
    args = parser.parse_args(argv)
    log = Path(args.log)
    try:
        if log.is_dir() and (log / "truth.csv").exists():
            drawn = plot_sitl(log, args.out)
        elif log.is_dir() and (log / "ticks.csv").exists():
            drawn = plot_ticks(log / "ticks.csv", args.out)
        elif log.is_file():
            drawn = plot_ticks(log, args.out)
        else:
            raise UsageError(f"{log}: no truth.csv or ticks.csv there")
    except (ValueError, IndexError, OSError) as e:
        raise UsageError(str(e).splitlines()[0]) from None
    print("\n".join(str(p) for p in drawn))
    return 0


def _read_csv(path: Path) -> dict[str, np.ndarray]:
    """Columns of a CSV log: float arrays where every cell parses (empty = NaN), else str."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = (rows[0], rows[1:]) if rows else ([], [])
    columns = {}
    for i, name in enumerate(header):
        cells = [row[i] if i < len(row) else "" for row in body]
        try:
            columns[name] = np.array([float(c) if c else math.nan for c in cells])
        except ValueError:
            columns[name] = np.array(cells)
    return columns


def _draw(out: Path, title: str, **figures: list[Series]) -> list[Path]:
    out.mkdir(parents=True, exist_ok=True)
    labels = {
        "distance": "distance to the wall (m)",
        "tilt": "angle (deg)",
        "thrusters": "thruster force (N)",
        "modes": "mode",
    }
    drawn = []
    for name, series in figures.items():
        if not series:
            continue
        figure = Figure(figsize=(9, 4), layout="constrained")
        axes = figure.add_subplot()
        axes.set(xlabel="time (s)", ylabel=labels[name], title=title)
        axes.grid(True, alpha=0.3)
        (_modes if name == "modes" else _lines)(axes, series)
        path = out / f"{name}.png"
        FigureCanvasAgg(figure).print_png(str(path))
        drawn.append(path)
    return drawn


def _lines(axes, series: list[Series]) -> None:
    for i, (label, t, values) in enumerate(series):
        axes.plot(t, values, lw=2 if i == 0 else 1, label=label)
    axes.legend(loc="best")


def _modes(axes, series: list[Series]) -> None:
    """Each source's mode names as a step line on one categorical axis."""
    names = list(dict.fromkeys(str(m) for _, _, values in series for m in values))
    for label, t, values in series:
        axes.step(t, [names.index(str(m)) for m in values], where="post", lw=2, label=label)
    axes.set_yticks(range(len(names)), names)
    axes.legend(loc="best")
