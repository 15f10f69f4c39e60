"""The reference calibration table generator (open-loop steps on the vehicle model)."""

from __future__ import annotations

import pytest

from dbw_bridge.control.calibration import CalibrationTable
from dbw_bridge.sim.calibration_gen import generate_table, measure_point, table_csv, write_table
from dbw_bridge.sim.vehicle_model import VehicleParams, steady_state_accel

P = VehicleParams()


def test_open_loop_measurement_equals_the_steady_state():
    for speed, command in ((10.0, 40.0), (20.0, -30.0), (0.1, 0.0)):
        assert measure_point(P, speed, command) == pytest.approx(steady_state_accel(P, speed, command), abs=1e-4)


def test_a_too_short_settle_time_is_caught_by_the_self_check():
    # Held for less than the dead time, the throttle has not moved: the point would be wrong.
    with pytest.raises(AssertionError, match="disagrees with the steady state"):
        generate_table(speeds=[10.0], commands=[0.0, 50.0], settle_s=0.05)


def test_rows_are_strictly_monotonic_and_load(tmp_path):
    points = generate_table(speeds=[0.0, 5.0, 20.0])
    rows = {}
    for speed, accel, command in points:
        rows.setdefault(speed, []).append((accel, command))
    assert sorted(rows) == [0.0, 5.0, 20.0]
    for row in rows.values():
        accels = [a for a, _ in row]
        commands = [c for _, c in row]
        assert accels == sorted(accels) and len(set(accels)) == len(accels)
        assert commands == sorted(commands) and commands[0] == -100.0 and commands[-1] == 100.0
        assert 0.0 in commands  # coasting is always a point
    # Inside the throttle deadzone nothing changes, so at 20 m/s the first throttle point is above it.
    throttle_20 = [c for a, c in rows[20.0] if c > 0]
    assert throttle_20[0] > P.throttle_deadzone_pct
    path = tmp_path / "table.csv"
    write_table(points, path)
    table = CalibrationTable.from_csv(path)
    assert table.speeds == (0.0, 5.0, 20.0)
    # The table inverts the model: the command it gives reproduces the acceleration.
    for accel in (-3.0, -0.5, 0.5, 1.5):
        command = table.lookup(20.0, accel)
        assert steady_state_accel(P, 20.0, command) == pytest.approx(accel, abs=0.02)


def test_csv_text():
    text = table_csv([(0.0, -6.07812, -100.0), (0.0, 0.1719, 0.0)])
    assert text == "speed_mps,accel_mps2,command_pct\n0,-6.0781,-100\n0,0.1719,0\n"
