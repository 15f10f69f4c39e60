"""CalibrationTable: Apollo's row-then-speed interpolation, clamping, validation, inverse."""

from __future__ import annotations

import logging
import math
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbw_bridge.control.calibration import CalibrationError, CalibrationTable

REPO = Path(__file__).resolve().parents[2]

# Two irregular rows: speed 0 has three points, speed 10 has four.
POINTS = [
    (0.0, -2.0, -50.0), (0.0, 0.0, 0.0), (0.0, 2.0, 50.0),
    (10.0, -2.0, -60.0), (10.0, -0.5, 0.0), (10.0, 1.0, 40.0), (10.0, 2.0, 100.0),
]


@pytest.fixture
def table() -> CalibrationTable:
    return CalibrationTable.from_points(reversed(POINTS))


def test_lookup_inside_a_row_is_linear_in_acceleration(table: CalibrationTable) -> None:
    assert table.lookup(0.0, 1.0) == pytest.approx(25.0)
    assert table.lookup(10.0, 1.0) == pytest.approx(40.0)
    assert table.lookup(10.0, 0.0) == pytest.approx(40.0 * 0.5 / 1.5)


def test_lookup_between_rows_is_linear_in_speed(table: CalibrationTable) -> None:
    assert table.lookup(5.0, 1.0) == pytest.approx((25.0 + 40.0) / 2)
    # row 0 gives -25, row 10 gives -60 + 60 * (1 / 1.5) = -20
    assert table.lookup(2.5, -1.0) == pytest.approx(0.75 * -25.0 + 0.25 * -20.0)


def test_lookup_clamps_at_the_edges(table: CalibrationTable) -> None:
    assert table.lookup(5.0, 3.0) == pytest.approx((50.0 + 100.0) / 2)
    assert table.lookup(-1.0, 1.0) == pytest.approx(25.0)
    assert table.lookup(20.0, -5.0) == pytest.approx(-60.0)
    assert table.lookup(99.0, 99.0) == pytest.approx(100.0)


def test_coast_acceleration_and_range(table: CalibrationTable) -> None:
    assert table.coast_acceleration(0.0) == pytest.approx(0.0)
    assert table.coast_acceleration(10.0) == pytest.approx(-0.5)
    assert table.coast_acceleration(5.0) == pytest.approx(-0.25)
    assert table.accel_range(5.0) == pytest.approx((-2.0, 2.0))


def test_inverse_by_hand(table: CalibrationTable) -> None:
    assert table.inverse(5.0, 32.5) == pytest.approx(1.0)
    assert table.inverse(10.0, 0.0) == pytest.approx(-0.5)
    assert table.inverse(5.0, 1000.0) == pytest.approx(2.0)
    assert table.inverse(5.0, -1000.0) == pytest.approx(-2.0)


@given(st.floats(-5.0, 15.0), st.floats(-1.99, 1.99))
def test_inverse_undoes_lookup(speed: float, accel: float) -> None:
    table = CalibrationTable.from_points(POINTS)
    assert table.inverse(speed, table.lookup(speed, accel)) == pytest.approx(accel, abs=1e-9)


@given(st.floats(-5.0, 15.0), st.floats(-3.0, 3.0), st.floats(0.0, 1.0))
def test_lookup_is_monotonic_in_acceleration(speed: float, accel: float, more: float) -> None:
    table = CalibrationTable.from_points(POINTS)
    assert table.lookup(speed, accel + more) >= table.lookup(speed, accel)


@pytest.mark.parametrize(
    ("points", "message"),
    [
        ([], "empty"),
        ([(0.0, 0.0, 0.0), (0.0, math.nan, 1.0)], "non-finite"),
        ([(0.0, 0.0, 0.0), (0.0, 1.0, math.inf)], "non-finite"),
        ([(0.0, 0.0, 0.0), (0.0, 1.0, 10.0), (5.0, 0.0, 0.0)], "row at speed 5.0 m/s has 1 point"),
        ([(0.0, 0.0, 0.0), (0.0, 1.0, 10.0), (0.0, 2.0, 5.0)], "strictly increase"),
        ([(0.0, 0.0, 0.0), (0.0, 1.0, 0.0)], "strictly increase"),
        ([(0.0, 0.0, 0.0), (0.0, 0.0, 10.0)], "duplicate"),
        ([(0.0, 0.0)], "expected"),
    ],
)
def test_invalid_tables_are_refused_with_a_clear_message(points, message: str) -> None:
    with pytest.raises(CalibrationError, match=message):
        CalibrationTable.from_points(points)


def test_from_csv(tmp_path: Path) -> None:
    path = tmp_path / "cal.csv"
    path.write_text("speed_mps,accel_mps2,command_pct\n"
                    + "".join(f"{s},{a},{c}\n" for s, a, c in POINTS))
    table = CalibrationTable.from_csv(path)
    assert table.lookup(5.0, 1.0) == pytest.approx(32.5)
    assert table.speeds == (0.0, 10.0)
    assert table.points() == sorted(POINTS, key=lambda p: (p[0], p[1]))


def test_from_csv_names_file_and_line(tmp_path: Path) -> None:
    path = tmp_path / "cal.csv"
    path.write_text("speed_mps,accel_mps2,command_pct\n0,0,0\n0,abc,1\n")
    with pytest.raises(CalibrationError, match=r"cal\.csv:3"):
        CalibrationTable.from_csv(path)
    path.write_text("speed,accel,command\n0,0,0\n")
    with pytest.raises(CalibrationError, match="missing speed_mps"):
        CalibrationTable.from_csv(path)


def test_coverage_warning(table: CalibrationTable, caplog: pytest.LogCaptureFixture) -> None:
    with caplog.at_level(logging.WARNING):
        assert table.check_coverage(30.0) is False
    assert "up to 10.0 m/s" in caplog.text
    caplog.clear()
    assert table.check_coverage(10.0) is True
    assert caplog.text == ""


def test_shipped_reference_table_is_valid_and_covers_40_mps() -> None:
    table = CalibrationTable.from_csv(REPO / "configs" / "calibration_reference.csv")
    assert table.check_coverage(40.0)
    for speed in table.speeds:
        low, high = table.accel_range(speed)
        assert low <= -6.0 + 1e-9 and high >= 1.0
        assert table.lookup(speed, low) == pytest.approx(-100.0)
        assert -0.6 < table.coast_acceleration(speed) < 0.25  # idle creep: positive at a crawl
