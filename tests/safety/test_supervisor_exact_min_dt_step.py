"""A step of exactly ``MIN_DT`` after the last output is a step, counted once: "a step *within* MIN_DT of the
last output is not one" (Supervisor._commit), and the ramp's ``dt`` of a step of MIN_DT is MIN_DT
(Supervisor._dt). Kills `Supervisor._dt` 6 (such a step gave the ramp no time, and its time was lost) and
`Supervisor._commit` 25 (the output time stayed, so the next step counted the same microsecond again).

Two binary times differ by exactly the float ``1e-6`` only near 0 (``1e-6`` has a full 53-bit mantissa), so
the scripted reference car (cantools, bitwise CRC) runs on a clock that ends just before 0: the SAFE_STOP
brake ramp is rising at -0.01 s, and the steps -2, -1, 0, 1, 2 us are each exactly MIN_DT apart.
"""

from __future__ import annotations

import pytest
from reference_car import CYCLE, Harness, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState
from dbw_bridge.safety.supervisor import MIN_DT


def stopping_just_before_zero() -> Harness:
    """The reference car engaged at 50 km/h, its target silenced: SAFE_STOP, the ramp rising at t = -0.01."""
    h = Harness(Bridge(load_reference_config()))
    h.tick = -80  # the harness's clock is tick * CYCLE: it starts at -0.8 s
    h.inputs.VEH_SPEED, h.inputs.TARGET_SPEED = 50.0, 50.0 / 3.6
    h.inputs.DIRECTION, h.inputs.GEAR_STATE, h.inputs.TARGET_DIRECTION = 1, 3, 0
    h.run(0.3)
    assert h.bridge.state == DbwState.READY
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.3)
    assert h.bridge.state == DbwState.ENGAGED
    h.silenced.add("LON_TARGET")
    while h.tick < 0:
        h.run(CYCLE)
    assert h.cycles[-1].t == pytest.approx(-CYCLE)
    assert h.bridge.state == DbwState.SAFE_STOP
    level = h.bridge.config.safety.safe_stop_brake_pct
    assert 0.0 < h.cycles[-1].command.brake_pct < level - 1.0  # still ramping
    return h


def test_each_step_of_exactly_min_dt_moves_the_stop_ramp_by_min_dt_once():
    h = stopping_just_before_zero()
    rate = h.bridge.config.safety.safe_stop_brake_rate
    times = [k * MIN_DT for k in (-2, -1, 0, 1, 2)]
    assert all(b - a == MIN_DT for a, b in zip(times, times[1:]))  # binary-exact steps of MIN_DT
    brakes = []
    for t in times:
        h.bridge.step(t)
        assert h.bridge.state == DbwState.SAFE_STOP
        brakes.append(h.bridge.last_cycle.command.brake_pct)
    for before, after in zip(brakes, brakes[1:]):
        assert after - before == pytest.approx(rate * MIN_DT, rel=1e-6)
