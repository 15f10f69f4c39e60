"""What a fitted table rests on: coverage grid, missing cells, residuals, warnings, figures.

:func:`write_report` always writes ``report.txt`` and ``cells.csv``; with
matplotlib (the ``report`` extra) also ``heatmap.png`` (fitted acceleration
per cell, empty cells blank, sample counts written in) and ``curves.png``
(acceleration against command per speed row: cell means and the monotonic fit).
Every file is written atomically.
"""

from __future__ import annotations

import csv
import io
import logging
import math
from pathlib import Path

import numpy as np

from dbw_bridge.calibrate.fit import FitResult
from dbw_bridge.control.longitudinal import LonControllerConf
from dbw_bridge.fileio import atomic_write

log = logging.getLogger(__name__)


def _bin(result: FitResult, i: int) -> str:
    edges = result.cells.speed_edges
    return f"{edges[i]:g}-{edges[i + 1]:g} m/s"


def _pct(values: np.ndarray | list[float]) -> str:
    return ", ".join(f"{v:g}" for v in values) + " %"


def coverage_grid(result: FitResult) -> str:
    """Samples per cell as a text grid: rows are speed bins, columns command cells; ``.`` is empty,
    a count in parentheses is below ``min_samples_per_cell``."""
    cells = result.cells
    header = ["speed [m/s]".ljust(12)] + [f"{c:>6g}" for c in cells.commands]
    lines = [" ".join(header)]
    for i in range(len(cells.speed_centres)):
        row = [_bin(result, i).replace(" m/s", "").ljust(12)]
        for j in range(len(cells.commands)):
            n = int(cells.count[i, j])
            text = "." if n == 0 else (str(n) if result.covered[i, j] else f"({n})")
            row.append(f"{text:>6}")
        lines.append(" ".join(row))
    return "\n".join(lines) + "\n"


def missing_cells(result: FitResult) -> list[str]:
    """One line per speed bin naming its command cells without enough data (all of them for an empty bin)."""
    cells = result.cells
    lines = []
    for i in range(len(cells.speed_centres)):
        empty = cells.commands[~result.covered[i]]
        if len(empty) == len(cells.commands):
            lines.append(f"{_bin(result, i)}: no data")
        elif len(empty):
            lines.append(f"{_bin(result, i)}: no data at {_pct(empty)}")
    return lines


#: The warning of a fit from the driver's pedal reports with nothing to say when the car's own cruise control drove.
CRUISE_UNGUARDED = ("inputs.cruise_active is not mapped: nothing tells calibration when the car's own cruise "
                    "control (ACC, openpilot) drove, and pedal reports of 0 % under it count as coasting "
                    "(docs/calibration.md, \"A real car's log\")")


def gap_warnings(result: FitResult, control: LonControllerConf | None = None) -> list[str]:
    """What the table's user must know: a drive from the pedal reports that nothing guards against the car's
    own cruise control, and the gaps the controller will hit (missing rows, rows that stop short of the
    pedal or acceleration range)."""
    control = control or LonControllerConf()
    cells = result.cells
    commands = cells.commands
    centres = cells.speed_centres
    rows = set(result.table.speeds)
    in_table = [i for i, v in enumerate(centres) if float(v) in rows]
    warnings = [CRUISE_UNGUARDED] if result.command_source == "pedals" and result.cruise is None else []
    warnings += [f"{d}: not in the table (a row needs two covered cells)" for d in result.dropped_rows]
    for i in range(in_table[0] + 1, in_table[-1]):
        if i not in in_table:
            warnings.append(f"{_bin(result, i)}: no table row; the controller interpolates between the "
                            f"neighbouring rows")
    top = result.table.max_speed
    if top < control.vehicle_max_speed:
        warnings.append(f"the table ends at {top:g} m/s but control.vehicle_max_speed is "
                        f"{control.vehicle_max_speed:g} m/s: above {top:g} m/s the last row is used")
    if min(rows) > centres[0]:
        warnings.append(f"no data below {cells.speed_edges[in_table[0]]:g} m/s: launches use the "
                        f"{min(rows):g} m/s row")
    for i in in_table:
        cols = np.flatnonzero(np.isfinite(result.fitted_accel[i]))
        fitted = result.fitted_accel[i, cols]
        label = f"row {centres[i]:g} m/s"
        zero = list(commands).index(0.0) if 0.0 in commands else None
        if zero is not None and not math.isfinite(result.fitted_accel[i, zero]):
            warnings.append(f"{label}: no coasting data (0 %): the pedal switch point is interpolated")
        if fitted[-1] <= 0.0:
            warnings.append(f"{label}: the table holds no positive acceleration ({fitted[-1]:.2f} m/s^2 at "
                            f"{commands[cols[-1]]:g} %): the controller cannot speed the car up here")
        low_cmd, high_cmd = commands[cols[0]], commands[cols[-1]]
        if low_cmd > commands[0] and fitted[0] > control.min_acc:
            warnings.append(f"{label}: the lowest command in the table is {low_cmd:g} % ({fitted[0]:.2f} m/s^2); "
                            f"requests down to control.min_acc {control.min_acc:g} m/s^2 clamp there")
        if high_cmd < commands[-1] and fitted[-1] < control.max_acc:
            warnings.append(f"{label}: the highest command in the table is {high_cmd:g} % ({fitted[-1]:.2f} m/s^2); "
                            f"requests up to control.max_acc {control.max_acc:g} m/s^2 clamp there")
        filled = [commands[j] for j in cols if result.filled is not None and result.filled[i, j]]
        if filled:
            warnings.append(f"{label}: no data at {_pct(filled)}: filled from the neighbouring speeds")
    return warnings


def summary(result: FitResult) -> list[str]:
    """A few lines on the fit: rows, cells, samples, what the car's own cruise control cost, delay, residuals."""
    covered = int(result.covered.sum())
    in_rows = len(result.points)
    delay = f"{result.delay_s:.3f} s ({'estimated' if result.delay_estimated else 'given'})"
    accel = "the IMU (long_accel)" if result.accel_source == "long_accel" else "differentiated speed"
    commands = "the command frames" if result.command_source == "commands" else "the pedal reports"
    cruise = []
    if result.cruise is not None:
        left = result.cruise
        cruise = [f"cruise control (inputs.cruise_active): {left.total_s:.1f} s of driven samples left out: "
                  f"{left.active_s:.1f} s while it drove, {left.settling_s:.1f} s settling after it "
                  f"(calibration_fit.cruise_settle_s {result.conf.cruise_settle_s:g} s), {left.unknown_s:.1f} s "
                  "without a fresh report"]
    return [
        f"table: {len(result.table.speeds)} speed rows ({_pct_speeds(result.table.speeds)}), {in_rows} points",
        f"cells: {covered} of {result.covered.size} covered (>= {result.conf.min_samples_per_cell} steady samples)",
        (f"samples: {result.samples} on the grid, {result.driven} driven, {result.steady} steady "
         f"({100.0 * result.steady / max(result.driven, 1):.0f} % of driven)"),
        f"acceleration from {accel}, commands from {commands}",
        *cruise,
        f"pedal-to-acceleration delay: {delay}",
        f"residual RMS (steady samples against their row's fit): {result.residual_rms:.3f} m/s^2",
    ]


def _pct_speeds(speeds: tuple[float, ...]) -> str:
    return ", ".join(f"{s:g}" for s in speeds) + " m/s"


def report_text(result: FitResult, control: LonControllerConf | None = None) -> str:
    """The whole text report."""
    out = io.StringIO()
    out.write("calibration report\n==================\n\n")
    out.write("\n".join(summary(result)) + "\n\n")
    out.write("coverage (steady samples per cell; '.' none, (n) too few)\n")
    out.write(coverage_grid(result) + "\n")
    out.write("fitted acceleration [m/s^2] per cell ('.' not in the table, (a) filled from neighbouring speeds)\n")
    cells = result.cells
    out.write(" ".join(["speed [m/s]".ljust(12)] + [f"{c:>7g}" for c in cells.commands]) + "\n")
    for i in range(len(cells.speed_centres)):
        row = [_bin(result, i).replace(" m/s", "").ljust(12)]
        for j, v in enumerate(result.fitted_accel[i]):
            text = "." if not math.isfinite(v) else (f"{v:.2f}" if result.covered[i, j] else f"({v:.2f})")
            row.append(f"{text:>7}")
        out.write(" ".join(row) + "\n")
    warnings = gap_warnings(result, control)
    out.write(f"\nwarnings ({len(warnings)})\n")
    out.write("".join(f"- {w}\n" for w in warnings) or "- none\n")
    missing = missing_cells(result)
    out.write(f"\ncells without enough data ({int((~result.covered).sum())})\n")
    out.write("".join(f"- {m}\n" for m in missing) or "- none\n")
    return out.getvalue()


def write_cells_csv(result: FitResult, path: Path) -> None:
    """Per cell: bin, command, samples, mean/std acceleration, fit, residual (mean - fit)."""
    cells = result.cells
    with atomic_write(path) as handle:
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(("speed_low_mps", "speed_high_mps", "command_pct", "samples", "covered", "mean_speed_mps",
                         "mean_command_pct", "mean_accel_mps2", "std_accel_mps2", "fitted_accel_mps2",
                         "residual_mps2"))
        for i in range(len(cells.speed_centres)):
            for j, command in enumerate(cells.commands):
                n = int(cells.count[i, j])
                fit = result.fitted_accel[i, j]

                def f(v: float) -> str:
                    return f"{v:.4f}" if math.isfinite(v) else ""

                mean = cells.mean_accel[i, j] if n else math.nan
                writer.writerow((f"{cells.speed_edges[i]:g}", f"{cells.speed_edges[i + 1]:g}", f"{command:g}", n,
                                 int(result.covered[i, j]), f(cells.mean_speed[i, j] if n else math.nan),
                                 f(cells.mean_command[i, j] if n else math.nan), f(mean),
                                 f(cells.std_accel[i, j] if n else math.nan), f(fit), f(mean - fit)))


def write_figures(result: FitResult, directory: Path) -> list[Path]:
    """``heatmap.png`` and ``curves.png``; an empty list when matplotlib is not installed."""
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.info("matplotlib not installed (the 'report' extra): no figures")
        return []
    cells = result.cells
    written = []

    fig, ax = plt.subplots(figsize=(11, 6))
    data = np.ma.masked_where(~result.covered | ~np.isfinite(result.fitted_accel), result.fitted_accel)
    image = ax.imshow(data, origin="lower", aspect="auto", cmap="coolwarm",
                      extent=(-0.5, len(cells.commands) - 0.5, -0.5, len(cells.speed_centres) - 0.5))
    fig.colorbar(image, ax=ax, label="fitted acceleration [m/s^2]")
    for i in range(len(cells.speed_centres)):
        for j in range(len(cells.commands)):
            n = int(cells.count[i, j])
            if result.filled is not None and result.filled[i, j]:
                ax.text(j, i, f"({result.fitted_accel[i, j]:.1f})", ha="center", va="center", fontsize=5,
                        color="grey")
            elif n:
                ax.text(j, i, str(n), ha="center", va="center", fontsize=6,
                        color="black" if result.covered[i, j] else "grey")
    ax.set_xticks(range(len(cells.commands)), [f"{c:g}" for c in cells.commands], fontsize=7)
    ax.set_yticks(range(len(cells.speed_centres)), [_bin(result, i).replace(" m/s", "")
                                                    for i in range(len(cells.speed_centres))], fontsize=7)
    ax.set_xlabel("command [%] (brake < 0 < throttle)")
    ax.set_ylabel("speed bin [m/s]")
    ax.set_title("fitted acceleration per cell (numbers: steady samples; blank: too little data,\n"
                 "(a): the table's value there, filled from the neighbouring speeds)", fontsize=10)
    written.append(save_figure(fig, directory / "heatmap.png"))

    fig, ax = plt.subplots(figsize=(9, 6))
    cmap = plt.get_cmap("viridis")
    rows = [i for i in range(len(cells.speed_centres)) if result.covered[i].sum() >= 2]
    for k, i in enumerate(rows):
        colour = cmap(k / max(len(rows) - 1, 1))
        cols = np.flatnonzero(result.covered[i])
        ax.plot(cells.commands[cols], result.fitted_accel[i, cols], "-", color=colour,
                label=f"{cells.speed_centres[i]:g} m/s")
        ax.plot(cells.mean_command[i, cols], cells.mean_accel[i, cols], "o", color=colour, markersize=3)
    ax.set_xlabel("command [%] (brake < 0 < throttle)")
    ax.set_ylabel("acceleration [m/s^2]")
    ax.set_title("acceleration against command per speed row (dots: cell means, lines: monotonic fit)")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    written.append(save_figure(fig, directory / "curves.png"))
    return written


def save_figure(fig: object, path: Path) -> Path:
    """Lay out a matplotlib figure, write it as PNG at ``path`` atomically, close it; return ``path``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()  # type: ignore[attr-defined]
    with atomic_write(path, "wb") as handle:
        fig.savefig(handle, format="png", dpi=110)  # type: ignore[attr-defined]
    plt.close(fig)  # type: ignore[arg-type]
    return path


#: Every file :func:`write_report` may write (the figures need matplotlib).
REPORT_NAMES = ("report.txt", "cells.csv", "heatmap.png", "curves.png")


def write_report(result: FitResult, directory: str | Path, control: LonControllerConf | None = None) -> list[Path]:
    """Write the report into ``directory`` (created if needed); return the files written.

    Each file is atomic; for the whole set to be complete or absent, write into an
    :class:`~dbw_bridge.fileio.OutputDir` (as ``dbw-bridge calibrate --report`` does).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    text_path = directory / "report.txt"
    with atomic_write(text_path) as handle:
        handle.write(report_text(result, control))
    cells_path = directory / "cells.csv"
    write_cells_csv(result, cells_path)
    return [text_path, cells_path, *write_figures(result, directory)]
