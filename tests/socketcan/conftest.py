"""Fixtures for the tests that need a real SocketCAN interface.

These tests run inside the VM of ``tools/test-socketcan`` (see
docs/socketcan-vm.md), which sets ``DBW_SOCKETCAN`` to a CAN FD capable vcan
interface (mtu 72) and ``DBW_SOCKETCAN_CLASSIC`` to a classic one (mtu 16).
Anywhere else every test marked ``socketcan`` is skipped, before any fixture
runs, so the normal ``tools/test`` run stays fast and clean.

To add tests: put a ``test_*.py`` file here with
``pytestmark = pytest.mark.socketcan`` and use the fixtures below.
Subprocesses (``cansend``, ``candump``, ``dbw-bridge``) find their programs on
PATH: inside the VM the checkout's .venv comes first. Start long-running ones
(``dbw-bridge run``, ``dbw-bridge sim``) with the ``spawn`` fixture, which
stops them after the test. ``DBW_SOCKETCAN_OUT`` names the VM's writable
results directory (out/socketcan-vm on the host) for artifacts worth keeping.
"""

from __future__ import annotations

import os
import queue
import shutil
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

SKIP_REASON = "needs a real vcan interface: run tools/test-socketcan"


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    if os.environ.get("DBW_SOCKETCAN"):
        return
    skip = pytest.mark.skip(reason=SKIP_REASON)
    for item in items:
        if item.get_closest_marker("socketcan"):
            item.add_marker(skip)


@pytest.fixture(scope="session")
def vcan() -> str:
    """Name of the CAN FD capable vcan interface (``DBW_SOCKETCAN``)."""
    name = os.environ.get("DBW_SOCKETCAN")
    if not name:
        pytest.skip(SKIP_REASON)
    return name


@pytest.fixture(scope="session")
def vcan_classic() -> str:
    """Name of the classic-CAN-only vcan interface (``DBW_SOCKETCAN_CLASSIC``)."""
    name = os.environ.get("DBW_SOCKETCAN_CLASSIC")
    if not name:
        pytest.skip("DBW_SOCKETCAN_CLASSIC is not set (no classic vcan interface)")
    return name


@pytest.fixture
def open_bus(vcan: str) -> Iterator:
    """``open_bus(**kwargs)`` opens a python-can socketcan bus (on ``vcan``
    unless ``channel=`` is given) that is shut down after the test."""
    import can

    buses: list[can.BusABC] = []

    def _open(**kwargs) -> can.BusABC:
        kwargs.setdefault("channel", vcan)
        bus = can.Bus(interface="socketcan", **kwargs)
        buses.append(bus)
        return bus

    yield _open
    for bus in buses:
        bus.shutdown()


@pytest.fixture
def spawn(tmp_path) -> Iterator[Callable[..., subprocess.Popen]]:
    """``spawn(*argv, **popen_kwargs)``: start a background process, its stdout
    and stderr going to ``tmp_path/<name>-<n>.log`` unless redirected; each one
    still running after the test gets SIGTERM, then SIGKILL after 10 s."""
    procs: list[subprocess.Popen] = []
    logs = []

    def _spawn(*argv: str, **kwargs) -> subprocess.Popen:
        if "stdout" not in kwargs:
            log = open(tmp_path / f"{Path(argv[0]).name}-{len(procs)}.log", "wb")
            logs.append(log)
            kwargs["stdout"] = log
            kwargs.setdefault("stderr", subprocess.STDOUT)
        proc = subprocess.Popen(list(argv), **kwargs)
        procs.append(proc)
        return proc

    yield _spawn
    for proc in procs:
        if proc.poll() is None:
            proc.terminate()
    for proc in procs:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    for log in logs:
        log.close()


def _program(name: str) -> str:
    path = shutil.which(name)
    if path is None:
        pytest.fail(f"{name} not found on PATH: install can-utils (tools/test-socketcan does)")
    return path


@pytest.fixture
def cansend() -> Callable[[str, str], None]:
    """``cansend(channel, "123#DEADBEEF")``: send one frame with can-utils'
    ``cansend`` in a subprocess."""

    def _send(channel: str, frame: str) -> None:
        subprocess.run([_program("cansend"), channel, frame], check=True, timeout=10)

    return _send


class Candump:
    """A ``candump -L`` subprocess whose output lines are collected by a thread.

    ``start()`` returns once candump demonstrably receives: it sends a probe
    frame (id PROBE_ID) until candump prints it. Probe lines are dropped.
    """

    PROBE_ID = 0x7FF
    PROBE = "7FF#DB"

    def __init__(self, channel: str, *args: str) -> None:
        self.channel = channel
        self.cmd = ["stdbuf", "-oL", _program("candump"), "-L", *args, channel]
        self.lines: queue.Queue[str] = queue.Queue()
        self.proc: subprocess.Popen[str] | None = None

    def start(self, timeout: float = 10.0) -> Candump:
        import can

        self.proc = subprocess.Popen(self.cmd, stdout=subprocess.PIPE, text=True)
        threading.Thread(target=self._read, daemon=True).start()
        probe = can.Message(arbitration_id=self.PROBE_ID, is_extended_id=False, data=b"\xdb")
        deadline = time.monotonic() + timeout
        with can.Bus(interface="socketcan", channel=self.channel) as bus:
            while True:
                bus.send(probe)
                try:
                    line = self.lines.get(timeout=0.1)
                except queue.Empty:
                    line = ""
                if line.endswith(f" {self.channel} {self.PROBE}"):
                    break
                if time.monotonic() > deadline or self.proc.poll() is not None:
                    self.stop()
                    pytest.fail(f"candump did not start receiving on {self.channel}")
        # drain the other probe copies that may still arrive
        time.sleep(0.1)
        while not self.lines.empty():
            self.lines.get_nowait()
        return self

    def _read(self) -> None:
        assert self.proc is not None and self.proc.stdout is not None
        for line in self.proc.stdout:
            self.lines.put(line.rstrip("\n"))

    def read(self, count: int, timeout: float = 5.0) -> list[str]:
        """The next ``count`` lines that are not probes; fails on timeout."""
        got: list[str] = []
        deadline = time.monotonic() + timeout
        while len(got) < count:
            try:
                line = self.lines.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                pytest.fail(f"candump printed {len(got)} of {count} frames: {got}")
            if not line.endswith(f" {self.PROBE}"):
                got.append(line)
        return got

    def stop(self) -> None:
        if self.proc is not None and self.proc.poll() is None:
            self.proc.terminate()
            self.proc.wait(timeout=10)


@pytest.fixture
def candump(vcan: str) -> Iterator[Callable[..., Candump]]:
    """``candump(*args, channel=vcan)``: a started :class:`Candump`, stopped after the test."""
    dumps: list[Candump] = []

    def _start(*args: str, channel: str = vcan) -> Candump:
        dump = Candump(channel, *args)
        dumps.append(dump)
        return dump.start()

    yield _start
    for dump in dumps:
        dump.stop()
