"""The calibration table must be able to brake at every speed (the red team's finding of session 7).

A table without a brake command was accepted: every row's zero crossing (the coast acceleration the
controller picks the pedal from) sat at the row's lowest acceleration, so a deceleration inside the row
was looked up as throttle. The loader now refuses, per row, a lowest acceleration that is no deceleration
and a command there that is no brake; a row that cannot command throttle is accepted with a warning
(the car coasts or brakes there: slower than asked, no hazard). docs/calibration.md, "The table's rules".
"""

from __future__ import annotations

import csv
import dataclasses
import logging
from pathlib import Path

import pytest
from hypothesis import given
from hypothesis import strategies as st
from paths import REFERENCE_CONFIG, REPO
from reference_car import reference_document

from dbw_bridge.config import config_from_mapping, load_config
from dbw_bridge.control.calibration import CalibrationError, CalibrationTable
from dbw_bridge.control.conf import LonControllerConf
from dbw_bridge.control.longitudinal import LonController
from dbw_bridge.control.types import LonState, LonTarget
from dbw_bridge.errors import ConfigError

#: Two rows that can brake and drive: the base the refused tables below are made from.
GOOD = [
    (0.0, -3.0, -60.0), (0.0, 0.0, 0.0), (0.0, 2.0, 50.0),
    (10.0, -3.0, -60.0), (10.0, -0.5, 0.0), (10.0, 2.0, 100.0),
]


def _with_row(speed: float, row: list[tuple[float, float]]) -> list[tuple[float, float, float]]:
    return [p for p in GOOD if p[0] != speed] + [(speed, a, c) for a, c in row]


def _write_csv(path: Path, points) -> Path:
    with path.open("w", newline="") as out:
        writer = csv.writer(out)
        writer.writerow(("speed_mps", "accel_mps2", "command_pct"))
        writer.writerows(points)
    return path


@pytest.mark.parametrize(
    ("points", "message"),
    [
        # throttle only: the lowest command of every row is positive
        ([(s, a, c + 60.0) for s, a, c in GOOD],
         r"<points>: row at speed 0 m/s has no brake command: at its strongest deceleration, -3 m/s\^2, "
         r"the command is 0 % \(a brake is negative\)"),
        # one row of two cannot brake: it is the one named
        (_with_row(10.0, [(-3.0, 5.0), (2.0, 100.0)]),
         r"row at speed 10 m/s has no brake command: at its strongest deceleration, -3 m/s\^2, the command is 5 %"),
        # 0 % is no brake either (coasting)
        (_with_row(10.0, [(-1.0, 0.0), (2.0, 100.0)]), r"row at speed 10 m/s has no brake command"),
        # a row that believes no brake slows the car: its lowest acceleration is not below 0
        (_with_row(10.0, [(0.0, -40.0), (2.0, 100.0)]),
         r"row at speed 10 m/s covers no deceleration: its lowest acceleration is 0 m/s\^2 \(command -40 %\)"),
        # a table that covers no deceleration at all
        ([(s, a + 4.0, c) for s, a, c in GOOD], r"row at speed 0 m/s covers no deceleration: .* is 1 m/s\^2"),
    ],
    ids=["throttle-only", "one-row-without-brake", "zero-is-no-brake", "row-without-deceleration",
         "no-deceleration-at-all"],
)
def test_a_table_that_cannot_brake_is_refused_naming_the_row(points, message: str) -> None:
    with pytest.raises(CalibrationError, match=message):
        CalibrationTable.from_points(points)


def test_the_csv_loader_names_the_file_and_the_row(tmp_path: Path) -> None:
    path = _write_csv(tmp_path / "no_brake.csv", _with_row(10.0, [(-3.0, 2.0), (2.0, 100.0)]))
    with pytest.raises(CalibrationError, match=r"no_brake\.csv: row at speed 10 m/s has no brake command"):
        CalibrationTable.from_csv(path)


def test_a_config_with_a_table_that_cannot_brake_is_refused(tmp_path: Path) -> None:
    """The reference table shifted by +100 %: on the old loader it drove; the bridge gave 80 % of throttle to
    a car asked to slow from 36 km/h at -1 m/s^2 (until the tracking monitor saw it)."""
    with (REPO / "configs" / "calibration_reference.csv").open() as stream:
        shifted = [(r["speed_mps"], r["accel_mps2"], float(r["command_pct"]) + 100.0) for r in csv.DictReader(stream)]
    doc = reference_document()
    doc["calibration"] = str(_write_csv(tmp_path / "shifted.csv", shifted))
    with pytest.raises(ConfigError, match=r"shifted\.yaml: calibration: .*shifted\.csv: row at speed 0 m/s has no "
                                          r"brake command: at its strongest deceleration, -6\.0781 m/s\^2"):
        config_from_mapping(doc, "shifted.yaml")


def test_a_table_that_cannot_drive_loads_with_a_warning_and_gives_no_more_than_the_deadzone(
        caplog: pytest.LogCaptureFixture) -> None:
    """The mirror case: brake and coast only. The car is slower than asked, which is no hazard."""
    points = _with_row(10.0, [(-3.0, -60.0), (-0.5, -5.0)])
    with caplog.at_level(logging.WARNING):
        table = CalibrationTable.from_points(points, source="brake_only.csv")
    assert "brake_only.csv has no throttle command in its row(s) at 10 m/s" in caplog.text
    conf = dataclasses.replace(LonControllerConf(), vehicle_max_speed=10.0)
    ctl = LonController(conf, table)
    ctl.engage()
    throttles = [ctl.compute(LonState(speed_mps=10.0, accel_mps2=0.0), LonTarget(speed_mps=15.0, accel_mps2=2.0), 0.01).throttle_pct
                 for _ in range(300)]
    assert max(throttles) <= conf.throttle_deadzone
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        CalibrationTable.from_points(GOOD)
    assert caplog.text == ""


def test_the_bundled_and_the_generated_tables_load() -> None:
    """The shipped reference table (and every config that names a table) passes the rules."""
    table = CalibrationTable.from_csv(REPO / "configs" / "calibration_reference.csv")
    assert all(table.lookup(v, table.accel_range(v)[0]) == -100.0 for v in table.speeds)
    assert load_config(REFERENCE_CONFIG).calibration is not None


_ROW = st.lists(st.tuples(st.integers(-60, 40), st.integers(-100, 100)), min_size=2, max_size=6,
                unique_by=lambda p: p[0])


@given(st.lists(_ROW, min_size=1, max_size=4), st.floats(-5.0, 50.0))
def test_an_accepted_table_brakes_at_its_strongest_deceleration_at_every_speed(rows, speed: float) -> None:
    """Any table the loader takes gives a brake command for the lowest acceleration it covers, at any speed
    (between rows and beyond them too); it refuses exactly the tables with a row that cannot brake."""
    points = []
    for i, row in enumerate(rows):
        accels = sorted(a / 10.0 for a, _ in row)
        commands = sorted({c for _, c in row})
        if len(commands) < len(accels):  # keep the rows well formed: strictly increasing commands
            return
        points += [(10.0 * i, a, float(c)) for a, c in zip(accels, commands)]
    can_brake = all(min(a for a, _ in row) < 0 and min(c for _, c in row) < 0 for row in rows)
    try:
        table = CalibrationTable.from_points(points)
    except CalibrationError as error:
        assert not can_brake, error
        return
    assert can_brake
    low, _ = table.accel_range(speed)
    assert low < 0.0
    assert table.lookup(speed, low) < 0.0
    assert table.coast_acceleration(speed) > low
