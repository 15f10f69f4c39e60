"""A calibration drive without brake steps gives no table: one clear data error naming the row, not an
internal error (the loader refuses a table that cannot brake, docs/calibration.md "The table's rules")."""

from __future__ import annotations

import pytest
from test_fit import _synthetic

from dbw_bridge.calibrate import CalibrationConf, CalibrationDataError
from dbw_bridge.calibrate.fit import fit_table
from dbw_bridge.errors import DbwError


def test_a_drive_with_throttle_steps_only_is_a_data_error_naming_the_row():
    conf = CalibrationConf(speed_bin_edges_mps=(0.0, 4.0, 8.0), command_bins_pct=(0.0, 10.0, 30.0), delay_s=0.0,
                           min_samples_per_cell=10)
    with pytest.raises(CalibrationDataError, match=r"drive\.log: row at speed 2 m/s has no brake command: .*; drive "
                                                   r"brake steps \(negative commands\) at every speed") as caught:
        fit_table(_synthetic((2.0, 6.0), conf.command_bins_pct, noise=0.0), conf, source="drive.log")
    assert isinstance(caught.value, DbwError)  # the CLI's "error: ..." line and exit 2


def test_the_same_drive_with_brake_steps_gives_a_table():
    conf = CalibrationConf(speed_bin_edges_mps=(0.0, 4.0, 8.0), command_bins_pct=(-30.0, 0.0, 10.0, 30.0),
                           delay_s=0.0, min_samples_per_cell=10)
    result = fit_table(_synthetic((2.0, 6.0), conf.command_bins_pct, noise=0.0), conf, source="drive.log")
    assert result.table.speeds == (2.0, 6.0)
    assert all(result.table.lookup(v, result.table.accel_range(v)[0]) == -30.0 for v in result.table.speeds)
