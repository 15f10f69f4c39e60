"""A non-finite cycle time (NaN, +/-inf) is a clock fault and only that: it is no output time, so the SAFE_STOP
brake ramp of the cycles around it is the same as without it (neither paused nor hurried). Driven with
the scripted reference car (cantools, bitwise CRC); the run without the bad cycle is the oracle.
"""

from __future__ import annotations

import math

import pytest
from reference_car import CYCLE, engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState


def stop_ramp(bad: float | None) -> list[float]:
    """The brake of 10 SAFE_STOP cycles after the planner fell silent, a step at ``bad`` after the second."""
    h = engaged(Bridge(load_reference_config()), 50.0)
    h.silenced.add("LON_TARGET")
    while h.bridge.state != DbwState.SAFE_STOP:
        h.run(CYCLE)
    brakes = []
    for k in range(10):
        if k == 2 and bad is not None:
            h.bridge.step(bad)
        h.run(CYCLE)
        brakes.append(h.cycles[-1].command.brake_pct)
    assert h.bridge.state == DbwState.SAFE_STOP
    return brakes


@pytest.mark.parametrize("bad", [math.inf, -math.inf, math.nan])
def test_a_non_finite_step_neither_pauses_nor_hurries_the_stop_ramp(bad):
    reference = stop_ramp(None)
    assert reference[-1] > reference[0]  # it is ramping
    assert stop_ramp(bad) == reference
