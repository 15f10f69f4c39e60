"""The calibration fit's steps on synthetic data: filter, delay, transients, binning, monotonic fit, table."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbw_bridge.calibrate.conf import CalibrationConf
from dbw_bridge.calibrate.errors import CalibrationDataError
from dbw_bridge.calibrate.extract import Extracted, Segment
from dbw_bridge.calibrate.fit import (
    bin_samples,
    estimate_delay,
    fill_columns,
    fit_table,
    isotonic,
    lowpass_zero_phase,
    steady_mask,
    strictly_increasing,
)
from dbw_bridge.errors import ConfigError

DT = 0.01


# --- filter -------------------------------------------------------------------


def test_lowpass_keeps_constants_and_ramps():
    t = np.arange(0, 10, DT)
    for x in (np.full(len(t), 3.5), 2.0 * t - 1.0):
        assert np.allclose(lowpass_zero_phase(x, DT, 1.5), x, atol=1e-6)


def test_lowpass_has_no_phase_lag_and_attenuates_noise():
    t = np.arange(0, 20, DT)
    slow = np.sin(2 * math.pi * 0.2 * t)
    fast = 0.5 * np.sin(2 * math.pi * 15.0 * t)
    y = lowpass_zero_phase(slow + fast, DT, 1.5)
    inner = slice(300, -300)
    assert np.max(np.abs(y[inner] - slow[inner])) < 0.02  # slow part unchanged, no lag
    lagged = np.sin(2 * math.pi * 0.2 * (t - 0.05))
    assert np.max(np.abs(y[inner] - slow[inner])) < np.max(np.abs(lagged[inner] - slow[inner]))


def test_lowpass_rejects_nan():
    with pytest.raises(ValueError, match="NaN"):
        lowpass_zero_phase(np.array([1.0, math.nan, 2.0]), DT, 1.0)


# --- delay --------------------------------------------------------------------


def _steps(n: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    levels = rng.choice([-60, -30, -10, 0, 10, 30, 60], size=n // 300 + 1)
    return np.repeat(levels, 300)[:n].astype(float)


@pytest.mark.parametrize("delay", [0.0, 0.12, 0.3, 0.57])
def test_estimate_delay_recovers_a_known_delay(delay):
    command = _steps(6000)
    lag = round(delay / DT)
    accel = np.concatenate((np.full(lag, command[0]), command[: len(command) - lag])) * 0.04
    rng = np.random.default_rng(2)
    accel = lowpass_zero_phase(accel + rng.normal(0, 0.1, len(accel)), DT, 2.0)
    assert estimate_delay([(command, accel)], DT, 1.0) == pytest.approx(delay, abs=0.011)


def test_estimate_delay_needs_a_changing_command():
    with pytest.raises(CalibrationDataError, match="never changes"):
        estimate_delay([(np.full(500, 10.0), np.zeros(500))], DT, 1.0)


# --- transients ---------------------------------------------------------------


def test_steady_mask_drops_steps_settling_jerk_and_standstill():
    conf = CalibrationConf(settle_time_s=1.0, filter_cutoff_hz=1.5)
    n = 1000
    command = np.where(np.arange(n) < 500, 10.0, 30.0)
    accel = np.where(np.arange(n) < 500, 0.3, 0.9)
    speed = np.full(n, 10.0)
    mask = steady_mask(command, lowpass_zero_phase(accel, DT, 1.5), speed, DT, conf)
    guard = math.ceil(0.6 / (1.5 * DT))
    assert mask[100:500 - guard].all()
    assert not mask[500 - guard:500 + 100 + guard].any()  # before (filter smear), step, settling
    assert mask[500 + 100 + guard + 60:n - guard].all()
    assert not mask[:guard].any() and not mask[n - guard:].any()
    # a jerk spike in otherwise steady data
    bumpy = np.full(n, 0.3)
    bumpy[700:730] = 3.0
    mask = steady_mask(np.full(n, 10.0), lowpass_zero_phase(bumpy, DT, 1.5), speed, DT, conf)
    assert mask[200:500].all() and not mask[700:730].any()
    # standing still and unknown commands
    slow = speed.copy()
    slow[200:400] = 0.1
    unknown = np.full(n, 10.0)
    unknown[600:700] = np.nan
    mask = steady_mask(unknown, np.full(n, 0.3), slow, DT, conf)
    assert not mask[200:400].any() and not mask[600:700].any()
    assert mask[450:550].all()


# --- binning ------------------------------------------------------------------


def test_bin_samples_counts_and_averages_per_cell():
    conf = CalibrationConf(speed_bin_edges_mps=(0.0, 5.0, 10.0), command_bins_pct=(-20.0, 0.0, 20.0))
    speed = np.array([1.0, 2.0, 6.0, 6.0, 6.0, 11.0])
    command = np.array([-15.0, -11.0, 9.0, 11.0, 30.0, 0.0])  # edges at -10 and 10
    accel = np.array([-1.0, -2.0, 0.1, 0.5, 0.9, 5.0])
    cells = bin_samples(speed, command, accel, conf)
    assert cells.count.tolist() == [[2, 0, 0], [0, 1, 2]]  # 11 m/s is outside the grid
    assert cells.mean_accel[0, 0] == pytest.approx(-1.5)
    assert cells.mean_command[1, 2] == pytest.approx(20.5)
    assert cells.std_accel[0, 0] == pytest.approx(0.5)
    assert np.isnan(cells.mean_accel[0, 1])


def test_fill_columns_interpolates_between_speeds_and_holds_beyond():
    values = np.array([[1.0, 5.0], [np.nan, np.nan], [3.0, np.nan], [np.nan, np.nan]])
    covered = np.isfinite(values)
    out = fill_columns(values, covered, np.array([1.0, 3.0, 5.0, 7.0]))
    assert out[:, 0].tolist() == [1.0, 2.0, 3.0, 3.0]
    assert out[:, 1].tolist() == [5.0, 5.0, 5.0, 5.0]


# --- monotonic fit ------------------------------------------------------------


def test_isotonic_pools_adjacent_violators():
    assert isotonic([1, 3, 2, 4]).tolist() == [1, 2.5, 2.5, 4]
    assert isotonic([3, 2, 1]).tolist() == [2, 2, 2]
    assert isotonic([1, 3, 2], [1, 1, 3]).tolist() == [1, 2.25, 2.25]
    assert isotonic([0.5, 1, 2]).tolist() == [0.5, 1, 2]


def test_isotonic_is_the_least_squares_monotonic_fit():
    rng = np.random.default_rng(3)
    for _ in range(50):
        y = rng.normal(size=8)
        w = rng.uniform(0.5, 3, size=8)
        fit = isotonic(y, w)
        assert np.all(np.diff(fit) >= -1e-12)
        assert np.sum(w * fit) == pytest.approx(np.sum(w * y))  # pooling keeps the weighted mean
        best = np.sum(w * (fit - y) ** 2)
        for _ in range(20):  # no random monotonic sequence does better
            other = np.sort(rng.normal(size=8))
            assert np.sum(w * (other - y) ** 2) >= best - 1e-9


def test_isotonic_rejects_bad_weights():
    with pytest.raises(ValueError):
        isotonic([1, 2], [1, 0])
    with pytest.raises(ValueError):
        isotonic([1, 2], [1])


def test_strictly_increasing_ramps_flats_around_their_level():
    out = strictly_increasing([0.0, 1.0, 1.0, 1.0, 2.0], 0.01)
    assert np.all(np.diff(out) >= 0.01 - 1e-12)
    assert out[2] == pytest.approx(1.0)
    assert out[0] == 0.0 and out[-1] == 2.0


# --- the whole fit ------------------------------------------------------------


def _true_accel(speed: np.ndarray | float, command: np.ndarray | float) -> np.ndarray:
    """A made-up car: brake linear, throttle with a soft knee, drag."""
    command = np.asarray(command, dtype=float)
    throttle = np.clip(command, 0, None)
    brake = np.clip(-command, 0, None)
    return 0.035 * throttle - 0.0002 * throttle ** 2 * 0.5 - 0.06 * brake - 0.1 - 0.0004 * np.asarray(speed) ** 2


def _synthetic(speeds: tuple[float, ...], commands: tuple[float, ...], hold_s: float = 4.0,
               delay_s: float = 0.2, noise: float = 0.1, seed: int = 0) -> Extracted:
    """Each (speed, command) held for ``hold_s`` at a constant speed, accel following after ``delay_s``."""
    rng = np.random.default_rng(seed)
    n_hold = int(hold_s / DT)
    speed = np.repeat([v for v in speeds for _ in commands], n_hold).astype(float)
    command = np.repeat([c for _ in speeds for c in commands], n_hold).astype(float)
    lag = round(delay_s / DT)
    delayed = np.concatenate((np.full(lag, command[0]), command[: len(command) - lag]))
    accel = _true_accel(speed, delayed) + rng.normal(0, noise, len(speed))
    t = np.arange(len(speed)) * DT
    segment = Segment("synthetic", t, speed, accel, np.zeros(len(t)), command, np.ones(len(t), dtype=bool))
    return Extracted([segment], "commands", "long_accel")


def test_fit_table_recovers_a_known_map():
    conf = CalibrationConf(speed_bin_edges_mps=(0.0, 4.0, 8.0, 12.0),
                           command_bins_pct=(-60.0, -30.0, -10.0, 0.0, 10.0, 30.0, 60.0))
    data = _synthetic((2.0, 6.0, 10.0), conf.command_bins_pct)
    result = fit_table(data, conf)
    assert result.delay_estimated and result.delay_s == pytest.approx(0.2, abs=0.03)
    assert result.table.speeds == (2.0, 6.0, 10.0)
    assert result.covered.all()
    for v in (2.0, 6.0, 10.0):
        for c in conf.command_bins_pct:
            assert result.table.inverse(v, c) == pytest.approx(float(_true_accel(v, c)), abs=0.03)
            assert result.table.lookup(v, float(_true_accel(v, c))) == pytest.approx(c, abs=1.0)
    assert 0 < result.residual_rms < 0.05  # white noise of 0.1 m/s^2, low-passed


def test_fit_table_makes_a_noisy_non_monotonic_row_strictly_monotonic():
    conf = CalibrationConf(speed_bin_edges_mps=(0.0, 4.0, 8.0), command_bins_pct=(-2.0, 0.0, 2.0, 4.0, 6.0),
                           delay_s=0.0, min_samples_per_cell=10)
    data = _synthetic((2.0, 6.0), conf.command_bins_pct, noise=0.0, delay_s=0.0)
    data.segments[0].accel[:] = np.where(data.segments[0].command == 2.0, -0.5, -0.1)  # a dip at 2 %
    result = fit_table(data, conf)
    for speed in result.table.speeds:
        accels = [a for s, a, _ in result.points if s == speed]
        assert np.all(np.diff(accels) > 0)


def test_fit_table_given_delay_is_used():
    conf = CalibrationConf(speed_bin_edges_mps=(0.0, 4.0, 8.0), command_bins_pct=(-30.0, 0.0, 30.0), delay_s=0.25)
    result = fit_table(_synthetic((2.0, 6.0), conf.command_bins_pct), conf)
    assert not result.delay_estimated and result.delay_s == 0.25


def test_fit_table_single_speed_is_an_error():
    conf = CalibrationConf(speed_bin_edges_mps=(0.0, 4.0, 8.0), command_bins_pct=(-30.0, 0.0, 30.0))
    with pytest.raises(CalibrationDataError, match="single speed only: only 0-4 m/s has two or more cells"):
        fit_table(_synthetic((2.0,), conf.command_bins_pct), conf)


def test_fit_table_too_little_data_is_an_error():
    conf = CalibrationConf(speed_bin_edges_mps=(0.0, 4.0, 8.0), command_bins_pct=(-30.0, 0.0, 30.0),
                           min_samples_per_cell=500)
    with pytest.raises(CalibrationDataError, match="too little data.*500 steady samples"):
        fit_table(_synthetic((2.0, 6.0), conf.command_bins_pct, hold_s=3.0), conf)


def test_fit_table_without_steady_data_is_an_error():
    conf = CalibrationConf(speed_bin_edges_mps=(0.0, 4.0, 8.0), command_bins_pct=(-30.0, 0.0, 30.0),
                           settle_time_s=2.0)
    with pytest.raises(CalibrationDataError, match="no steady samples"):
        fit_table(_synthetic((2.0, 6.0), conf.command_bins_pct, hold_s=1.5), conf)


# --- conf ---------------------------------------------------------------------


def test_conf_from_mapping_names_the_key():
    with pytest.raises(ConfigError, match=r"calibration_fit\.max_jerk: unknown key \(did you mean 'max_jerk_mps3'\?\)"):
        CalibrationConf.from_mapping({"max_jerk": 2.0})
    with pytest.raises(ConfigError, match="speed_bin_edges_mps: must be finite and strictly ascending"):
        CalibrationConf.from_mapping({"speed_bin_edges_mps": [0, 5, 5]})
    with pytest.raises(ConfigError, match="delay_s"):
        CalibrationConf.from_mapping({"delay_s": -1})
    assert CalibrationConf.from_mapping({"delay_s": 0.2, "min_samples_per_cell": 10}).delay_s == 0.2


def test_conf_from_yaml(tmp_path):
    path = tmp_path / "fit.yaml"
    path.write_text("calibration_fit:\n  filter_cutoff_hz: 2\n  command_bins_pct: [-50, 0, 50]\n")
    conf = CalibrationConf.from_yaml(path)
    assert conf.filter_cutoff_hz == 2.0 and conf.command_bins_pct == (-50.0, 0.0, 50.0)
    path.write_text("calibration:\n  filter_cutoff_hz: 2\n")
    with pytest.raises(ConfigError, match="calibration: unknown top-level key"):
        CalibrationConf.from_yaml(path)


def test_warnings_name_the_gaps_the_controller_will_hit():
    from dbw_bridge.calibrate.report import coverage_grid, gap_warnings, missing_cells

    conf = CalibrationConf(speed_bin_edges_mps=(0.0, 4.0, 8.0, 12.0, 16.0),
                           command_bins_pct=(-60.0, -30.0, 0.0, 30.0, 60.0), fill_gaps=False)
    data = _synthetic((2.0, 10.0), (-30.0, 0.0))  # no throttle, nothing at 6 m/s
    data.segments += _synthetic((14.0,), (0.0,)).segments  # one cell only at 14 m/s
    result = fit_table(data, conf)
    warnings = gap_warnings(result)
    assert "4-8 m/s: no table row; the controller interpolates between the neighbouring rows" in warnings
    assert any(w.startswith("the table ends at 10 m/s but control.vehicle_max_speed is 40 m/s") for w in warnings)
    assert any(w.startswith("row 2 m/s: the table holds no positive acceleration") for w in warnings)
    assert any(w.startswith("row 10 m/s: the lowest command in the table is -30 %") for w in warnings)
    assert any(w.startswith("row 10 m/s: the highest command in the table is 0 %") for w in warnings)
    assert "12-16 m/s: 1 covered cell(s): not in the table (a row needs two covered cells)" in warnings
    assert "12-16 m/s: no data at -60, -30, 30, 60 %" in missing_cells(result)
    assert "0-4 m/s: no data at -60, 30, 60 %" in missing_cells(result)
    grid = coverage_grid(result).splitlines()
    assert grid[0].split()[-5:] == ["-60", "-30", "0", "30", "60"]
    row = grid[1].split()[1:]  # 0-4 m/s: 4 s holds, minus the settling and the filter's smear
    assert row[0] == row[3] == row[4] == "." and all(150 < int(n) < 400 for n in row[1:3])
