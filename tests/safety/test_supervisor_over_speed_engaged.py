"""Above ``vehicle_max_speed`` the bridge is not READY (docs/safety.md, "Target speed and engaging at
speed"); an ENGAGED car that drifts above it (a long downhill) stays ENGAGED: the target is limited to
``vehicle_max_speed``, so the controller slows it down to the limit, and a stop (SAFE_STOP or FAULT)
at motorway speed would be a hazard of its own. Driven with the scripted reference car (cantools, bitwise CRC).
"""

from __future__ import annotations

from reference_car import CYCLE, engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState

KMH = 3.6


def test_an_engaged_car_drifting_above_vehicle_max_speed_stays_engaged_and_is_slowed_to_it():
    config = load_reference_config()
    vmax_kmh = config.control.vehicle_max_speed * KMH
    h = engaged(Bridge(config), vmax_kmh - 2.0)
    h.inputs.TARGET_SPEED = 60.0  # the planner asks for more than the limit: followed at the limit
    gain = 0.3  # [m/s^2] gently, within every check's margin
    h.inputs.LONG_ACCEL = gain
    while h.inputs.VEH_SPEED < vmax_kmh + 1.0:
        h.inputs.VEH_SPEED += gain * CYCLE * KMH
        h.run(CYCLE)
    above = 0
    peak = h.inputs.VEH_SPEED
    for _ in range(300):  # from here the car does what it is told
        accel = h.cycles[-1].command.accel_cmd
        h.inputs.LONG_ACCEL = accel
        h.inputs.VEH_SPEED += accel * CYCLE * KMH
        h.run(CYCLE)
        peak = max(peak, h.inputs.VEH_SPEED)
        if h.inputs.VEH_SPEED > vmax_kmh:
            above += 1
            assert h.bridge.state == DbwState.ENGAGED
            assert not h.bridge.last_cycle.faults
            assert h.cycles[-1].command.accel_cmd < 0.0  # it is slowed down towards the limit
            assert h.bridge.last_cycle.target_speed == config.control.vehicle_max_speed
    assert above >= 10  # it was above the limit for a while
    assert h.inputs.VEH_SPEED < peak - 0.5 and h.bridge.state == DbwState.ENGAGED  # and is slowing down
