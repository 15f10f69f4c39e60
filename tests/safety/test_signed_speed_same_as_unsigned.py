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
from dbw_bridge.safety import DbwState, Fault


def _trace(tmp_path, signed: bool, gear: int, direction: bool = True, slowing: float = -1.5,
           lowest: float = -0.8, then: float = 1.0, cycles: int = 300) -> list[tuple[int, int]]:
    """Engaged at 5 km/h in ``gear`` (3 DRIVE, 1 REVERSE), then ``slowing`` [m/s^2] through 0 to ``lowest``
    [m/s] against the gear, then from cycle 150 ``then`` [m/s^2] back the gear's way: (state, fault flags)
    per cycle."""
    tmp_path.mkdir()
    doc = variant_document(tmp_path, UNSIGNED, SIGNED if signed else UNSIGNED, "speed.dbc")
    if not direction:
        del doc["inputs"]["direction"]
    h = engaged(Bridge(config_from_mapping(doc, "speed.yaml")), 5.0, reverse=gear == 1,
                harness=SignedSpeedHarness if signed else Harness)
    way = 1 if gear == 3 else -1  # the gear's direction of travel
    v = 5.0 / 3.6  # along the gear: negative is against it
    out = []
    for i in range(cycles):
        accel = (slowing if v > lowest else 0.0) if i < 150 else then
        v += accel * 0.01
        h.inputs.VEH_SPEED = (v if signed else abs(v)) * 3.6
        world = v * way
        h.inputs.DIRECTION = 1 if world > 0.05 else (2 if world < -0.05 else 0)
        h.inputs.LONG_ACCEL = accel * way
        h.run(0.01)
        out.append((int(h.bridge.state), int(h.bridge.last_cycle.faults)))
    return out


def _states(trace: list[tuple[int, int]]) -> list[int]:
    return [state for state, _ in trace]


@pytest.mark.parametrize("gear", [3, 1], ids=["drive", "reverse"])
def test_a_signed_speed_gives_the_unsigned_cars_states(tmp_path, gear):
    unsigned = _states(_trace(tmp_path / "u", False, gear))
    signed = _states(_trace(tmp_path / "s", True, gear))
    assert DbwState.ENGAGED in unsigned and unsigned[-1] != DbwState.ENGAGED  # the rollback ended it
    assert signed == unsigned


def test_without_direction_the_gear_gives_a_signed_speed_its_sign(tmp_path):
    """A signed speed needs no DIRECTION: its sign (against the gear) is taken with the gear's. Rolling back
    to 0.8 m/s in DRIVE (below standstill_speed, where no direction check judges it) in step with a
    decelerating LONG_ACCEL leaves the motion cross-check quiet: the car stays ENGAGED. Judged on the
    magnitude, the rollback would read as speeding up forwards against that LONG_ACCEL."""
    without = _states(_trace(tmp_path / "n", True, 3, direction=False))
    assert without == [DbwState.ENGAGED] * len(without)


@pytest.mark.parametrize("slowing, lowest, then", [(-3.0, -0.4, 2.0), (-4.0, -0.3, 3.0), (-2.0, -0.45, 2.5)])
@pytest.mark.parametrize("gear", [3, 1], ids=["drive", "reverse"])
def test_through_a_reversal_a_signed_speed_trips_tracking_no_later(tmp_path, gear, slowing, lowest, then):
    """The tracking monitor judges the speed input as it comes: a signed speed gives it the acceleration along
    the gear through a reversal below the cross-check's reach (0.3-0.45 m/s back, then 2-3 m/s^2 the gear's
    way, far beyond the command); the unsigned car's magnitude first falls, then rises, and its monitor trips
    later (here up to 0.24 s). The signed car is never judged more leniently, and is the same car until then."""
    profile = {"slowing": slowing, "lowest": lowest, "then": then, "cycles": 400}
    unsigned = _trace(tmp_path / "u", False, gear, **profile)
    signed = _trace(tmp_path / "s", True, gear, **profile)
    tripped = [next(i for i, (_, faults) in enumerate(t) if faults & Fault.TRACKING) for t in (unsigned, signed)]
    assert tripped[1] <= tripped[0]
    assert signed[:tripped[1]] == unsigned[:tripped[1]]
    assert signed[tripped[1]] == (DbwState.SAFE_STOP, Fault.TRACKING)
