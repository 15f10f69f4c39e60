"""Red team (held): the widest E2E window a config may set does not open the bus to replays.

``messages.<name>.max_counter_delta`` may be set up to 15 for a 4-bit counter: the E2E receiver then
takes any counter but a repeat as "frames were lost", so every replayed frame of the last 15 periods is
inside its window. The counter-against-time judge (safety/counter_time.py) bounds the window by the
time since the last accepted frame: a frame replayed 1 to 12 periods late, arriving between two of the
sender's frames, is still rejected, and its value never reaches the supervisor.
"""

from __future__ import annotations

import pytest
from reference_car import Harness, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping

PERIOD = 0.01  # VEHICLE_SPEED_RPT


@pytest.fixture(scope="module")
def config():
    doc = reference_document()
    for name in ("VEHICLE_SPEED_RPT", "GEAR_RPT", "IMU_RPT", "DRIVER_RPT", "LON_TARGET"):
        doc["messages"][name]["max_counter_delta"] = 15
    config = config_from_mapping(doc, "wide_window.yaml")
    assert config.messages["VEHICLE_SPEED_RPT"].max_counter_delta == 15
    return config


@pytest.mark.parametrize("late", range(1, 13))
def test_a_replay_1_to_12_periods_late_is_rejected_with_the_widest_window(config, late):
    h = Harness(Bridge(config))
    h.inputs.VEH_SPEED = 50.0
    frames = []
    for k in range(20):
        frames.append(h.frame("VEHICLE_SPEED_RPT"))
        h.bridge.on_frame(frames[-1], k * PERIOD)
    stats = h.bridge.stats
    accepted = stats.accepted["VEHICLE_SPEED_RPT"]
    h.bridge.on_frame(frames[-1 - late], 19 * PERIOD + 0.4 * PERIOD)  # between two of the sender's frames
    assert stats.accepted["VEHICLE_SPEED_RPT"] == accepted
    assert sum(n for (m, _), n in stats.rejected.items() if m == "VEHICLE_SPEED_RPT") == 1
    # the sender goes on: its next frames are taken again
    for k in range(20, 23):
        h.bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), k * PERIOD)
    assert stats.accepted["VEHICLE_SPEED_RPT"] >= accepted + 2
