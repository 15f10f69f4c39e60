"""Red team: a driver pedal reported beyond its DBC range is still the driver taking the car.

The reference DBC declares the driver's pedals [0|100] % on 8-bit signals scaled 0.5, which carry up
to 127.5 %: a pedal sensor with overtravel, or a kick-down, reports more than the DBC's top. Such a
sample fails its range check on arrival, and the override read only plausible samples: the driver
flooring the throttle got SAFE_STOP and 40 % of brake with ENABLE = 1 against the pedal, and a driver
standing on the brake beyond 100 % could not end the safe stop. The driver wins over every other
condition (docs/safety.md): the override now reads the fresh sample whatever its verdict (NaN is
above no threshold); the verdict still raises IMPLAUSIBLE and holds READY off for ``fault_hold``.
"""

from __future__ import annotations

import pytest
from reference_car import engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState, Fault

OVERTRAVEL = 110.0  # % (raw 220 of 255 at 0.5 %/bit; the DBC says [0|100])


@pytest.fixture(scope="module")
def config():
    return load_reference_config()


@pytest.mark.parametrize("signal", ["THROTTLE_PEDAL_DRIVER", "BRAKE_PEDAL_DRIVER"])
def test_a_pedal_beyond_its_dbc_range_takes_the_car_back_in_the_cycle_it_arrives(config, signal):
    assert config.inputs["driver_brake_pedal"].maximum == 100.0
    h = engaged(Bridge(config), 36.0)
    while h.tick % 2:  # the next cycle carries a DRIVER_RPT (every 20 ms)
        h.run(0.01)
    setattr(h.inputs, signal, OVERTRAVEL)
    cycle = h.run(0.01)[0]
    assert cycle.state == DbwState.OFF
    assert cycle.signals("THROTTLE_CMD")["THROTTLE_ENABLE"] == 0
    assert cycle.signals("BRAKE_CMD")["BRAKE_ENABLE"] == 0
    faults = h.bridge.last_cycle.faults
    assert faults & Fault.DRIVER_OVERRIDE and faults & Fault.IMPLAUSIBLE
    # the pedal released: the implausible sample still holds READY off for fault_hold, and the planner's
    # request, held high throughout, needs a new edge
    setattr(h.inputs, signal, 0.0)
    states = [c.state for c in h.run(config.safety.fault_hold + 0.3)]
    hold = round(config.safety.fault_hold / 0.01) - 2
    assert DbwState.READY not in states[:hold]
    assert DbwState.ENGAGED not in states


def test_a_pedal_beyond_its_dbc_range_takes_the_car_back_when_every_cycle_fails(config, monkeypatch):
    h = engaged(Bridge(config), 36.0)
    monkeypatch.setattr(h.bridge.supervisor, "assess", lambda now: 1 / 0)
    h.run(0.3)
    assert h.bridge.state == DbwState.FAULT
    h.inputs.THROTTLE_PEDAL_DRIVER = OVERTRAVEL
    cycles = h.run(0.04)
    assert h.bridge.state == DbwState.OFF
    assert cycles[-1].signals("BRAKE_CMD")["BRAKE_ENABLE"] == 0
