"""A signed speed rolling back against the gear, on a car without LONG_ACCEL, is seen by the direction check.

For a DBC whose speed is signed (negative rolling against the gear, docs/control.md), "moving" was judged
on the value: a car in DRIVE rolling back at 3 m/s reports -3 m/s and counted as standing still, so its
DIRECTION = reverse in DRIVE went unflagged. Without LONG_ACCEL no cross-check covers it either: on main
the car stayed ENGAGED for 4 s of rollback at 3 m/s (the session 7 red team's note, found so in
session 8). The unsigned car (the magnitude and DIRECTION) is the reference: both must leave ENGAGED
before the rollback passes walking pace.
"""

from __future__ import annotations

import pytest
from dbc_variant import variant_document
from reference_car import Harness, engaged
from test_redteam_stop_rollback import SIGNED, UNSIGNED, SignedSpeedHarness

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState


def _without_long_accel(tmp_path, signed: bool):
    doc = variant_document(tmp_path, UNSIGNED, SIGNED if signed else UNSIGNED, "speed.dbc")
    del doc["inputs"]["long_accel"]
    return config_from_mapping(doc, "no_imu_accel.yaml")


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned-speed", "signed-speed"])
def test_rolling_back_in_drive_without_long_accel_leaves_engaged_by_walking_pace(tmp_path, signed):
    h = engaged(Bridge(_without_long_accel(tmp_path, signed)), 5.0,
                harness=SignedSpeedHarness if signed else Harness)
    standstill = h.bridge.config.safety.standstill_speed
    v = 5.0 / 3.6
    left = None
    for _ in range(600):  # slowing at 1.5 m/s^2 through 0, then rolling back at a steady 3 m/s
        v = max(v - 0.015, -3.0)
        h.inputs.VEH_SPEED = (v if signed else abs(v)) * 3.6
        h.inputs.DIRECTION = 1 if v > 0.05 else (2 if v < -0.05 else 0)
        if h.run(0.01)[-1].state != DbwState.ENGAGED:
            left = v
            break
    assert left is not None, "still ENGAGED after 4 s of rollback at 3 m/s in DRIVE"
    assert left >= -(standstill + 0.05)  # by the first report past standstill_speed (1 m/s) rolling back
