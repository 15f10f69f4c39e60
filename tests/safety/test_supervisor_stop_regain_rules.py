"""What counts as a stopping car regaining speed (SAFE_STOP's step to ``max_brake_pct``), and the driver's
brake on the error path. Each pins a rule the red team's changes introduced (session 7):

- the regain is measured from the lowest speed of the stop, as a magnitude: a car that got down to
  0.5 m/s and shows 1.2 m/s has regained 0.7 m/s, less than ``REGAIN`` (1 m/s), and keeps the ramp's brake;
- it is judged on plausible samples only: one implausible speed report (a spike of 20 km/h in 10 ms)
  does not slam the brake on;
- on the error path (every cycle's processing raising) the driver's brake pedal beyond its DBC range
  takes the car back, as the throttle pedal does.
"""

from __future__ import annotations

import pytest
from reference_car import CYCLE, engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState
from dbw_bridge.safety.safe_stop import REGAIN

KMH = 3.6


@pytest.fixture(scope="module")
def config():
    return load_reference_config()


def stopping(config, kmh: float = 36.0):
    """Engaged at ``kmh``, then the planner's target lost: SAFE_STOP."""
    h = engaged(Bridge(config), kmh)
    h.silenced.add("LON_TARGET")
    h.run(0.3)
    assert h.bridge.state is DbwState.SAFE_STOP
    return h


def drive(h, accel: float, seconds: float, floor: float = 0.0) -> None:
    """The car changes speed by ``accel`` [m/s^2] (LONG_ACCEL agreeing, flat road), not below ``floor``."""
    for _ in range(round(seconds / CYCLE)):
        h.inputs.VEH_SPEED = max(floor * KMH, h.inputs.VEH_SPEED + accel * CYCLE * KMH)
        h.inputs.LONG_ACCEL = accel if h.inputs.VEH_SPEED > floor * KMH else 0.0
        h.run(CYCLE)


def test_a_regain_below_one_metre_per_second_near_standstill_keeps_the_ramps_brake(config):
    assert REGAIN == 1.0
    h = stopping(config)
    drive(h, -3.0, 4.0, floor=0.5)  # down to 0.5 m/s
    assert abs(h.inputs.VEH_SPEED / KMH - 0.5) < 1e-6
    drive(h, 1.0, 0.7)  # up to 1.2 m/s: 0.7 m/s above the stop's lowest
    assert h.bridge.state is DbwState.SAFE_STOP
    assert h.cycles[-1].command.brake_pct <= config.safety.safe_stop_brake_pct
    drive(h, 1.0, 0.4)  # 1.6 m/s: 1.1 m/s above it, a regain
    assert h.cycles[-1].command.brake_pct > config.safety.safe_stop_brake_pct


def test_one_implausible_speed_report_does_not_count_as_regained_speed(config):
    h = stopping(config)
    drive(h, -3.0, 1.0)
    h.inputs.VEH_SPEED += 20.0  # one report 20 km/h up (2000 m/s^2): implausible
    h.run(CYCLE)
    h.inputs.VEH_SPEED -= 20.0
    drive(h, -3.0, 0.3)
    assert h.bridge.state is DbwState.SAFE_STOP
    assert max(c.command.brake_pct for c in h.cycles[-31:]) <= config.safety.safe_stop_brake_pct


def test_the_drivers_brake_beyond_its_dbc_range_takes_the_car_back_when_every_cycle_fails(config, monkeypatch):
    h = engaged(Bridge(config), 36.0)
    monkeypatch.setattr(h.bridge.supervisor, "assess", lambda now: 1 / 0)
    h.run(0.3)
    assert h.bridge.state == DbwState.FAULT
    h.inputs.BRAKE_PEDAL_DRIVER = 110.0  # the DBC says [0|100]: implausible, and the driver braking
    cycles = h.run(0.04)
    assert h.bridge.state == DbwState.OFF
    assert cycles[-1].signals("BRAKE_CMD")["BRAKE_ENABLE"] == 0
