"""Red team (held): the supervisor at the clock of a long run or of a wall clock.

A replayed candump log or a shell on ``time.time()`` steps the bridge at about 1.8e9 s, where a
double resolves 0.24 us; a daemon up for twelve days is at 1e6 s. Every rate and timeout of the
supervisor is a difference of such times: this checks, at those clocks, that the throttle rises at
``throttle_rate_limit`` per second (not faster for rounding), that a speed jump is caught in its cycle,
and that a driver override gives OFF in its cycle. (Beyond about 1e12 s a millisecond is no longer
represented: docs/safety.md, "Limits".)
"""

from __future__ import annotations

import pytest
from reference_car import CYCLE, PERIODIC, Cycle, Harness, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState, Fault


class LateHarness(Harness):
    """The scripted car on a clock that starts at ``t0`` (the cycles are ``t0 + k * CYCLE``)."""

    t0: float = 0.0

    def run(self, seconds: float) -> list[Cycle]:
        out = []
        for _ in range(round(seconds / CYCLE)):
            self.t = self.t0 + self.tick * CYCLE
            for name, period in PERIODIC.items():
                if self.tick % round(period / CYCLE) == 0 and name not in self.silenced:
                    self.bridge.on_frame(self.frame(name), self.t)
            frames = self.bridge.step(self.t)
            cycle = Cycle(self.t, frames, int(self.bridge.state), self.bridge.last_cycle.command)
            out.append(cycle)
            self.tick += 1
        return out


def _engaged(t0: float) -> LateHarness:
    h = LateHarness(Bridge(load_reference_config()))
    h.t0 = t0
    h.inputs.VEH_SPEED, h.inputs.TARGET_SPEED, h.inputs.DIRECTION = 36.0, 10.0, 1
    h.run(0.3)
    h.inputs.ENGAGE_REQUEST = 1
    assert h.run(0.3)[-1].state == DbwState.ENGAGED
    return h


@pytest.mark.parametrize("t0", [1e6, 1.8e9])
def test_the_throttle_rises_at_its_rate_per_second_at_a_late_clock(t0):
    h = _engaged(t0)
    h.inputs.TARGET_SPEED = 20.0
    cycles = h.run(1.0)
    assert all(c.state == DbwState.ENGAGED for c in h.run(0.1))
    rate = h.bridge.config.safety.throttle_rate_limit
    for a, b in zip(cycles, cycles[1:]):
        rise = b.command.throttle_pct - a.command.throttle_pct
        assert rise <= rate * (b.t - a.t) * (1 + 1e-6) + 1e-9
    assert max(c.command.throttle_pct for c in cycles) > 0.5 * rate * 0.5  # it did ramp


@pytest.mark.parametrize("t0", [1e6, 1.8e9])
def test_a_speed_jump_and_an_override_are_caught_in_their_cycle_at_a_late_clock(t0):
    h = _engaged(t0)
    h.inputs.VEH_SPEED = 0.0  # valid flag, good counter and CRC
    cycle = h.run(0.01)[0]
    assert cycle.state == DbwState.SAFE_STOP and cycle.command.throttle_pct == 0.0
    assert h.bridge.last_cycle.faults & Fault.IMPLAUSIBLE
    h2 = _engaged(t0)
    while h2.tick % 2:  # the next cycle carries a DRIVER_RPT
        h2.run(0.01)
    h2.inputs.BRAKE_PRESSED = 1
    assert h2.run(0.01)[0].state == DbwState.OFF
