"""Steps less than ``MIN_DT`` (1 us) after the last output are no steps, but their time adds up: a shell
stepping far faster than that still gets its SAFE_STOP brake ramp, at the rate of the elapsed time.
Driven with the scripted reference car (cantools, bitwise CRC).
"""

from __future__ import annotations

from reference_car import CYCLE, engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState
from dbw_bridge.safety.supervisor import MIN_DT


def test_the_stop_ramp_goes_on_when_every_step_is_shorter_than_min_dt():
    h = engaged(Bridge(load_reference_config()), 50.0)
    h.silenced.add("LON_TARGET")
    while h.bridge.state != DbwState.SAFE_STOP:
        h.run(CYCLE)
    h.run(2 * CYCLE)
    before = h.cycles[-1].command.brake_pct
    t = h.cycles[-1].t
    step = 0.9 * MIN_DT
    for k in range(1, round(0.5 * CYCLE / step)):  # half a cycle in steps of 0.9 us
        h.bridge.step(t + k * step)
    assert h.bridge.state == DbwState.SAFE_STOP
    after = h.bridge.last_cycle.command.brake_pct
    ramp_step = h.cycles[-1].command.brake_pct - h.cycles[-2].command.brake_pct  # one cycle's step
    assert ramp_step > 0.0
    assert after - before >= 0.4 * ramp_step  # about half a cycle's worth
