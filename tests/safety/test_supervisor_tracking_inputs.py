"""What the supervisor tells the tracking monitor (Supervisor.outputs): the command along the road (the
controller's acceleration command minus the slope compensation it added, only when it added one) and,
while the throttle is applied, what the throttle was asked for. A car that does what it is told, on a
hill, with or without slope compensation, accelerating with the throttle, is no tracking fault.
Driven with the scripted reference car (cantools, bitwise CRC); the car follows the bridge's command.
"""

from __future__ import annotations

import math

from reference_car import CYCLE, engaged, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.physics import GRAVITY
from dbw_bridge.safety import DbwState, Fault

KMH = 3.6


def config_with(slope_offset: bool):
    doc = reference_document()
    doc.setdefault("control", {})["enable_slope_offset"] = slope_offset
    return config_from_mapping(doc, "slope.yaml")


def follow(h, seconds: float, pitch_deg: float, excess: float = 0.0) -> None:
    """The car does the bridge's acceleration command along the road, plus ``excess`` [m/s^2] (a
    calibration error), on a road of ``pitch_deg``; LONG_ACCEL the specific force that goes with it."""
    g_sin = GRAVITY * math.sin(math.radians(pitch_deg))
    for _ in range(round(seconds / CYCLE)):
        cmd = h.cycles[-1].command.accel_cmd
        slope = h.bridge.last_cycle.debug.slope_offset_compensation if h.bridge.config.control.enable_slope_offset \
            else 0.0
        accel = cmd - slope + excess  # what the command asks of the car along the road
        h.inputs.LONG_ACCEL = accel + g_sin
        h.inputs.VEH_SPEED = max(0.0, h.inputs.VEH_SPEED + accel * CYCLE * KMH)
        h.run(CYCLE)
        assert h.bridge.state == DbwState.ENGAGED, h.bridge.last_cycle.faults
        assert not h.bridge.last_cycle.faults & Fault.TRACKING


def test_holding_speed_downhill_with_slope_compensation_is_no_tracking_fault():
    h = engaged(Bridge(config_with(True)), 50.0, pitch_deg=-10.0)
    follow(h, 4.0, -10.0)
    assert h.bridge.last_cycle.debug.slope_offset_compensation < -1.0  # it did compensate


def test_holding_speed_uphill_without_slope_compensation_is_no_tracking_fault():
    # the controller adds no slope term, so nothing is to be taken off its command
    h = engaged(Bridge(config_with(False)), 50.0, pitch_deg=10.0)
    follow(h, 4.0, 10.0)
    assert h.bridge.last_cycle.debug.slope_offset_compensation > 1.0  # the slope it did not use


def test_a_car_within_the_margin_of_its_command_without_slope_compensation_is_no_fault():
    h = engaged(Bridge(config_with(False)), 50.0)
    follow(h, 4.0, 0.0, excess=0.7)


def test_accelerating_with_the_throttle_as_told_is_no_tracking_fault():
    # the released-throttle check must not judge a car whose throttle is applied
    h = engaged(Bridge(config_with(True)), 36.0)
    h.inputs.TARGET_SPEED = 70.0 / KMH
    follow(h, 4.0, 0.0)
    assert h.inputs.VEH_SPEED > 45.0  # it did accelerate
