"""At standstill only a *braking* command counts as 0 (the car cannot decelerate below 0 m/s); a launch
command, however small, is expected as itself: a car held at standstill against it does less than it was
told (the average goes negative, no fault). Kills `tracking.update` 29 (every command below 1 m/s^2
counted as 0 at standstill).
"""

from __future__ import annotations

import pytest

from dbw_bridge.safety.tracking import TrackingMonitor

DT = 0.1
TIME = 1.0  # tracking_time: the average's gain per cycle is DT / TIME
GAIN = DT / TIME
STANDSTILL = 0.5


def held(command: float, speed: float, cycles: int) -> list[float]:
    """The command-check average of a car held at ``speed`` (at or below standstill) for ``cycles``."""
    m = TrackingMonitor(margin=1.0, time=TIME, lag=0.2, standstill_speed=STANDSTILL)
    m.command(command, command if command > 0.0 else None)
    assert m.update(DT, speed) is False  # the first speed: nothing to compare yet
    errors = []
    for _ in range(cycles):
        assert m.update(DT, speed) is False  # doing less than told is no fault
        errors.append(m.error)
    return errors


@pytest.mark.parametrize("launch", [0.2, 0.5, 0.99])
def test_a_launch_command_at_standstill_is_expected_as_itself(launch):
    # measured 0, expected `launch`: error_n = -launch * (1 - (1 - gain)^n)
    errors = held(launch, 0.0, 20)
    for n, error in enumerate(errors, start=1):
        assert error == pytest.approx(-launch * (1.0 - (1.0 - GAIN) ** n), rel=1e-9)


def test_a_launch_command_at_exactly_the_standstill_speed_is_expected_as_itself():
    errors = held(0.5, STANDSTILL, 10)
    assert errors[-1] == pytest.approx(-0.5 * (1.0 - (1.0 - GAIN) ** 10), rel=1e-9)


@pytest.mark.parametrize("braking", [-0.2, -0.99, -3.0])
def test_a_braking_command_at_standstill_counts_as_zero(braking):
    assert held(braking, 0.0, 20) == [0.0] * 20
