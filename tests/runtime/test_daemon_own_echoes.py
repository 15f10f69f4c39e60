"""The daemon on a virtual bus that echoes its frames (python-can's ``receive_own_messages``): every echo is
ours, never a transmit-ID conflict, also around failed sends whose frames the bridge takes back (the echo
order rule of dbw_bridge/safety/conflict.py; a false conflict is a SAFE_STOP on the road).

Real threads and real time: the waits return as soon as their condition holds; only the order of events and
the counts are checked, never how fast.
"""

from __future__ import annotations

import dataclasses

import can
from runtime_helpers import engage, wait_until
from test_daemon import FlakyBus, Switch

from dbw_bridge.runtime import make_bus_factory, receive_filters
from dbw_bridge.safety import DbwState

PATIENCE = 10.0  # [s] a loaded 2-core machine can hold a thread back for a second


class EchoingFlakyBus(FlakyBus):
    """:class:`FlakyBus` whose virtual bus echoes every frame it sends."""

    def __init__(self, channel: str, switch: Switch, can_filters: object = None) -> None:
        super().__init__(channel, switch, can_filters)
        self._inner.shutdown()
        self._inner = can.Bus(interface="virtual", channel=channel, receive_own_messages=True)


def test_every_echo_of_the_daemon_is_its_own(reference_config, channel, vehicle, start_daemon) -> None:
    bus = dataclasses.replace(reference_config.bus, interface="virtual", channel=channel, bitrate=None,
                              receive_own_messages=True)
    running = start_daemon(make_bus_factory(bus, receive_filters(reference_config)))
    engage(vehicle, timeout=PATIENCE)
    daemon, bridge = running.daemon, running.daemon.bridge
    assert wait_until(lambda: bridge.stats.own_echoes >= 300, PATIENCE)
    running.stop()
    assert bridge.stats.tx_conflicts == 0
    assert 0.9 * daemon.stats.tx_frames <= bridge.stats.own_echoes <= daemon.stats.tx_frames  # each once at most


def test_frames_not_sent_and_their_echoes_after_the_bus_is_back_are_no_conflict(
        reference_config, channel, vehicle, start_daemon) -> None:
    switch = Switch()

    def factory() -> can.BusABC:
        if switch.broken.is_set():
            raise can.CanInitializationError("cannot open (test: bus broken)")
        return EchoingFlakyBus(channel, switch, receive_filters(reference_config))

    running = start_daemon(factory)
    daemon, bridge = running.daemon, running.daemon.bridge
    engage(vehicle, timeout=PATIENCE)
    assert wait_until(lambda: bridge.stats.own_echoes >= 100, PATIENCE)
    switch.broken.set()  # send raises: the frames of the cycle are given back (Bridge.not_sent)
    assert wait_until(lambda: daemon.stats.tx_not_sent > 0 and bridge.state is DbwState.SAFE_STOP, PATIENCE)
    switch.broken.clear()
    echoes = bridge.stats.own_echoes
    assert wait_until(lambda: daemon.bus_up and bridge.stats.own_echoes >= echoes + 100, PATIENCE)
    running.stop()
    assert bridge.stats.tx_conflicts == 0
