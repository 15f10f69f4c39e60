"""A cycle at a non-finite time (NaN, +/-inf) is a clock fault and nothing else: its record (what replay
writes and the daemon reports) has no usable speed and names the gear "invalid", not a gear it cannot know.
"""

from __future__ import annotations

import math

import pytest
from reference_car import engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import Fault


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_the_record_of_a_non_finite_cycle_names_no_gear(bad):
    h = engaged(Bridge(load_reference_config()), 36.0)
    assert h.bridge.last_cycle.gear == "drive"
    h.bridge.step(bad)
    record = h.bridge.last_cycle
    assert record.faults == Fault.CLOCK
    assert record.gear == "invalid"
    assert math.isnan(record.speed)
