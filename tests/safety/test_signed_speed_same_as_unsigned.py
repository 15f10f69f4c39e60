"""A car whose speed input is signed (negative rolling against the gear, docs/control.md) is judged as the
same car with an unsigned speed and DIRECTION: the same state, cycle by cycle. (The pedal commands may
differ once it rolls against the gear: the controller gets the signed speed where the unsigned car can
only pass the magnitude.)

Before session 8 the supervisor applied DIRECTION's sign to the signed speed as well: rolling back in
DRIVE read as speeding up forwards, and the motion cross-check tripped at -0.2 m/s where the unsigned car
trips at -0.5 m/s (a rollback against the gear is implausible for both, by design).
"""

from __future__ import annotations

import pytest
from dbc_variant import variant_document
from reference_car import Harness, engaged
from test_redteam_stop_rollback import SIGNED, UNSIGNED, SignedSpeedHarness

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState


def _trace(tmp_path, signed: bool, gear: int, direction: bool = True) -> list[int]:
    """Engaged at 5 km/h in ``gear`` (3 DRIVE, 1 REVERSE), then slowing at 1.5 m/s^2 through 0 to 0.8 m/s
    against the gear, then back the gear's way at 1 m/s^2: (state, throttle, brake) per cycle."""
    tmp_path.mkdir()
    doc = variant_document(tmp_path, UNSIGNED, SIGNED if signed else UNSIGNED, "speed.dbc")
    if not direction:
        del doc["inputs"]["direction"]
    h = engaged(Bridge(config_from_mapping(doc, "speed.yaml")), 5.0, reverse=gear == 1,
                harness=SignedSpeedHarness if signed else Harness)
    way = 1 if gear == 3 else -1  # the gear's direction of travel
    v = 5.0 / 3.6  # along the gear: negative is against it
    out = []
    for i in range(300):
        accel = (-1.5 if v > -0.8 else 0.0) if i < 150 else 1.0
        v += accel * 0.01
        h.inputs.VEH_SPEED = (v if signed else abs(v)) * 3.6
        world = v * way
        h.inputs.DIRECTION = 1 if world > 0.05 else (2 if world < -0.05 else 0)
        h.inputs.LONG_ACCEL = accel * way
        cycle = h.run(0.01)[-1]
        out.append(int(cycle.state))
    return out


@pytest.mark.parametrize("gear", [3, 1], ids=["drive", "reverse"])
def test_a_signed_speed_gives_the_unsigned_cars_states(tmp_path, gear):
    unsigned = _trace(tmp_path / "u", False, gear)
    signed = _trace(tmp_path / "s", True, gear)
    assert DbwState.ENGAGED in unsigned and unsigned[-1] != DbwState.ENGAGED  # the rollback ended it
    assert signed == unsigned


def test_without_direction_the_gear_gives_a_signed_speed_its_sign(tmp_path):
    """A signed speed needs no DIRECTION: its sign (against the gear) is taken with the gear's. Rolling back
    to 0.8 m/s in DRIVE (below standstill_speed, where no direction check judges it) in step with a
    decelerating LONG_ACCEL leaves the motion cross-check quiet: the car stays ENGAGED. Judged on the
    magnitude, the rollback would read as speeding up forwards against that LONG_ACCEL."""
    without = _trace(tmp_path / "n", True, 3, direction=False)
    assert without == [DbwState.ENGAGED] * len(without)
