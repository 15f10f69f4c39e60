"""Time series -> a validated calibration table.

The steps, each a small function with its own test:

1. :func:`lowpass_zero_phase`: a 2nd-order Butterworth low-pass run forwards
   and backwards (no phase lag, so acceleration and command stay aligned);
2. :func:`estimate_delay`: the pedal-to-acceleration delay, the lag at which
   the changes of the command and of the filtered acceleration correlate best;
3. :func:`steady_mask`: drop transients (the delayed command moving faster
   than ``max_pedal_rate_pct_s`` and the ``settle_time_s`` after, jerk above
   ``max_jerk_mps3``, standing still);
4. :func:`bin_samples`: count and average per (speed, command) cell;
5. :func:`isotonic`: pool-adjacent-violators regression, so acceleration never
   falls as the command rises along a speed row;
6. :func:`fit_table`: all of the above, then each row's command -> acceleration
   curve inverted into the table's (speed, acceleration) -> command points,
   strictly monotonic as :class:`~dbw_bridge.control.calibration.CalibrationTable` requires.

Acceleration is the flat-road acceleration the pedals produce: the grade's
share is removed (``a + g*sin(pitch)`` for a kinematic acceleration, nose up
positive), so the table is the one the controller's slope compensation expects.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from dbw_bridge.calibrate.conf import CalibrationConf
from dbw_bridge.calibrate.errors import CalibrationDataError
from dbw_bridge.calibrate.extract import CruiseLeftOut, Extracted, Segment
from dbw_bridge.control.calibration import CalibrationError, CalibrationTable
from dbw_bridge.control.filters import lpf_coefficients
from dbw_bridge.physics import GRAVITY

log = logging.getLogger(__name__)



# --- filtering ---------------------------------------------------------------


def _lfilter2(b: Sequence[float], a: Sequence[float], x: np.ndarray) -> np.ndarray:
    """Direct-form II transposed biquad, started in steady state on ``x[0]``."""
    b0, b1, b2 = b
    _, a1, a2 = a
    y = np.empty(len(x))
    x0 = float(x[0])
    # steady state for a constant input x0 (DC gain 1): y = x0
    z1 = x0 - b0 * x0
    z2 = b2 * x0 - a2 * x0
    for i, xi in enumerate(x.tolist()):
        yi = b0 * xi + z1
        z1 = b1 * xi - a1 * yi + z2
        z2 = b2 * xi - a2 * yi
        y[i] = yi
    return y


def lowpass_zero_phase(x: np.ndarray, dt: float, cutoff_hz: float) -> np.ndarray:
    """Zero-phase low-pass of ``x`` sampled every ``dt`` [s]: Butterworth forwards, then backwards.

    The ends are padded with an odd reflection (as ``scipy.signal.filtfilt``
    does), so a ramp passes through unchanged. The combined response is the
    filter's magnitude squared: -6 dB at ``cutoff_hz``.

    :raises ValueError: ``x`` contains NaN, or a bad ``dt``/``cutoff_hz``.
    """
    x = np.asarray(x, dtype=float)
    if len(x) == 0:
        return x.copy()
    if not np.all(np.isfinite(x)):
        raise ValueError("lowpass_zero_phase: input contains NaN or inf")
    if len(x) == 1:
        return x.copy()
    b, a = lpf_coefficients(dt, cutoff_hz)
    pad = min(len(x) - 1, max(6, int(3.0 / (cutoff_hz * dt))))
    head = 2.0 * x[0] - x[pad:0:-1]
    tail = 2.0 * x[-1] - x[-2:-pad - 2:-1]
    padded = np.concatenate((head, x, tail))
    y = _lfilter2(b, a, padded)
    y = _lfilter2(b, a, y[::-1])[::-1]
    return y[pad:pad + len(x)]


# --- delay -------------------------------------------------------------------


def estimate_delay(pairs: Sequence[tuple[np.ndarray, np.ndarray]], dt: float, max_delay_s: float) -> float:
    """The lag [s] in ``0..max_delay_s`` at which acceleration follows the command best.

    ``pairs`` are ``(command, accel)`` arrays of equal length without NaN
    (one pair per stretch of driven data). The estimate is the peak of the
    cross-correlation of their first differences, summed over the pairs, with
    a parabola through the peak for sub-sample resolution. Differences make
    the steps of a calibration drive dominate and remove each stretch's mean.

    :raises CalibrationDataError: the command never changes (nothing to correlate).
    """
    max_lag = max(1, round(max_delay_s / dt))
    total = np.zeros(max_lag + 1)
    used = 0
    for command, accel in pairs:
        if len(command) < max_lag + 3:
            continue
        dc = np.diff(np.asarray(command, dtype=float))
        da = np.diff(np.asarray(accel, dtype=float))
        if not np.any(dc):
            continue
        n = len(dc)
        size = 1 << math.ceil(math.log2(2 * n))
        spectrum = np.fft.rfft(da, size) * np.conj(np.fft.rfft(dc, size))
        corr = np.fft.irfft(spectrum, size)[: max_lag + 1]  # corr[k] = sum dc[i] * da[i + k]
        total += corr
        used += 1
    if used == 0 or not np.any(total):
        raise CalibrationDataError("cannot estimate the pedal-to-acceleration delay: the command never "
                                   "changes in the driven data (give calibration_fit.delay_s)")
    k = int(np.argmax(total))
    shift = 0.0
    if 0 < k < max_lag:
        y0, y1, y2 = total[k - 1], total[k], total[k + 1]
        denom = y0 - 2.0 * y1 + y2
        if denom < 0:
            shift = 0.5 * (y0 - y2) / denom
    return (k + shift) * dt


# --- transients --------------------------------------------------------------


def dilate(events: np.ndarray, before: int, after: int) -> np.ndarray:
    """True within ``before`` samples before and ``after`` samples after each true sample of ``events``."""
    n = len(events)
    if not events.any():
        return np.zeros(n, dtype=bool)
    marks = np.zeros(n + 1, dtype=np.int64)
    idx = np.flatnonzero(events)
    np.add.at(marks, np.clip(idx - before, 0, n), 1)
    np.add.at(marks, np.clip(idx + after + 1, 0, n), -1)
    return np.cumsum(marks[:n]) > 0


def steady_mask(command: np.ndarray, accel: np.ndarray, speed: np.ndarray, dt: float,
                conf: CalibrationConf) -> np.ndarray:
    """Samples of a (delay-aligned) segment that describe the steady response to the command.

    ``command`` is NaN where not driven. Excluded: the command changing
    faster than ``max_pedal_rate_pct_s`` (and becoming known or unknown),
    with ``settle_time_s`` after and the filter's smear (``0.6 / cutoff``)
    on both sides; jerk above ``max_jerk_mps3`` with the smear on both sides;
    speeds below ``min_speed_mps``; the segment's first and last smear.
    """
    n = len(command)
    known = np.isfinite(command)
    guard = math.ceil(0.6 / (conf.filter_cutoff_hz * dt))
    settle = math.ceil(conf.settle_time_s / dt)
    filled = np.where(known, command, 0.0)
    events = np.zeros(n, dtype=bool)
    if n > 1:
        rate = np.abs(np.diff(filled)) / dt
        events[1:] = (rate > conf.max_pedal_rate_pct_s) | (known[1:] != known[:-1])
    jerk = np.abs(np.gradient(accel, dt)) if n > 1 else np.zeros(n)
    transient = dilate(events, guard, settle + guard) | dilate(jerk > conf.max_jerk_mps3, guard, guard)
    steady = known & ~transient & (speed >= conf.min_speed_mps) & np.isfinite(accel)
    steady[:guard] = False
    if guard:
        steady[max(0, n - guard):] = False
    return steady


# --- binning -----------------------------------------------------------------


@dataclass
class Cells:
    """Per-cell statistics on the (speed bin, command cell) grid; NaN where a cell has no samples."""

    speed_edges: np.ndarray  #: [m/s]
    commands: np.ndarray  #: command cell centres [%]
    count: np.ndarray  #: samples per cell (int)
    mean_accel: np.ndarray  #: [m/s^2]
    std_accel: np.ndarray  #: [m/s^2]
    mean_command: np.ndarray  #: [%]
    mean_speed: np.ndarray  #: [m/s]

    @property
    def speed_centres(self) -> np.ndarray:
        """Centre of each speed bin [m/s]."""
        return 0.5 * (self.speed_edges[:-1] + self.speed_edges[1:])


def bin_samples(speed: np.ndarray, command: np.ndarray, accel: np.ndarray, conf: CalibrationConf) -> Cells:
    """Count and average steady samples per (speed, command) cell; samples outside the grid are dropped."""
    edges = np.asarray(conf.speed_bin_edges_mps, dtype=float)
    commands = np.asarray(conf.command_bins_pct, dtype=float)
    n_s, n_c = len(edges) - 1, len(commands)
    si = np.searchsorted(edges, speed, side="right") - 1
    inner = np.asarray(conf.command_edges[1:-1], dtype=float)
    ci = np.searchsorted(inner, command, side="right")
    ok = (si >= 0) & (si < n_s) & np.isfinite(command) & np.isfinite(accel)
    flat = si[ok] * n_c + ci[ok]
    size = n_s * n_c

    def total(values: np.ndarray) -> np.ndarray:
        return np.bincount(flat, weights=values[ok], minlength=size).reshape(n_s, n_c)

    count = np.bincount(flat, minlength=size).reshape(n_s, n_c)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean_accel = total(accel) / count
        mean_sq = total(accel * accel) / count
        std = np.sqrt(np.maximum(mean_sq - mean_accel ** 2, 0.0))
        mean_command = total(command) / count
        mean_speed = total(speed) / count
    return Cells(edges, commands, count, mean_accel, std, mean_command, mean_speed)


# --- monotonic fit -----------------------------------------------------------


def isotonic(y: Sequence[float], w: Sequence[float] | None = None) -> np.ndarray:
    """Weighted least-squares non-decreasing fit of ``y`` (pool adjacent violators).

    :raises ValueError: lengths differ, or a weight is not positive.
    """
    y = np.asarray(y, dtype=float)
    w = np.ones(len(y)) if w is None else np.asarray(w, dtype=float)
    if len(w) != len(y):
        raise ValueError(f"isotonic: {len(y)} values but {len(w)} weights")
    if np.any(w <= 0):
        raise ValueError("isotonic: weights must be positive")
    means: list[float] = []
    weights: list[float] = []
    sizes: list[int] = []
    for value, weight in zip(y.tolist(), w.tolist()):
        means.append(value)
        weights.append(weight)
        sizes.append(1)
        while len(means) > 1 and means[-2] > means[-1]:
            m2, w2, s2 = means.pop(), weights.pop(), sizes.pop()
            wt = weights[-1] + w2
            means[-1] = (means[-1] * weights[-1] + m2 * w2) / wt
            weights[-1] = wt
            sizes[-1] += s2
    return np.repeat(np.asarray(means), sizes)


def strictly_increasing(y: Sequence[float], step: float) -> np.ndarray:
    """``y`` (non-decreasing) nudged so neighbours differ by at least ``step``, symmetric about flats.

    The average of a forward pass (raise each value to its predecessor +
    ``step``) and a backward pass (lower each to its successor - ``step``):
    both are strictly increasing, so their mean is, and a flat stretch becomes
    a small ramp centred on its level instead of drifting upwards.
    """
    y = np.asarray(y, dtype=float)
    forward = y.copy()
    backward = y.copy()
    for i in range(1, len(y)):
        forward[i] = max(forward[i], forward[i - 1] + step)
    for i in range(len(y) - 2, -1, -1):
        backward[i] = min(backward[i], backward[i + 1] - step)
    return 0.5 * (forward + backward)


# --- the whole fit -----------------------------------------------------------


@dataclass
class FitResult:
    """A fitted table and everything the report shows about it."""

    conf: CalibrationConf
    table: CalibrationTable
    points: list[tuple[float, float, float]]  #: (speed, accel, command), as written
    cells: Cells
    covered: np.ndarray  #: bool per cell: count >= min_samples_per_cell
    fitted_accel: np.ndarray  #: per cell: monotonic fit at the cell centre command, NaN where not covered
    delay_s: float
    delay_estimated: bool
    accel_source: str  #: "long_accel" or "speed"
    command_source: str  #: "commands" or "pedals"
    samples: int  #: all samples on the grid
    driven: int  #: samples with a known command
    steady: int  #: samples kept after transient rejection
    residual_rms: float  #: RMS of (sample accel - its row's fit at its command) over steady samples in covered cells [m/s^2]
    filled: np.ndarray | None = None  #: bool per cell: no data, value filled from the neighbouring speeds
    dropped_rows: list[str] = field(default_factory=list)  #: speed bins with data but fewer than two covered cells
    #: driven samples left out for the car's own cruise control (None: ``inputs.cruise_active`` not mapped)
    cruise: CruiseLeftOut | None = None

    @property
    def row_speeds(self) -> tuple[float, ...]:
        """The table's row speeds [m/s]."""
        return self.table.speeds


@dataclass
class _Processed:
    speed: np.ndarray
    accel: np.ndarray
    command: np.ndarray  #: NaN where not driven, before delay alignment


def _process(segment: Segment, conf: CalibrationConf) -> _Processed:
    dt = conf.sample_period_s
    fc = conf.filter_cutoff_hz
    speed = lowpass_zero_phase(segment.speed, dt, fc)
    if segment.accel is not None:
        accel = lowpass_zero_phase(segment.accel, dt, fc)
        gravity_in = conf.imu_includes_gravity
    else:
        accel = np.gradient(speed, dt) if len(speed) > 1 else np.zeros(len(speed))
        gravity_in = False
    if not gravity_in and np.any(segment.pitch):
        accel = accel + GRAVITY * np.sin(lowpass_zero_phase(segment.pitch, dt, fc))
    return _Processed(speed, accel, np.where(segment.driven, segment.command, np.nan))


def _shift(x: np.ndarray, n: int) -> np.ndarray:
    """``x`` delayed by ``n`` samples (NaN-filled)."""
    if n <= 0:
        return x.copy()
    out = np.full(len(x), np.nan)
    if n < len(x):
        out[n:] = x[:-n]
    return out


def _driven_runs(command: np.ndarray) -> list[tuple[int, int]]:
    known = np.isfinite(command)
    padded = np.concatenate(([False], known, [False]))
    edges = np.flatnonzero(np.diff(padded.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def fill_columns(values: np.ndarray, covered: np.ndarray, speeds: np.ndarray) -> np.ndarray:
    """Fill uncovered cells of each command column from the covered cells of that column.

    Linear in speed between covered cells, the nearest covered value beyond
    them; a column without any covered cell stays NaN.
    """
    out = np.where(covered, values, np.nan)
    for j in range(values.shape[1]):
        have = np.flatnonzero(covered[:, j])
        if len(have) == 0:
            continue
        out[:, j] = np.interp(speeds, speeds[have], values[have, j])
    return out


def _fit_rows(cells: Cells, covered: np.ndarray, conf: CalibrationConf
              ) -> tuple[np.ndarray, np.ndarray, list[tuple[float, float, float]], list[str]]:
    """Per speed row: monotonic fit of the cell means, evaluated at the cell centres, made strictly increasing.

    Returns the fitted grid (NaN outside the table), the filled-cell mask, the
    table points and the speed bins dropped for lack of covered cells.
    """
    centres = cells.speed_centres
    shape = cells.count.shape
    fitted = np.full(shape, np.nan)
    filled = np.zeros(shape, dtype=bool)
    points: list[tuple[float, float, float]] = []
    dropped: list[str] = []
    # Per covered cell: its mean, moved from the cell's mean command to its centre along the
    # row's isotonic curve (cells of P-controlled driving have off-centre means).
    at_centre = np.full(shape, np.nan)
    for i in range(len(centres)):
        cols = np.flatnonzero(covered[i])
        if len(cols) == 0:
            continue
        y = isotonic(cells.mean_accel[i, cols], cells.count[i, cols])
        at_centre[i, cols] = np.interp(cells.commands[cols], cells.mean_command[i, cols], y) if len(cols) > 1 else y
    rows_with_data = np.flatnonzero(covered.sum(axis=1) >= (1 if conf.fill_gaps else 2))
    if conf.fill_gaps and len(rows_with_data):
        grid = fill_columns(at_centre, covered, centres)
        first, last = rows_with_data[0], rows_with_data[-1]
    else:
        grid = np.where(covered, at_centre, np.nan)
        first, last = 0, len(centres) - 1
    for i in range(len(centres)):
        label = f"{cells.speed_edges[i]:g}-{cells.speed_edges[i + 1]:g} m/s"
        if conf.fill_gaps and not first <= i <= last:
            continue
        cols = np.flatnonzero(np.isfinite(grid[i]))
        if len(cols) < 2 or (not conf.fill_gaps and covered[i].sum() < 2):
            if cells.count[i].sum() > 0:
                dropped.append(f"{label}: {int(covered[i].sum())} covered cell(s)")
            continue
        weights = np.where(covered[i, cols], cells.count[i, cols], conf.min_samples_per_cell)
        y = strictly_increasing(isotonic(grid[i, cols], weights), conf.min_accel_step_mps2)
        fitted[i, cols] = y
        filled[i, cols] = ~covered[i, cols]
        points.extend((float(centres[i]), round(float(a), 4), float(c)) for a, c in zip(y, cells.commands[cols]))
    return fitted, filled, points, dropped


def fit_table(data: Extracted, conf: CalibrationConf | None = None, source: str = "<calibration>") -> FitResult:
    """Fit a table to extracted logs (see the module docstring for the steps).

    :raises CalibrationDataError: too little steady data, data at a single
        speed, or a speed row without brake data (a table that cannot brake is
        refused); the message names what is missing.
    """
    conf = conf or CalibrationConf()
    dt = conf.sample_period_s
    processed = [_process(s, conf) for s in data.segments if len(s) >= 2]

    estimated = conf.delay_s is None
    if estimated:
        pairs = [(p.command[a:b], p.accel[a:b]) for p in processed for a, b in _driven_runs(p.command)]
        delay = estimate_delay(pairs, dt, conf.max_delay_s)
        log.info("pedal-to-acceleration delay estimated at %.3f s", delay)
    else:
        delay = float(conf.delay_s)  # type: ignore[arg-type]
    lag = round(delay / dt)

    speeds, commands, accels = [], [], []
    driven = steady = 0
    for p in processed:
        command = _shift(p.command, lag)
        mask = steady_mask(command, p.accel, p.speed, dt, conf)
        driven += int(np.isfinite(p.command).sum())
        steady += int(mask.sum())
        speeds.append(p.speed[mask])
        commands.append(command[mask])
        accels.append(p.accel[mask])
    speed = np.concatenate(speeds) if speeds else np.zeros(0)
    command = np.concatenate(commands) if commands else np.zeros(0)
    accel = np.concatenate(accels) if accels else np.zeros(0)
    if steady == 0:
        raise CalibrationDataError(
            f"{source}: no steady samples: of {driven} driven samples none is free of transients "
            f"(pedal rate > {conf.max_pedal_rate_pct_s} %/s or jerk > {conf.max_jerk_mps3} m/s^3, plus "
            f"{conf.settle_time_s} s settling) above {conf.min_speed_mps} m/s; hold each command for a few seconds")

    cells = bin_samples(speed, command, accel, conf)
    covered = cells.count >= conf.min_samples_per_cell
    if not covered.any():
        raise CalibrationDataError(
            f"{source}: too little data: no (speed, command) cell has {conf.min_samples_per_cell} steady samples "
            f"(most: {int(cells.count.max())}, {steady} steady samples in all); drive longer or lower "
            "calibration_fit.min_samples_per_cell")

    centres = cells.speed_centres
    fitted, filled, points, dropped = _fit_rows(cells, covered, conf)
    rows = sorted({p[0] for p in points})
    measured_rows = int((covered.sum(axis=1) >= 2).sum())
    if len(rows) < 2 or measured_rows < 2:
        have = [f"{cells.speed_edges[i]:g}-{cells.speed_edges[i + 1]:g} m/s"
                for i in range(len(centres)) if covered[i].sum() >= 2]
        if not have:
            raise CalibrationDataError(
                f"{source}: too little data: no speed bin has two cells with {conf.min_samples_per_cell} steady "
                f"samples ({int(covered.sum())} such cell(s) in all, {steady} steady samples); a table needs at "
                "least two speed rows of two commands each: drive longer")
        raise CalibrationDataError(
            f"{source}: data at a single speed only: only {', '.join(have)} has two or more "
            f"cells with {conf.min_samples_per_cell} steady samples; a table needs at least two such speed rows: "
            "drive the calibration at several speeds")
    try:
        table = CalibrationTable.from_points(points, source=source)
    except CalibrationError as error:
        # the rows are strictly monotonic by construction: what the table refuses is a row that cannot brake
        raise CalibrationDataError(f"{error}; drive brake steps (negative commands) at every speed of the "
                                   "calibration") from error

    # residuals: every steady sample in a covered cell against its row's fit at the sample's command
    si = np.searchsorted(cells.speed_edges, speed, side="right") - 1
    ci = np.searchsorted(np.asarray(conf.command_edges[1:-1]), command, side="right")
    inside = (si >= 0) & (si < len(centres))
    inside[inside] = covered[si[inside], ci[inside]]
    ref = np.full(len(speed), np.nan)
    for i in np.unique(si[inside]):
        cols = np.flatnonzero(np.isfinite(fitted[i]))
        if len(cols) == 0:  # a row left out of the table
            continue
        rows = inside & (si == i)
        ref[rows] = np.interp(command[rows], cells.commands[cols], fitted[i, cols])
    good = np.isfinite(ref)
    residual_rms = float(np.sqrt(np.mean((accel[good] - ref[good]) ** 2))) if good.any() else math.nan

    return FitResult(conf=conf, table=table, points=points, cells=cells, covered=covered, fitted_accel=fitted,
                     delay_s=delay, delay_estimated=estimated, accel_source=data.accel_source,
                     command_source=data.command_source, samples=data.samples, driven=driven, steady=steady,
                     residual_rms=residual_rms, filled=filled, dropped_rows=dropped, cruise=data.cruise)
