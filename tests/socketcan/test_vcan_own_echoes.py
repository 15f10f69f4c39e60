"""The echo order rule (dbw_bridge/safety/conflict.py) on a real SocketCAN socket: with
``receive_own_messages`` the kernel gives the bridge each of its frames back once, in the order sent, so
every echo is ours; a copy of one of them from another socket (a ``canplayer``) is a conflict.

The bridge is driven in simulated time by the scripted reference car (tests/reference_car.py, frames built
with cantools); only its outputs go through vcan. Runs inside the tools/test-socketcan VM.
"""

from __future__ import annotations

import time

import can
import pytest
from reference_car import CYCLE, engaged, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState

pytestmark = pytest.mark.socketcan

#: The bridge's transmit IDs (THROTTLE_CMD, BRAKE_CMD, DBW_STATUS): the sockets see nothing else.
FILTERS = [{"can_id": fid, "can_mask": 0x7FF, "extended": False} for fid in (0x200, 0x201, 0x202)]


def _drain(bus: can.BusABC, wait: float = 0.5) -> list[can.Message]:
    out = []
    deadline = time.monotonic() + wait
    while (msg := bus.recv(max(0.0, deadline - time.monotonic()) if not out else 0.05)) is not None:
        out.append(msg)
    return out


def test_the_kernel_echoes_each_frame_once_in_order_and_a_copy_is_a_conflict(open_bus) -> None:
    bus = open_bus(receive_own_messages=True, can_filters=FILTERS)
    other = open_bus(can_filters=FILTERS)
    h = engaged(Bridge(load_reference_config()), 36.0)
    sent = []
    for _ in range(100):
        for frame in h.run(CYCLE)[0].frames:
            bus.send(frame)
            sent.append(bytes(frame.data))
        for echo in _drain(bus, 0.2):
            h.bridge.on_frame(echo, h.t + 0.001)
    assert h.bridge.stats.own_echoes == len(sent) and h.bridge.stats.tx_conflicts == 0
    assert [bytes(m.data) for m in _drain(other)] == sent  # the other socket: each once, in order
    assert h.bridge.state == DbwState.ENGAGED
    last_throttle = h.cycles[-1].by_name("THROTTLE_CMD")
    other.send(can.Message(arbitration_id=last_throttle.arbitration_id, is_extended_id=False,
                           data=bytes(last_throttle.data)))
    for copy in _drain(bus):
        h.bridge.on_frame(copy, h.t + 0.001)
    assert h.bridge.stats.tx_conflicts == 1
    h.run(CYCLE)
    assert h.bridge.state == DbwState.SAFE_STOP
