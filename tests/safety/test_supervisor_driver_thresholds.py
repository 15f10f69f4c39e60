"""The driver's pedals override *above* their thresholds (``driver_brake_override_pct``,
``driver_throttle_override_pct``: at the threshold itself, not yet); an override's flag comes on top of
the faults found before it; a gear report that is not in use is recorded as "invalid" (what status and
replay show). Driven with the scripted reference car (pedal signals in 0.5 % steps, so the thresholds
are exact)."""

from __future__ import annotations

import pytest
from reference_car import Harness, cruising, load_reference_config

from dbw_bridge.safety import DbwState, Fault


@pytest.fixture(scope="module")
def config():
    return load_reference_config()


def ready(config) -> Harness:
    h = cruising(config)
    h.run(0.3)
    assert h.bridge.state == DbwState.READY
    return h


@pytest.mark.parametrize("pedal, threshold", [("BRAKE_PEDAL_DRIVER", "driver_brake_override_pct"),
                                              ("THROTTLE_PEDAL_DRIVER", "driver_throttle_override_pct")])
def test_a_pedal_at_its_threshold_is_no_override_and_half_a_percent_more_is(config, pedal, threshold):
    level = getattr(config.safety, threshold)
    h = ready(config)
    setattr(h.inputs, pedal, level)
    h.run(0.1)
    assert not h.bridge.last_cycle.faults & Fault.DRIVER_OVERRIDE
    assert h.bridge.state == DbwState.READY
    setattr(h.inputs, pedal, level + 0.5)
    h.run(0.05)
    assert h.bridge.last_cycle.faults & Fault.DRIVER_OVERRIDE


def test_an_override_adds_its_flag_to_a_timeout(config):
    h = ready(config)
    h.silenced.add("VEHICLE_SPEED_RPT")
    h.inputs.BRAKE_PRESSED = 1
    h.run(0.2)
    faults = h.bridge.last_cycle.faults
    assert faults & Fault.SPEED_TIMEOUT and faults & Fault.DRIVER_OVERRIDE


def test_a_gear_report_not_in_use_is_recorded_as_invalid(config):
    h = ready(config)
    assert h.bridge.last_cycle.gear == "drive"
    h.silenced.add("GEAR_RPT")
    h.run(0.3)
    assert h.bridge.last_cycle.faults & Fault.GEAR_TIMEOUT
    assert h.bridge.last_cycle.gear == "invalid"


def test_a_gear_that_is_not_reported_is_a_timeout_not_a_mismatch(config):
    h = ready(config)
    h.silenced.add("GEAR_RPT")
    h.run(0.3)
    faults = h.bridge.last_cycle.faults
    assert faults & Fault.GEAR_TIMEOUT and not faults & Fault.GEAR_MISMATCH


def test_a_gear_mismatch_adds_its_flag_to_a_timeout(config):
    h = ready(config)
    h.silenced.add("VEHICLE_SPEED_RPT")
    h.inputs.GEAR_STATE = 1  # REVERSE against a forward target
    h.run(0.2)
    faults = h.bridge.last_cycle.faults
    assert faults & Fault.SPEED_TIMEOUT and faults & Fault.GEAR_MISMATCH
