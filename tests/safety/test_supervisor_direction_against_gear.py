"""DIRECTION against the gear (``direction_check``): a car reported rolling forwards in REVERSE, or
backwards in DRIVE, above ``standstill_speed`` is implausible; at the standstill speed itself it is not
judged (the car is standing). Driven with the scripted reference car (1.8 km/h is exactly 0.5 m/s)."""

from __future__ import annotations

import pytest
from reference_car import Harness, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import Fault

FORWARD, BACKWARD = 1, 2
REVERSE, DRIVE = 1, 3


@pytest.fixture(scope="module")
def config():
    return load_reference_config()


def implausible(config, kmh: float, direction: int, gear: int) -> bool:
    h = Harness(Bridge(config))
    h.inputs.VEH_SPEED, h.inputs.DIRECTION, h.inputs.GEAR_STATE = kmh, direction, gear
    h.run(0.2)
    return bool(h.bridge.last_cycle.faults & Fault.IMPLAUSIBLE)


@pytest.mark.parametrize("direction, gear", [(FORWARD, REVERSE), (BACKWARD, DRIVE)])
def test_rolling_against_the_gear_is_implausible(config, direction, gear):
    assert implausible(config, 36.0, direction, gear)
    assert not implausible(config, 36.0, direction, {REVERSE: DRIVE, DRIVE: REVERSE}[gear])


@pytest.mark.parametrize("direction, gear", [(FORWARD, REVERSE), (BACKWARD, DRIVE)])
def test_at_exactly_the_standstill_speed_the_direction_is_not_judged(config, direction, gear):
    assert config.safety.standstill_speed == 0.5  # 1.8 km/h
    assert not implausible(config, 1.8, direction, gear)
    assert implausible(config, 1.81, direction, gear)


def test_direction_standstill_is_judged_above_walking_pace_not_at_it():
    config = load_reference_config()  # DIRECTION_STANDSTILL_SPEED: 2 m/s, exactly 7.2 km/h
    standstill = 0
    assert not implausible(config, 7.2, standstill, DRIVE)
    assert implausible(config, 7.21, standstill, DRIVE)
