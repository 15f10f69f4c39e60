"""The daemon on python-can's ``virtual`` bus, in one process (daemon in a thread).

Each test uses its own virtual channel and runs for well under 2 s of wall
clock. The scripted vehicle (``dbw_bridge.runtime.scripted``) sends the
reference reports with valid counters and CRC and records what it receives.
"""

from __future__ import annotations

import statistics
import threading
import time

import can
import pytest
from runtime_helpers import FAST, FakeClock, engage, wait_until

from dbw_bridge.bridge import Bridge
from dbw_bridge.e2e import E2EReceiver, E2EStatus, make_scheme
from dbw_bridge.errors import BusError
from dbw_bridge.runtime import Daemon, DaemonOptions
from dbw_bridge.safety import DbwState, Fault

pytestmark = pytest.mark.realtime

CAN_BUS = int(Fault.CAN_BUS)


class Switch:
    """Shared state of the flaky buses of one test: broken or not, and what was called."""

    def __init__(self) -> None:
        self.broken = threading.Event()
        self.recv_raises = 0  # the next N recv() calls raise
        self.send_calls = 0
        self.opens = 0


class FlakyBus(can.BusABC):
    """A virtual bus whose send raises while the switch is broken and whose recv can be made to raise."""

    def __init__(self, channel: str, switch: Switch, can_filters: object = None) -> None:
        self._inner = can.Bus(interface="virtual", channel=channel)
        self._switch = switch
        super().__init__(channel=channel, can_filters=can_filters)
        self.channel_info = f"flaky virtual {channel}"

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self._switch.send_calls += 1
        if self._switch.broken.is_set():
            raise can.CanOperationError("send failed (test: bus broken)")
        self._inner.send(msg, timeout)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self._switch.recv_raises > 0:
            self._switch.recv_raises -= 1
            raise can.CanOperationError("recv failed (test)")
        return self._inner.recv(timeout), False

    def shutdown(self) -> None:
        super().shutdown()
        self._inner.shutdown()


def flaky_factory(channel: str, switch: Switch, filters: object = None):
    def factory() -> can.BusABC:
        if switch.broken.is_set():
            raise can.CanInitializationError("cannot open (test: bus broken)")
        switch.opens += 1
        return FlakyBus(channel, switch, filters)

    return factory


def _e2e_ok(frames: list[can.Message], frame_id: int) -> bool:
    receiver = E2EReceiver(make_scheme("crc8_j1850", 8), frame_id)
    return all(receiver.check(bytes(m.data)) is E2EStatus.OK for m in frames)


def test_steady_frames_when_not_engaged(virtual_factory, listener, start_daemon) -> None:
    # Counted up to 40 throttle frames rather than over a fixed sleep: a loaded machine skips deadlines
    # (counted in stats.skipped_deadlines), it never sends late cycles back to back.
    started = time.monotonic()
    running = start_daemon(virtual_factory)
    assert wait_until(lambda: len(listener.frames("THROTTLE_CMD")) >= 40, timeout=10.0)
    running.stop()
    elapsed = time.monotonic() - started
    throttle = listener.frames("THROTTLE_CMD")
    brake = listener.frames("BRAKE_CMD")
    status = listener.frames("DBW_STATUS")
    assert len(throttle) <= elapsed / 0.010 + 2 and len(status) <= elapsed / 0.020 + 2  # no bursts
    assert abs(len(brake) - len(throttle)) <= 1  # one of each per cycle
    skipped = running.daemon.stats.skipped_deadlines
    assert abs(len(status) - len(throttle) / 2) <= 2 + skipped  # every second cycle (a skip moves it by one)
    # The period from the send stamps (the virtual bus stamps each frame as the daemon sends it) of the first
    # 20 status and 40 command frames, all sent before the stop: never faster than the period (no bursts
    # after a late cycle); on time if the loop met every deadline. (A late wake-up delays one stamp by any
    # amount on a loaded machine, so there is no upper bound beyond the frames coming at all.)
    for name, period, n in (("THROTTLE_CMD", 0.010, 40), ("DBW_STATUS", 0.020, 20)):
        sent = [m.timestamp for m in listener.messages(name)][:n]
        assert sent[-1] - sent[0] >= 0.8 * period * (n - 1), name
        if skipped == 0:
            assert 0.9 * period <= statistics.median(b - a for a, b in zip(sent, sent[1:])) <= 1.1 * period, name
    assert all(v["THROTTLE_ENABLE"] == 0 and v["THROTTLE_PEDAL_CMD"] == 0 for _, v in throttle)
    assert all(v["BRAKE_ENABLE"] == 0 and v["BRAKE_PEDAL_CMD"] == 0 for _, v in brake)
    assert all(v["DBW_STATE"] == DbwState.OFF for _, v in status)  # no vehicle: inputs time out
    for name, frame_id in (("THROTTLE_CMD", 0x200), ("BRAKE_CMD", 0x201), ("DBW_STATUS", 0x202)):
        assert _e2e_ok(listener.messages(name), frame_id), name
    stats = running.daemon.stats
    assert stats.tx_errors == 0 and stats.rx_dropped == 0 and stats.bus_opens == 1


def test_engages_with_scripted_vehicle(virtual_factory, vehicle, start_daemon) -> None:
    running = start_daemon(virtual_factory)
    engage(vehicle)
    assert vehicle.wait_for("THROTTLE_CMD", lambda v: v["THROTTLE_ENABLE"] == 1, 2.0)
    bridge = running.daemon.bridge
    # every scripted frame passed its E2E check (checksum, length, counter sequence); a frame the scripted
    # vehicle's thread sent late on a loaded machine fails only the counter-against-time check, as it should
    assert {reason for _, reason in bridge.stats.rejected} <= {"LATE_COUNTER"}, bridge.stats.rejected
    running.stop()
    for name in ("VEHICLE_SPEED_RPT", "GEAR_RPT", "IMU_RPT", "DRIVER_RPT", "LON_TARGET"):
        assert bridge.stats.accepted[name] > 0, name


def test_stop_sends_enable_0_and_state_off(virtual_factory, vehicle, start_daemon) -> None:
    running = start_daemon(virtual_factory)
    engage(vehicle)
    assert vehicle.wait_for("THROTTLE_CMD", lambda v: v["THROTTLE_ENABLE"] == 1, 2.0)
    running.stop()
    time.sleep(0.05)  # let the recorder pick up the last frames
    throttle, brake, status = (vehicle.frames(n) for n in ("THROTTLE_CMD", "BRAKE_CMD", "DBW_STATUS"))
    assert throttle[-1][1]["THROTTLE_ENABLE"] == 0 and throttle[-1][1]["THROTTLE_PEDAL_CMD"] == 0
    assert brake[-1][1]["BRAKE_ENABLE"] == 0 and brake[-1][1]["BRAKE_PEDAL_CMD"] == 0
    assert status[-1][1]["DBW_STATE"] == DbwState.OFF
    assert any(v["DBW_STATE"] == DbwState.ENGAGED for _, v in status)
    # the final frames continue the E2E counter sequence
    assert (throttle[-1][1]["COUNTER"] - throttle[-2][1]["COUNTER"]) % 16 == 1
    assert running.daemon.bridge.state is DbwState.OFF


def test_listen_only_never_sends(channel, reference_config, vehicle, start_daemon) -> None:
    switch = Switch()
    running = start_daemon(flaky_factory(channel, switch), options=DaemonOptions(listen_only=True, stats_interval=0))
    vehicle.inputs.target_speed = 5.0
    bridge = running.daemon.bridge
    engaged = False
    for _ in range(5):  # listen-only sends no status, so engage() cannot watch it: the same retry on the state
        vehicle.inputs.engage_request = False  # a starved vehicle thread can cost an engagement: edge again
        if not wait_until(lambda: bridge.state is DbwState.READY, 10.0):  # it decodes and decides
            continue
        vehicle.inputs.engage_request = True
        if engaged := wait_until(lambda: bridge.state is DbwState.ENGAGED, 2.0):
            break
    assert engaged, "never ENGAGED"
    running.stop()
    assert switch.send_calls == 0
    assert vehicle.frames("THROTTLE_CMD") == [] and vehicle.frames("DBW_STATUS") == []
    assert running.daemon.stats.tx_frames == 0 and running.daemon.stats.tx_not_sent > 0


def test_send_error_safe_stop_then_recovery(channel, vehicle, start_daemon) -> None:
    """Real threads and a virtual bus: the waits are generous (each returns as soon as its condition holds, so
    they cost nothing when the daemon is on time) so that a loaded machine only makes the test slower; the
    order of what must happen is what is checked, never how fast."""
    patience = 10.0  # [s] a loaded 2-core machine can hold a thread back for a second
    switch = Switch()
    running = start_daemon(flaky_factory(channel, switch))
    daemon, bridge = running.daemon, running.daemon.bridge
    engaged = None
    vehicle.inputs.target_speed = 5.0
    for _ in range(5):  # a stall of the loaded machine around the edge can cost an engagement: edge again
        vehicle.inputs.engage_request = False
        if vehicle.wait_for("DBW_STATUS", lambda v: v["DBW_STATE"] == DbwState.READY, patience) is None:
            continue
        vehicle.inputs.engage_request = True
        engaged = vehicle.wait_for("DBW_STATUS", lambda v: v["DBW_STATE"] == DbwState.ENGAGED, 2.0)
        if engaged is not None:
            break
    assert engaged is not None, "never ENGAGED"
    switch.broken.set()  # send raises, reopening fails
    assert wait_until(lambda: bridge.state is DbwState.SAFE_STOP, patience)
    assert daemon.stats.tx_errors >= 1 and bridge.stats.bus_errors >= 1
    assert wait_until(lambda: daemon.stats.bus_open_failures >= 1, patience)
    assert not daemon.bus_up
    switch.broken.clear()  # the bus comes back
    assert wait_until(lambda: daemon.bus_up and daemon.stats.bus_opens >= 2, patience)
    status = vehicle.wait_for("DBW_STATUS", lambda v: v["DBW_STATE"] == DbwState.SAFE_STOP, patience)
    assert status is not None and status["FAULT_FLAGS"] & CAN_BUS
    assert vehicle.wait_for("BRAKE_CMD", lambda v: v["BRAKE_ENABLE"] == 1 and v["BRAKE_PEDAL_CMD"] > 0, patience)
    assert bridge.state is DbwState.SAFE_STOP  # only the driver ends it, however long it took
    running.stop()


def test_recv_raises_is_reported_and_survived(channel, vehicle, start_daemon) -> None:
    switch = Switch()
    running = start_daemon(flaky_factory(channel, switch))
    daemon, bridge = running.daemon, running.daemon.bridge
    assert wait_until(lambda: bridge.state is DbwState.READY, 1.0)
    switch.recv_raises = 3
    assert wait_until(lambda: daemon.stats.rx_errors >= 3 and daemon.bus_up, 1.5)
    frames = daemon.stats.rx_frames
    assert wait_until(lambda: daemon.stats.rx_frames > frames + 10, 0.5)  # the receive thread lives on
    assert bridge.stats.bus_errors >= 3 and daemon.stats.bus_opens >= 4
    running.stop()


def test_bus_missing_at_start_with_retry_comes_up_later(channel, listener, start_daemon) -> None:
    switch = Switch()
    switch.broken.set()
    running = start_daemon(flaky_factory(channel, switch))
    daemon = running.daemon
    assert wait_until(lambda: daemon.stats.bus_open_failures >= 2, 1.0)
    assert listener.frames("THROTTLE_CMD") == []
    switch.broken.clear()
    assert listener.wait_for("THROTTLE_CMD", lambda v: v["THROTTLE_ENABLE"] == 0, 1.0)
    running.stop()


def test_bus_missing_at_start_without_retry_raises(channel, reference_config) -> None:
    switch = Switch()
    switch.broken.set()
    daemon = Daemon(flaky_factory(channel, switch), Bridge(reference_config), options=DaemonOptions(retry=False))
    with pytest.raises(BusError, match="cannot open the bus"):
        daemon.run(threading.Event())
    daemon.shutdown()  # a second shutdown is harmless


def test_receive_queue_overflow_is_counted(channel, reference_config, vehicle, start_daemon) -> None:
    options = DaemonOptions(queue_size=2, stats_interval=0)

    class SlowBridge(Bridge):
        def step(self, now: float) -> list[can.Message]:
            time.sleep(0.03)  # frames pile up while the cycle is busy
            return super().step(now)

    running = start_daemon(flaky_factory(channel, Switch()), options=options, bridge=SlowBridge(reference_config))
    assert wait_until(lambda: running.daemon.stats.rx_dropped > 0, 1.0)
    assert wait_until(lambda: running.daemon.stats.overruns > 0, 0.5)
    running.stop()


def test_virtual_bus_gets_the_receive_filters(virtual_factory) -> None:
    assert FAST.listen_only is False and FAST.retry is True  # the fixture's options change only the backoff
    bus = virtual_factory()
    try:
        assert bus.filters is not None and len(bus.filters) == 8  # 5 inputs and our 3 transmit ids (conflicts)
    finally:
        bus.shutdown()


def test_shutdown_from_another_thread_waits_for_run(virtual_factory, listener, start_daemon) -> None:
    running = start_daemon(virtual_factory)
    assert listener.wait_for("THROTTLE_CMD", lambda v: True, 0.5)
    running.daemon.shutdown()
    assert not running.thread.is_alive()
    running.daemon.shutdown()
    time.sleep(0.05)
    assert listener.frames("DBW_STATUS")[-1][1]["DBW_STATE"] == DbwState.OFF
    running.stop()


def test_reopen_backoff_doubles_up_to_the_maximum(reference_config) -> None:
    """In simulated time: the receive thread's steps and the control cycles driven by hand on a fake clock
    (1 ms apart), so a loaded machine cannot stretch a gap; the attempts fall on the schedule exactly."""
    clock = FakeClock(100.0)
    attempts: list[float] = []

    def factory() -> can.BusABC:
        attempts.append(clock.monotonic())
        raise can.CanInitializationError("interface down (test)")

    options = DaemonOptions(backoff_initial=0.04, backoff_max=0.16, rx_timeout=1e-6, stats_interval=0)
    bridge = Bridge(reference_config)
    daemon = Daemon(factory, bridge, clock=clock, options=options)
    daemon._open_first()
    for k in range(1, 1200):
        clock.t = round(100.0 + k * 0.001, 6)
        daemon._rx_once()  # the receive thread: reopens when the backoff is over
        if k % 10 == 0:
            daemon._cycle(clock.t)  # the control thread: hands every failed open to the core
    gaps = [round(b - a, 3) for a, b in zip(attempts, attempts[1:])]
    assert gaps[:7] == [0.04, 0.08, 0.16, 0.16, 0.16, 0.16, 0.16]
    assert daemon.stats.bus_open_failures == len(attempts)
    assert bridge.stats.bus_errors == len(attempts)  # every failed open keeps the fault raised
    assert bridge.state == DbwState.OFF
    daemon.shutdown()


def test_a_frame_the_core_chokes_on_does_not_stop_the_loop(channel, reference_config, vehicle, start_daemon) -> None:
    class ChokingBridge(Bridge):
        def on_frame(self, msg: can.Message, now: float) -> None:
            if msg.arbitration_id == 0x101:  # GEAR_RPT
                raise ValueError("test: core bug")
            super().on_frame(msg, now)

    running = start_daemon(flaky_factory(channel, Switch()), bridge=ChokingBridge(reference_config))
    assert wait_until(lambda: running.daemon.stats.frame_errors >= 5, 1.0)
    assert running.daemon.bridge.stats.accepted["VEHICLE_SPEED_RPT"] > 5
    running.stop()
