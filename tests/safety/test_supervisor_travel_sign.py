"""The sign of travel the cross-check integrates against LONG_ACCEL: backwards is negative, told by
DIRECTION when the config has it (a car rolling back in NEUTRAL is reversing) and by the gear when it
has not. A car speeding up backwards, its accelerometer agreeing, is plausible either way. And a pitch
that stops arriving while engaged is a timeout (SAFE_STOP), not an error of the cycle (FAULT).
Driven with the scripted reference car."""

from __future__ import annotations

from reference_car import CYCLE, Harness, engaged, load_reference_config, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState, Fault

KMH = 3.6
BACKWARD = 2
REVERSE, NEUTRAL = 1, 2


def speeding_up_backwards(config, gear: int, seconds: float = 3.0) -> Harness:
    h = Harness(Bridge(config))
    h.inputs.VEH_SPEED, h.inputs.DIRECTION, h.inputs.GEAR_STATE = 5.0, BACKWARD, gear
    h.inputs.LONG_ACCEL = -1.0  # 1 m/s^2 rearwards, flat road
    for _ in range(round(seconds / CYCLE)):
        h.inputs.VEH_SPEED += 1.0 * CYCLE * KMH
        h.run(CYCLE)
        assert not h.bridge.last_cycle.faults & Fault.IMPLAUSIBLE, h.t
    return h


def test_rolling_back_faster_in_neutral_is_plausible():
    speeding_up_backwards(load_reference_config(), NEUTRAL)


def test_without_a_direction_input_the_reverse_gear_tells_the_sign():
    document = reference_document()
    del document["inputs"]["direction"]
    config = config_from_mapping(document, "no-direction.yaml")
    assert "direction" not in config.inputs
    speeding_up_backwards(config, REVERSE)


def test_a_pitch_that_stops_arriving_while_engaged_is_a_timeout_not_an_internal_error():
    h = engaged(Bridge(load_reference_config()), 50.0)
    h.inputs.TARGET_SPEED = 30.0 / KMH  # the throttle released: the released-throttle check judges too
    h.run(0.5)
    assert h.bridge.state == DbwState.ENGAGED and h.bridge.last_cycle.command.throttle_pct == 0.0
    h.silenced.add("IMU_RPT")
    h.run(0.2)
    faults = h.bridge.last_cycle.faults
    assert faults & Fault.IMU_TIMEOUT and not faults & Fault.INTERNAL
    assert h.bridge.state == DbwState.SAFE_STOP


def test_a_car_gaining_speed_backwards_against_a_released_throttle_is_stopped_as_fast_as_forwards():
    # reversing on a flat road, a stuck throttle the speed loop answers with throttle 0: the pitch is
    # known (0 deg), so the released-throttle check must not assume the steepest downhill
    h = engaged(Bridge(load_reference_config()), 15.0, 0.0, reverse=True)
    h.inputs.LONG_ACCEL = -1.0  # 1 m/s^2 more speed backwards
    cycles = []
    for _ in range(100):
        h.inputs.VEH_SPEED += 1.0 * CYCLE * KMH
        cycles += h.run(CYCLE)
    tripped = [c for c in cycles if c.state == DbwState.SAFE_STOP]
    assert tripped and tripped[0].t - cycles[0].t < 0.6
    assert h.bridge.last_cycle.faults & Fault.TRACKING
