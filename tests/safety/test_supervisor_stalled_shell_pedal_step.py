"""``dt``, the elapsed time rates and ramps use, is bounded by two control cycles: a shell that stalls (its
steps 0.2 s apart while frames keep arriving) gets no bigger pedal move in one step than two cycles of the
envelope's rate limit. Driven with the scripted reference car (cantools, bitwise CRC).
"""

from __future__ import annotations

from reference_car import CYCLE, PERIODIC, engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState


def test_after_a_stalled_step_the_throttle_moves_at_most_two_cycles_of_its_rate_limit():
    config = load_reference_config()
    h = engaged(Bridge(config), 36.0)
    h.inputs.TARGET_SPEED = 100.0 / 3.6  # the controller wants throttle
    limit = 2 * config.cycle_time * config.safety.throttle_rate_limit  # [%] in one step
    throttle = h.cycles[-1].command.throttle_pct
    tick = round(h.t / CYCLE)
    rises = []
    for _ in range(5):  # five steps, each 0.2 s after the last; the frames keep coming every period
        for _ in range(20):
            tick += 1
            t = round(tick * CYCLE, 6)
            for name, period in PERIODIC.items():
                if tick % round(period / CYCLE) == 0:
                    h.t = t
                    h.bridge.on_frame(h.frame(name), t)
        h.bridge.step(t)
        assert h.bridge.state == DbwState.ENGAGED
        new = h.bridge.last_cycle.command.throttle_pct
        rises.append(new - throttle)
        throttle = new
    assert max(rises) > 0.5 * limit  # it is ramping up
    assert max(rises) <= limit + 1e-9
