"""The supervisor hands the cross-check what the car reports: a pitch that drifts away from the truth
slowly enough for the rate check (on a flat road, LONG_ACCEL and the speed say 0 deg) is caught by the
pitch-against-LONG_ACCEL cross-check alone, and a speed report that freezes while LONG_ACCEL says the car
accelerates by the speed-against-LONG_ACCEL check. Driven with the scripted reference car, engaged."""

from __future__ import annotations

from reference_car import CYCLE, engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState, Fault


def test_a_pitch_drifting_at_a_plausible_rate_on_a_flat_road_is_caught_by_the_cross_check():
    config = load_reference_config()
    h = engaged(Bridge(config), 72.0)
    rate = 0.25 * config.safety.max_pitch_rate  # [deg/s]: far below what the rate check judges
    for k in range(400):
        h.inputs.PITCH_ANGLE = min(8.0, rate * k * CYCLE)
        cycle = h.run(CYCLE)[0]
        if cycle.state != DbwState.ENGAGED:
            break
    assert h.bridge.last_cycle.faults & Fault.IMPLAUSIBLE
    assert h.bridge.state == DbwState.SAFE_STOP
    assert k * CYCLE < 1.5  # 8 deg reached at 0.53 s


def test_a_frozen_speed_while_the_accelerometer_says_the_car_speeds_up_is_caught():
    config = load_reference_config()
    h = engaged(Bridge(config), 72.0)
    h.inputs.LONG_ACCEL = 1.5  # the car accelerates (flat road: specific force = acceleration)
    for k in range(300):  # the speed report stays at 72 km/h
        cycle = h.run(CYCLE)[0]
        if cycle.state != DbwState.ENGAGED:
            break
    assert h.bridge.last_cycle.faults & Fault.IMPLAUSIBLE
    assert k * CYCLE < 2.0
