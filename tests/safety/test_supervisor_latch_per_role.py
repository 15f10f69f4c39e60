"""The plausibility latch is per input: an implausible sample keeps its own input out of use for
``fault_hold`` (and raises IMPLAUSIBLE), not the other inputs, and each input's hold ends exactly
``fault_hold`` after its own last implausible sample, whatever another input's latch is doing. A fresh
sample is fresh up to and including its timeout. Driven with the scripted reference car; times
binary-exact where a boundary is tested."""

from __future__ import annotations

import math

import pytest
from reference_car import Harness, cruising, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import Fault


@pytest.fixture(scope="module")
def config():
    return load_reference_config()


def ready_at_36_kmh(config) -> Harness:
    h = cruising(config)
    h.inputs.TARGET_ACCEL = 0.5
    return h


def until(h: Harness, t: float) -> None:
    """Run the car up to and including the cycle at ``t``."""
    h.run(t - h.tick * 0.01 + 0.01)
    assert h.bridge.last_cycle.time == t


def test_an_implausible_target_keeps_only_the_target_out_of_use(config):
    h = ready_at_36_kmh(config)
    until(h, 1.0)
    h.inputs.TARGET_ACCEL = 20.0  # beyond max_speed_jump_accel: implausible
    h.run(0.02)  # one LON_TARGET frame carries it
    h.inputs.TARGET_ACCEL = 0.5
    h.run(0.5)  # plausible again, but within fault_hold
    record = h.bridge.last_cycle
    assert record.faults & Fault.IMPLAUSIBLE
    assert record.target_accel == 0.0  # latched: not in use
    assert record.speed == pytest.approx(10.0)  # every other input still in use
    assert record.target_speed == pytest.approx(10.0)
    assert record.gear == "drive"


def test_each_input_is_usable_again_exactly_fault_hold_after_its_own_last_implausible_sample(config):
    h = ready_at_36_kmh(config)
    hold = config.safety.fault_hold
    assert hold == 1.0
    until(h, 1.99)
    h.inputs.TARGET_ACCEL = 20.0  # in the LON_TARGET frame at t = 2.0 only
    until(h, 2.0)
    h.inputs.TARGET_ACCEL = 0.5
    until(h, 2.49)
    h.inputs.IMU_VALID = 0  # the IMU frame at 2.5: pitch and long_accel latched until 3.5
    until(h, 2.5)
    h.inputs.IMU_VALID = 1
    until(h, 2.99)
    assert h.bridge.last_cycle.target_accel == 0.0  # 0.99 s after: still latched
    until(h, 3.0)
    record = h.bridge.last_cycle
    assert record.target_accel == pytest.approx(0.5)  # exactly fault_hold after its last bad sample
    assert record.faults & Fault.IMPLAUSIBLE  # the IMU's latch goes on
    assert record.pitch == 0.0 and not math.isnan(record.speed)


@pytest.mark.parametrize("role, message, bit", [("speed", "VEHICLE_SPEED_RPT", Fault.SPEED_TIMEOUT),
                                                 ("pitch", "IMU_RPT", Fault.IMU_TIMEOUT)])
def test_a_sample_exactly_its_timeout_old_is_fresh_and_a_hair_older_is_not(config, role, message, bit):
    timeout = config.inputs[role].timeout
    for age, timed_out in ((timeout, False), (timeout + 2.0**-30, True)):
        h = Harness(Bridge(config))
        h.inputs.VEH_SPEED, h.inputs.DIRECTION = 36.0, 1
        h.t = 0.0
        h.bridge.on_frame(h.frame(message), 0.0)  # received at 0: its age at `age` is exactly `age`
        h.bridge.step(age)
        assert bool(h.bridge.last_cycle.faults & bit) is timed_out, (role, age)


def test_a_latched_input_adds_its_flag_to_the_timeouts_of_the_inputs_before_it(config):
    h = ready_at_36_kmh(config)
    until(h, 1.0)
    h.silenced.add("VEHICLE_SPEED_RPT")  # speed (the first input) times out
    h.inputs.TARGET_ACCEL = 20.0  # and the target (a later one) is latched
    h.run(0.2)
    faults = h.bridge.last_cycle.faults
    assert faults & Fault.SPEED_TIMEOUT and faults & Fault.IMPLAUSIBLE
