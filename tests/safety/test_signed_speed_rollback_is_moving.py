"""A car in DRIVE rolling back leaves ENGAGED before it rolls back faster than walking pace, whether its
speed input is unsigned (the magnitude and DIRECTION) or signed (negative rolling against the gear,
docs/control.md).

Pinned as it stands (session 8). For the signed speed it is not the direction-against-gear check that
trips: "moving" is judged on the value, so -3 m/s counts as standing still there (docs/safety.md,
"Limits"); the motion cross-check does, because the DIRECTION signal's sign is applied to a speed that is
already signed (a rollback reads as speeding up forwards against a decelerating LONG_ACCEL). A fix of
either keeps this test.
"""

from __future__ import annotations

import pytest
from reference_car import Harness, load_reference_config
from test_redteam_stop_rollback import SignedSpeedHarness, _signed_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState


def _engaged_then_rolling_back(h: Harness, signed: bool) -> list[tuple[float, DbwState]]:
    """Engaged at 5 km/h in DRIVE on flat ground, then the car is pushed back at a steady 3 m/s (as by a
    slope the controller does not win against): DIRECTION reverse, speed -3 m/s signed or 3 m/s unsigned,
    LONG_ACCEL 0 (steady). (time since the rollback, state) per cycle."""
    h.inputs.VEH_SPEED, h.inputs.TARGET_SPEED = 5.0, 5.0 / 3.6
    h.inputs.DIRECTION, h.inputs.GEAR_STATE, h.inputs.TARGET_DIRECTION = 1, 3, 0
    h.run(0.3)
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.3)
    assert h.bridge.state == DbwState.ENGAGED
    v = 5.0 / 3.6
    out = []
    for _ in range(400):
        accel = -1.5 if v > -3.0 else 0.0
        v += accel * 0.01
        h.inputs.VEH_SPEED = (v if signed else abs(v)) * 3.6
        h.inputs.DIRECTION = 1 if v > 0.05 else (2 if v < -0.05 else 0)
        h.inputs.LONG_ACCEL = accel
        out.append((v, h.run(0.01)[-1].state))
    return out


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned-speed", "signed-speed"])
def test_rolling_back_in_drive_leaves_engaged_within_a_report_period(tmp_path, signed):
    config = _signed_config(tmp_path) if signed else load_reference_config()
    h = (SignedSpeedHarness if signed else Harness)(Bridge(config))
    trace = _engaged_then_rolling_back(h, signed)
    left = [v for v, state in trace if state != DbwState.ENGAGED]
    assert left, "still ENGAGED rolling back at 3 m/s in DRIVE"
    assert left[0] > -1.2  # within standstill_speed (1 m/s) and a margin
