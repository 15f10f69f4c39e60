"""A tracking fault does not hide the other faults of its cycle: a gear report lost so that its timeout
falls in the very cycle a stuck throttle trips the tracking monitor is reported in that cycle, beside it.

The stuck throttle: engaged at 50 km/h, the car gains 3 m/s^2 whatever the bridge asks (LONG_ACCEL
agreeing). The cycle the tracking monitor trips is found without the gear loss, and the cycle a gear
loss times out on a car cruising as told; the run-away with the gear report cut where the two
coincide must report both in that cycle.
"""

from __future__ import annotations

from reference_car import CYCLE, engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import Fault

KMH = 3.6


def first_fault(gear_lost_at: int | None = None, accel: float = 3.0) -> tuple[int, int, int]:
    """(the tick of the first cycle with a fault, its faults, the tick the run started) of a car gaining
    ``accel`` [m/s^2] whatever it is told, its gear report cut at ``gear_lost_at``."""
    h = engaged(Bridge(load_reference_config()), 50.0)
    start = h.tick
    for _ in range(300):
        if h.tick == gear_lost_at:
            h.silenced.add("GEAR_RPT")
        h.inputs.VEH_SPEED += accel * CYCLE * KMH
        h.inputs.LONG_ACCEL = accel
        h.run(CYCLE)
        if h.bridge.last_cycle.faults:
            return h.tick - 1, h.bridge.last_cycle.faults, start
    raise AssertionError("no fault in 3 s of a stuck throttle")


def test_a_gear_timeout_in_the_cycle_the_tracking_monitor_trips_is_reported_beside_it():
    trip, faults, start = first_fault()
    assert faults == Fault.TRACKING
    for lost in range(start, trip):
        timeout, faults, _ = first_fault(lost, accel=0.0)  # cruising as told: the gear loss alone
        assert faults == Fault.GEAR_TIMEOUT
        if timeout == trip:
            break
    else:
        raise AssertionError("no gear loss times out in the cycle the tracking monitor trips")
    tick, faults, _ = first_fault(lost)
    assert tick == trip and faults == Fault.TRACKING | Fault.GEAR_TIMEOUT, Fault(faults)
