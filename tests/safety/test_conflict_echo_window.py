"""The echo limit of docs/safety.md ("Limits") on a shell that does not echo: a replay of the bridge's last
engaged throttle frame within the 8 frames (``ECHO_DEPTH``, 80 ms at the reference car's 10 ms cycle) the
bridge builds after it is taken as our own echo once, and every copy after it is a transmit-ID conflict
(an echo comes back once; session 8 closed the rest of the window, tests/safety/test_conflict_echo_order.py).
Its E2E counter is 1 to 7 behind the one the actuator saw last (9 to 15 ahead modulo 16). Driven with the scripted reference car
(cantools, bitwise CRC); the replay is the frame's bytes as they were sent.
"""

from __future__ import annotations

import can
from reference_car import CYCLE, decode, engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState
from dbw_bridge.safety.conflict import ECHO_DEPTH


def test_the_last_engaged_throttle_frame_is_our_echo_once_then_a_conflict():
    h = engaged(Bridge(load_reference_config()), 36.0)
    assert h.bridge.config.cycle_time == CYCLE == 0.01 and ECHO_DEPTH == 8
    engaged_frame = h.cycles[-1].by_name("THROTTLE_CMD")
    assert decode(engaged_frame)["THROTTLE_ENABLE"] == 1
    h.inputs.DISENGAGE_BUTTON = 1  # the driver takes the car back
    stats = h.bridge.stats
    for built in range(1, ECHO_DEPTH + 1):  # the throttle frames built since the engaged one
        h.run(CYCLE)
        assert h.bridge.state != DbwState.ENGAGED
        sent = h.cycles[-1].by_name("THROTTLE_CMD")
        assert decode(sent)["THROTTLE_ENABLE"] == 0
        behind = (decode(sent)["COUNTER"] - decode(engaged_frame)["COUNTER"]) % 16
        assert behind == built  # the actuator saw a counter `built` ahead of the replayed one
        echoes, conflicts = stats.own_echoes, stats.tx_conflicts
        replay = can.Message(arbitration_id=engaged_frame.arbitration_id, is_extended_id=False,
                             data=bytes(engaged_frame.data))
        h.bridge.on_frame(replay, h.t + CYCLE / 2)
        if built == 1:  # the first copy within 80 ms of the last engaged cycle: taken as our echo
            assert (stats.own_echoes, stats.tx_conflicts) == (echoes + 1, conflicts)
        else:  # an echo comes back once (and from the 8th frame on it is out of the window): a conflict
            assert (stats.own_echoes, stats.tx_conflicts) == (echoes, conflicts + 1)
