"""A stopping car must not gain speed: when it regains *more than* ``REGAIN`` (1 m/s) above the lowest speed
of its SAFE_STOP, the ramp goes on to ``max_brake_pct`` (safety/safe_stop.py, Supervisor.outputs).
Exactly 1 m/s is not more: the brake stays at ``safe_stop_brake_pct``. Driven with the scripted reference
car (cantools, bitwise CRC); speeds on the DBC's 0.01 km/h grid chosen so that the decoded difference is
exactly 1 m/s.
"""

from __future__ import annotations

import pytest
from reference_car import engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState
from dbw_bridge.safety.safe_stop import REGAIN

LOW_RAW = 3601  # 36.01 km/h; + 3.60 km/h decodes to exactly 1.0 m/s more


def brake_after_regaining(extra_raw: int) -> float:
    config = load_reference_config()
    h = engaged(Bridge(config), LOW_RAW / 100)
    h.silenced.add("LON_TARGET")  # the planner goes silent: TARGET_TIMEOUT, SAFE_STOP
    h.run(0.5)
    assert h.bridge.state == DbwState.SAFE_STOP
    low = h.bridge.last_cycle.speed
    raw = LOW_RAW
    top = LOW_RAW + 360 + extra_raw
    h.inputs.LONG_ACCEL = 0.04 / 3.6 / 0.01  # the brake does nothing: the car gains 1.1 m/s^2
    while raw < top:
        raw = min(top, raw + 4)
        h.inputs.VEH_SPEED = raw / 100
        h.run(0.01)
    h.inputs.LONG_ACCEL = 0.0
    h.run(2.0)
    assert h.bridge.state == DbwState.SAFE_STOP
    regained = h.bridge.last_cycle.speed - low
    assert regained == REGAIN if extra_raw == 0 else regained > REGAIN
    return h.cycles[-1].command.brake_pct


def test_regaining_exactly_1_m_s_keeps_the_stop_brake_and_more_goes_on_to_full_brake():
    config = load_reference_config()
    assert REGAIN == 1.0
    assert brake_after_regaining(0) == pytest.approx(config.safety.safe_stop_brake_pct)
    assert brake_after_regaining(1) > config.safety.safe_stop_brake_pct + 20.0
