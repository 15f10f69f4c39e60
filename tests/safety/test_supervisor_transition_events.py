"""Every state change is reported once, as a "transition" event at the cycle's time naming both states and
the cycle's faults (what the daemon logs and an operator reads after a stop). No cycle without a change
reports one. Driven with the scripted reference car (cantools, bitwise CRC).
"""

from __future__ import annotations

from reference_car import CYCLE, Harness, load_reference_config

from dbw_bridge.bridge import Bridge


def transitions(bridge: Bridge) -> list[tuple[float, str]]:
    return [(e.time, e.detail) for e in bridge.drain_events() if e.kind == "transition"]


def test_each_state_change_is_one_transition_event_at_its_cycle_with_both_states_and_the_faults():
    h = Harness(Bridge(load_reference_config()))
    h.inputs.VEH_SPEED, h.inputs.DIRECTION, h.inputs.TARGET_SPEED = 36.0, 1, 10.0
    h.run(0.3)
    ready = [c.t for c in h.cycles if c.state == 1]
    events = transitions(h.bridge)
    assert events == [(ready[0], "OFF -> READY (faults: none)")]
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.1)
    engaged_at = next(c.t for c in h.cycles if c.state == 2)
    assert transitions(h.bridge) == [(engaged_at, "READY -> ENGAGED (faults: none)")]
    h.run(0.2)
    assert transitions(h.bridge) == []  # ENGAGED throughout: nothing to report
    h.inputs.BRAKE_PRESSED = 1
    h.run(2 * CYCLE + 0.02)
    off_at = next(c.t for c in h.cycles if c.t > engaged_at and c.state == 0)
    assert transitions(h.bridge) == [(off_at, "ENGAGED -> OFF (faults: DRIVER_OVERRIDE)")]
