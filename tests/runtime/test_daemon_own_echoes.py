"""The daemon on a virtual bus that echoes its frames (python-can's ``receive_own_messages``): every echo is
ours, never a transmit-ID conflict, also around failed sends whose frames the bridge takes back (the echo
order rule of dbw_bridge/safety/conflict.py; a false conflict is a SAFE_STOP on the road).

Real threads and real time: the waits return as soon as their condition holds; only the order of events and
the counts are checked, never how fast. A host that holds the receive thread back for more than
``ECHO_DEPTH`` cycles (80 ms; a loaded 2-core test machine does, now and then) brings our echoes back later
than the window keeps our frames: those are conflicts by design (docs/safety.md, "Limits"; every input has
timed out by then). So each conflict is checked to be exactly that, a late echo: one of our own frames,
arriving while ``ECHO_DEPTH`` newer ones still waited for theirs; never anything else.
"""

from __future__ import annotations

import dataclasses
from collections import deque

import can
import pytest
from runtime_helpers import engage, wait_until
from test_daemon import FlakyBus, Switch

from dbw_bridge.runtime import make_bus_factory, receive_filters
from dbw_bridge.safety import DbwState, conflict

PATIENCE = 10.0  # [s] a loaded 2-core machine can hold a thread back for a second


class LateEchoes:
    """Every frame the bridge builds (through the conflict monitor's deques) and every conflict, with whether
    it was a late echo: a frame built before, received while the window was full of newer unechoed ones."""

    def __init__(self, monkeypatch: pytest.MonkeyPatch) -> None:
        self.built: set[bytes] = set()
        self.other: list[str] = []  # conflicts that were not late echoes
        self.late = 0
        built = self.built

        class Recorded(deque):
            def append(self, data) -> None:
                built.add(bytes(data))
                super().append(data)

        real = conflict.TxConflictMonitor.received
        late = self

        def received(monitor, key, data, now):
            window = len(monitor.history(key))
            is_conflict = real(monitor, key, data, now)
            if is_conflict:
                if bytes(data) in built and window == conflict.ECHO_DEPTH:
                    late.late += 1
                else:
                    late.other.append(f"{key:#x} {bytes(data).hex()} (window {window}, ours: {bytes(data) in built})")
            return is_conflict

        monkeypatch.setattr(conflict, "deque", Recorded)
        monkeypatch.setattr(conflict.TxConflictMonitor, "received", received)


@pytest.fixture
def late_echoes(monkeypatch) -> LateEchoes:
    return LateEchoes(monkeypatch)


class EchoingFlakyBus(FlakyBus):
    """:class:`FlakyBus` whose virtual bus echoes every frame it sends."""

    def __init__(self, channel: str, switch: Switch, can_filters: object = None) -> None:
        super().__init__(channel, switch, can_filters)
        self._inner.shutdown()
        self._inner = can.Bus(interface="virtual", channel=channel, receive_own_messages=True)


def test_every_echo_of_the_daemon_is_its_own(reference_config, channel, vehicle, start_daemon, late_echoes) -> None:
    bus = dataclasses.replace(reference_config.bus, interface="virtual", channel=channel, bitrate=None,
                              receive_own_messages=True)
    running = start_daemon(make_bus_factory(bus, receive_filters(reference_config)))
    engage(vehicle, timeout=PATIENCE)
    daemon, bridge = running.daemon, running.daemon.bridge
    assert wait_until(lambda: bridge.stats.own_echoes >= 300, PATIENCE)
    running.stop()
    assert late_echoes.other == []
    assert bridge.stats.tx_conflicts == late_echoes.late  # 0 unless the host held the receive thread back
    assert 0.9 * daemon.stats.tx_frames <= bridge.stats.own_echoes <= daemon.stats.tx_frames  # each once at most


def test_frames_not_sent_and_their_echoes_after_the_bus_is_back_are_no_conflict(
        reference_config, channel, vehicle, start_daemon, late_echoes) -> None:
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
    assert late_echoes.other == []
    assert bridge.stats.tx_conflicts == late_echoes.late  # 0 unless the host held the receive thread back
