"""The tracking monitor's lagged command and its standstill rule (safety/tracking.py).

The command check compares the measured acceleration with the larger of the command and a first-order
lag of it (``tracking_lag``, its gain per cycle bounded by 1); at standstill (speed at or below
``standstill_speed``) a braking command counts as 0. Times to trip are bounded with the documented
formula ``tracking_time * ln(X / (X - tracking_margin))`` for an excess ``X`` (docs/safety.md).
"""

from __future__ import annotations

import math

from dbw_bridge.safety import SafetyConf
from dbw_bridge.safety.tracking import TrackingMonitor

CONF = SafetyConf()
DT = 0.01


def monitor() -> TrackingMonitor:
    return TrackingMonitor(CONF.tracking_margin, CONF.tracking_time, CONF.tracking_lag, CONF.standstill_speed,
                           CONF.coast_margin, CONF.coast_check_speed, CONF.max_pitch)


def first_trip(seconds: float, commanded, actual, v: float, slope: float = 0.0) -> float | None:
    """The car told ``commanded(t)`` along the road and doing ``actual(t)`` from speed ``v``, on a road
    whose ``slope`` is g*sin(pitch), 10 ms cycles; the throttle asked for ``commanded + slope`` when that
    is positive, else released. The time of the first tracking fault, or None."""
    m = monitor()
    for k in range(round(seconds / DT)):
        t = k * DT
        if m.update(DT, v, slope):
            return t
        accel = commanded(t)
        drive = accel + slope
        m.command(accel, drive if drive > 0.0 else None)
        v = max(0.0, v + actual(t) * DT)
    return None


def time_to_trip(excess: float) -> float:
    return CONF.tracking_time * math.log(excess / (excess - CONF.tracking_margin))


def test_a_car_that_keeps_accelerating_is_seen_once_the_earlier_higher_command_has_lagged_away():
    # uphill (g*sin(pitch) = 2 m/s^2, the throttle still applied: the released-throttle check does not
    # judge): +2 m/s^2 along the road for 2 s, the car follows; then -1, and the car keeps doing +2 (a
    # throttle that does not let go): once the lag of the +2 has decayed, an excess of 3
    t = first_trip(8.0, lambda t: 2.0 if t < 2.0 else -1.0, lambda t: 2.0, v=5.0, slope=2.0)
    assert t is not None and 2.0 < t < 2.0 + 3 * CONF.tracking_lag + time_to_trip(3.0)


def test_a_car_that_does_at_once_what_its_rising_command_asks_never_trips():
    # steps between -3 and +2 m/s^2 every 2 s; a quick actuator follows both at once: no fault (the
    # command is compared with the larger of the command and its lag, not with the lag alone)
    commanded = lambda t: 2.0 if int(t / 2) % 2 == 0 else -3.0  # noqa: E731
    assert first_trip(12.0, commanded, commanded, v=30.0) is None


def test_a_cycle_longer_than_the_lag_takes_the_new_command_and_no_more():
    # braking at -3 m/s^2, then the command rises to +2 and the next cycle comes 0.8 s later (a slow
    # shell): the car is expected to do +2, not more; 2 m/s^2 beyond it is a fault at once
    for actual, trips in ((2.0, False), (4.0, True)):
        m = monitor()
        v = 20.0
        m.command(-3.0)
        assert not m.update(DT, v)
        for _ in range(100):
            m.command(-3.0)
            v += -3.0 * DT
            assert not m.update(DT, v)
        m.command(2.0, 2.0)
        assert m.update(0.8, v + actual * 0.8) is trips, actual


def test_a_brake_that_fails_at_walking_pace_is_seen_by_the_command_check():
    # 1.5 m/s: above standstill, below coast_check_speed (the released-throttle check does not judge);
    # braking at -2 m/s^2 asked, the car gains 1 m/s^2: an excess of 3
    t = first_trip(3.0, lambda t: -2.0, lambda t: 1.0, v=1.5)
    assert t is not None and t <= time_to_trip(3.0) + 2 * DT


def test_a_car_held_at_exactly_the_standstill_speed_is_at_standstill():
    # "at or below standstill_speed": a braking command cannot be followed there, and counts as 0
    assert first_trip(5.0, lambda t: -2.0, lambda t: 0.0, v=CONF.standstill_speed) is None
    assert first_trip(5.0, lambda t: -2.0, lambda t: 0.0, v=CONF.standstill_speed + 0.01) is not None


def test_a_standstill_gives_no_credit_to_a_throttle_that_sticks_while_the_car_is_held():
    # held for 3 s with a braking command (counted as 0: no error builds up either way), then the car is
    # pushed at 2.6 m/s^2: the excess is at least 2.6 from the first cycle, so it trips no later than the
    # documented time for 2.6
    push = 2.6
    t = first_trip(6.0, lambda t: -0.5, lambda t: 0.0 if t < 3.0 else push, v=0.0)
    assert t is not None and 3.0 < t <= 3.0 + time_to_trip(push) + 2 * DT


# -- the margins and the check speed are exclusive bounds ("by more than", "above") ---------------------
# One cycle of 1 s, longer than tracking_time: the averages take the cycle's value exactly (gain bounded
# by 1), so the excess can be put exactly on a bound (binary-exact speeds).


def one_long_cycle(v0: float, v1: float, accel: float, drive: float | None) -> tuple[TrackingMonitor, bool]:
    """The monitor after a reference cycle at ``v0`` and one of 1 s to ``v1``, and whether it tripped."""
    m = monitor()
    m.command(accel, drive)
    assert not m.update(DT, v0, 0.0)  # the reference speed
    m.command(accel, drive)
    return m, m.update(1.0, v1, 0.0)


def test_an_excess_of_exactly_the_tracking_margin_is_no_fault_and_a_hair_more_is():
    # throttle applied (the released-throttle check does not judge); the command 0, the car +1.5 m/s^2
    assert CONF.tracking_margin == 1.5
    at, tripped = one_long_cycle(10.0, 11.5, 0.0, 0.5)
    assert at.error == 1.5 and not tripped
    assert one_long_cycle(10.0, 11.5 + 1e-9, 0.0, 0.5)[1]


def test_a_push_of_exactly_the_coast_margin_is_no_fault_and_a_hair_more_is():
    # throttle released on a flat road, 0.5 m/s^2 gained that nothing explains
    assert CONF.coast_margin == 0.5
    at, tripped = one_long_cycle(10.0, 10.5, 0.0, None)
    assert at.coast_error == 0.5 and not tripped
    assert one_long_cycle(10.0, 10.5 + 1e-9, 0.0, None)[1]


def test_the_released_check_judges_above_the_check_speed_not_at_it():
    # released, +1 m/s^2 on a flat road (twice the coast margin, within the command check's margin)
    assert CONF.coast_check_speed == 3.0
    at, tripped = one_long_cycle(2.0, 3.0, -0.2, None)
    assert at.coast_error == 0.0 and not tripped
    assert one_long_cycle(2.0 + 1e-9, 3.0 + 1e-9, -0.2, None)[1]
