"""The range check on arrival (safety/samples.py) is a closed range: a value on a bound is plausible.

Bounds a decoded value can sit on exactly: ``max_speed_jump_accel`` for TARGET_ACCEL (15 m/s^2, raw
15000 at 0.001) and, for an accelerometer configured as ``kinematic``, +/- ``max_speed_jump_accel`` for
LONG_ACCEL. Frames built with cantools and a bitwise CRC (reference_car); the verdict read from the
supervisor's samples and, engaged, from the fault flags.
"""

from __future__ import annotations

import pytest
from reference_car import Harness, engaged, load_reference_config, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState, Fault


@pytest.fixture(scope="module")
def config():
    return load_reference_config()


def verdict(bridge: Bridge, message: str, role: str, **signals: float) -> bool:
    """The on-arrival verdict of ``role`` in one ``message`` frame carrying ``signals``."""
    h = Harness(bridge)
    for name, value in signals.items():
        setattr(h.inputs, name, value)
    bridge.on_frame(h.frame(message), 0.0)
    assert bridge.last_values[role] == pytest.approx(next(iter(signals.values())))
    return bridge.supervisor.samples.ok[role]


def test_a_target_accel_of_exactly_max_speed_jump_accel_is_followed(config):
    top = config.safety.max_speed_jump_accel
    assert top == 15.0
    assert verdict(Bridge(config), "LON_TARGET", "target_accel", TARGET_ACCEL=top)
    assert not verdict(Bridge(config), "LON_TARGET", "target_accel", TARGET_ACCEL=top + 0.001)
    h = engaged(Bridge(config), 36.0)
    h.inputs.TARGET_ACCEL = top
    h.run(0.05)
    assert h.bridge.state == DbwState.ENGAGED
    assert not h.bridge.last_cycle.faults & Fault.IMPLAUSIBLE


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_kinematic_long_accel_of_exactly_its_bound_is_plausible(sign):
    doc = reference_document()
    doc["inputs"]["long_accel"]["kind"] = "kinematic"  # the acceleration itself: bounded without g
    config = config_from_mapping(doc, "kinematic.yaml")
    bound = config.safety.max_speed_jump_accel
    assert verdict(Bridge(config), "IMU_RPT", "long_accel", LONG_ACCEL=sign * bound, IMU_VALID=1)
    assert not verdict(Bridge(config), "IMU_RPT", "long_accel", LONG_ACCEL=sign * (bound + 0.001), IMU_VALID=1)
