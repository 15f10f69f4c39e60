"""python-can's socketcan interface, kernel filters and can-utils on a real vcan.

Runs inside the tools/test-socketcan VM; skipped elsewhere (see conftest.py).
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

pytestmark = pytest.mark.socketcan

RECV_TIMEOUT = 5.0  # generous: the VM runs under software emulation


def _recv(bus: can.BusABC) -> can.Message:
    msg = bus.recv(timeout=RECV_TIMEOUT)
    assert msg is not None, f"nothing received on {bus.channel_info} within {RECV_TIMEOUT} s"
    return msg


def test_standard_frame_between_two_buses(open_bus) -> None:
    tx, rx = open_bus(), open_bus()
    tx.send(can.Message(arbitration_id=0x123, is_extended_id=False, data=b"\x01\x02\x03"))
    msg = _recv(rx)
    assert (msg.arbitration_id, msg.is_extended_id, msg.is_fd) == (0x123, False, False)
    assert bytes(msg.data) == b"\x01\x02\x03"
    assert msg.channel == os.environ["DBW_SOCKETCAN"]


def test_extended_frame_between_two_buses(open_bus) -> None:
    tx, rx = open_bus(), open_bus()
    tx.send(can.Message(arbitration_id=0x18DAF110, is_extended_id=True, data=bytes(range(8))))
    msg = _recv(rx)
    assert (msg.arbitration_id, msg.is_extended_id) == (0x18DAF110, True)
    assert bytes(msg.data) == bytes(range(8))


def test_remote_frame_between_two_buses(open_bus) -> None:
    tx, rx = open_bus(), open_bus()
    tx.send(can.Message(arbitration_id=0x321, is_extended_id=False, is_remote_frame=True, dlc=4))
    msg = _recv(rx)
    assert (msg.arbitration_id, msg.is_remote_frame, msg.dlc) == (0x321, True, 4)


def test_can_fd_frame_between_two_buses(open_bus) -> None:
    tx, rx = open_bus(fd=True), open_bus(fd=True)
    payload = bytes(range(64))
    tx.send(can.Message(arbitration_id=0x456, is_extended_id=False, is_fd=True,
                        bitrate_switch=True, data=payload))
    msg = _recv(rx)
    assert (msg.arbitration_id, msg.is_fd, msg.bitrate_switch) == (0x456, True, True)
    assert bytes(msg.data) == payload


def test_can_fd_frame_is_refused_by_a_classic_interface(open_bus, vcan_classic: str) -> None:
    tx = open_bus(channel=vcan_classic, fd=True)
    with pytest.raises(can.CanError):
        tx.send(can.Message(arbitration_id=0x456, is_fd=True, data=bytes(12)))


def test_own_messages_only_when_asked(open_bus) -> None:
    quiet, loud = open_bus(), open_bus(receive_own_messages=True)
    quiet.send(can.Message(arbitration_id=0x10, is_extended_id=False, data=b"q"))
    loud.send(can.Message(arbitration_id=0x11, is_extended_id=False, data=b"l"))
    got = [_recv(loud).arbitration_id, _recv(loud).arbitration_id]
    assert got == [0x10, 0x11]
    assert _recv(quiet).arbitration_id == 0x11
    assert quiet.recv(timeout=0.2) is None


def _kernel_filters(channel: str) -> list[tuple[int, int]]:
    """(can_id, can_mask) of the kernel's filtered receivers on ``channel``."""
    text = Path("/proc/net/can/rcvlist_fil").read_text()
    return [(int(f[1], 16), int(f[2], 16)) for f in map(str.split, text.splitlines())
            if len(f) >= 3 and f[0] == channel]


def test_kernel_filter_drops_other_standard_ids(open_bus, cansend, vcan: str) -> None:
    rx = open_bus(can_filters=[{"can_id": 0x123, "can_mask": 0x7FF, "extended": False}])
    # The filter is installed in the kernel (CAN_RAW_FILTER), not applied by python-can.
    assert (0x123, 0x800007FF) in _kernel_filters(vcan)  # "extended": False adds EFF to the mask
    for frame in ("456#01", "124#02", "12345678#03", "123#AA", "7FF#04"):
        cansend(vcan, frame)
    msg = _recv(rx)
    assert (msg.arbitration_id, bytes(msg.data)) == (0x123, b"\xaa")
    assert rx.recv(timeout=0.3) is None


def test_kernel_filter_on_extended_ids_with_a_mask(open_bus, cansend, vcan: str) -> None:
    # Accept 0x18DAF1xx only (a UDS-like response range), extended frames only.
    rx = open_bus(can_filters=[{"can_id": 0x18DAF100, "can_mask": 0x1FFFFF00, "extended": True}])
    for frame in ("18DAF210#01", "18DAF155#02", "100#03", "18DAF1FF#04", "18DBF100#05"):
        cansend(vcan, frame)
    got = [_recv(rx), _recv(rx)]
    assert [(m.arbitration_id, m.is_extended_id, bytes(m.data)) for m in got] == [
        (0x18DAF155, True, b"\x02"), (0x18DAF1FF, True, b"\x04")]
    assert rx.recv(timeout=0.3) is None


_CANDUMP_LINE = re.compile(r"^\((\d+\.\d{6})\) (\S+) ([0-9A-F]+)(#|##)([0-9A-F]*)$")


def test_candump_records_frames_from_python_with_kernel_timestamps(
        open_bus, candump, vcan: str) -> None:
    dump = candump()
    tx, rx = open_bus(fd=True), open_bus(fd=True)
    frames = [
        can.Message(arbitration_id=0x0AA, is_extended_id=False, data=b"\xde\xad\xbe\xef"),
        can.Message(arbitration_id=0x1ABCDE0F, is_extended_id=True, data=b"\x00\x11"),
        can.Message(arbitration_id=0x0BB, is_extended_id=False, is_fd=True,
                    bitrate_switch=True, data=bytes(range(16))),
    ]
    before = time.time()
    for frame in frames:
        tx.send(frame)
        time.sleep(0.01)
    lines = dump.read(len(frames))
    after = time.time()
    received = [_recv(rx) for _ in frames]

    parsed = [_CANDUMP_LINE.match(line) for line in lines]
    assert all(parsed), lines
    stamps = [float(m[1]) for m in parsed]
    assert [m[2] for m in parsed] == [vcan] * 3
    assert [m[3] for m in parsed] == ["0AA", "1ABCDE0F", "0BB"]
    assert [m[4] for m in parsed] == ["#", "#", "##"]  # "##": CAN FD
    fd_flags, fd_data = int(parsed[2][5][0], 16), parsed[2][5][1:]
    assert fd_flags & 0x1  # CANFD_BRS (newer kernels also report CANFD_FDF, 0x4)
    assert [m[5] for m in parsed[:2]] + [fd_data] == [
        "DEADBEEF", "0011", bytes(range(16)).hex().upper()]
    # Wall-clock timestamps taken in the kernel: in order, within the sending
    # window, and the very same stamp python-can's socket sees for each frame.
    assert before - 0.001 <= stamps[0] <= stamps[1] <= stamps[2] <= after + 0.001
    for stamp, msg in zip(stamps, received):
        assert abs(stamp - msg.timestamp) < 0.0005, (stamp, msg.timestamp)


def test_a_spawned_candump_exits_after_its_frame(open_bus, spawn, vcan: str) -> None:
    """The pattern for background processes: keep sending until they react."""
    proc = spawn("candump", "-L", "-n", "1", f"{vcan},321:7FF", stdout=subprocess.PIPE, text=True)
    tx = open_bus()
    deadline = time.monotonic() + 10
    while proc.poll() is None and time.monotonic() < deadline:
        tx.send(can.Message(arbitration_id=0x321, is_extended_id=False, data=b"\x42"))
        time.sleep(0.05)
    out, _ = proc.communicate(timeout=5)
    assert proc.returncode == 0
    assert out.strip().endswith(f"{vcan} 321#42")


def test_dbw_bridge_cli_runs_from_the_checkouts_venv() -> None:
    """Daemon tests will start `dbw-bridge run` / `dbw-bridge sim` as subprocesses."""
    exe = shutil.which("dbw-bridge")
    assert exe is not None and Path(exe).parent == Path(sys.executable).parent
    done = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "usage: dbw-bridge" in done.stdout
