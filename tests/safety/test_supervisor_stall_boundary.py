"""A stall of the control loop is a clock fault when it is longer than the check gap (0.5 s, or three
cycles of a slower loop), not when it is exactly that long: docs/safety.md, "Limits". Times binary-exact,
so that the boundary is the boundary."""

from __future__ import annotations

import pytest
from reference_car import load_reference_config, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import Fault


def clock_fault_after(config, gap: float) -> bool:
    bridge = Bridge(config)
    bridge.step(2.0)
    assert not bridge.last_cycle.faults & Fault.CLOCK
    bridge.step(2.0 + gap)
    return bool(bridge.last_cycle.faults & Fault.CLOCK)


def test_a_stall_of_exactly_half_a_second_is_no_clock_fault_and_a_hair_more_is():
    config = load_reference_config()  # 10 ms cycle: the gap is 0.5 s
    assert not clock_fault_after(config, 0.5)
    assert clock_fault_after(config, 0.5 + 2.0**-20)


@pytest.mark.parametrize("cycle_time, gap", [(0.25, 0.75), (0.5, 1.5)])
def test_a_slow_loop_may_stall_for_exactly_three_of_its_cycles(cycle_time, gap):
    document = reference_document()
    document["cycle_time"] = cycle_time
    for output in document["outputs"].values():
        output["period"] = cycle_time
    config = config_from_mapping(document)
    assert not clock_fault_after(config, gap)
    assert clock_fault_after(config, gap + 2.0**-20)
    assert clock_fault_after(config, gap * 1.5)
