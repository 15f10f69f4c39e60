"""Fixtures for the daemon tests: the reference config, unique virtual channels, a running daemon."""

from __future__ import annotations

import dataclasses
import signal
import threading
import uuid
from collections.abc import Callable, Iterator

import can
import pytest

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import BridgeConfig, load_config
from dbw_bridge.runtime import Daemon, DaemonOptions, make_bus_factory, receive_filters
from dbw_bridge.runtime.scripted import ScriptedVehicle
from runtime_helpers import FAST, REFERENCE_CONFIG, Running


@pytest.fixture(scope="session")
def reference_config() -> BridgeConfig:
    return load_config(REFERENCE_CONFIG)


@pytest.fixture
def channel() -> str:
    """A virtual channel name no other test uses."""
    return f"dbw-test-{uuid.uuid4().hex}"


@pytest.fixture
def virtual_factory(reference_config: BridgeConfig, channel: str) -> Callable[[], can.BusABC]:
    bus = dataclasses.replace(reference_config.bus, interface="virtual", channel=channel, bitrate=None)
    return make_bus_factory(bus, receive_filters(reference_config))


@pytest.fixture
def vehicle(reference_config: BridgeConfig, channel: str) -> Iterator[ScriptedVehicle]:
    """A scripted reference vehicle and planner on the test's channel (started)."""
    with ScriptedVehicle(can.Bus(interface="virtual", channel=channel), reference_config.dbc_path) as car:
        yield car


@pytest.fixture
def listener(reference_config: BridgeConfig, channel: str) -> Iterator[ScriptedVehicle]:
    """A recorder on the test's channel that sends nothing (a vehicle whose send loop never starts)."""
    car = ScriptedVehicle(can.Bus(interface="virtual", channel=channel), reference_config.dbc_path)
    car.start(send=False)
    yield car
    car.stop()


@pytest.fixture
def start_daemon(reference_config: BridgeConfig) -> Iterator[Callable[..., Running]]:
    """``start_daemon(factory, options=FAST, bridge=None)`` -> :class:`Running`; stopped at teardown."""
    running: list[Running] = []

    def start(
        factory: Callable[[], can.BusABC], options: DaemonOptions = FAST, bridge: Bridge | None = None
    ) -> Running:
        daemon = Daemon(factory, bridge if bridge is not None else Bridge(reference_config), options=options)
        stop = threading.Event()
        errors: list[BaseException] = []

        def target() -> None:
            try:
                daemon.run(stop)
            except BaseException as error:  # handed to the test by Running.stop
                errors.append(error)

        thread = threading.Thread(target=target, name="daemon-under-test", daemon=True)
        thread.start()
        handle = Running(daemon, stop, thread, errors)
        running.append(handle)
        return handle

    yield start
    for handle in running:
        handle.stop_event.set()
        handle.thread.join(5.0)


@pytest.fixture
def restore_signals() -> Iterator[None]:
    """Put SIGINT/SIGTERM handlers back after a test that installs the daemon's."""
    saved = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    yield
    for sig, handler in saved.items():
        signal.signal(sig, handler)


