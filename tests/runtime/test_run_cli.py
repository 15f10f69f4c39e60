"""``dbw-bridge run``: flags, exit codes and the signal path, on the virtual interface."""

from __future__ import annotations

import argparse
import json
import os
import signal
import threading
import time

import can
import pytest
from paths import REFERENCE_CONFIG

import dbw_bridge.cli.run as run_cli
from dbw_bridge.cli import main
from dbw_bridge.config import BusConfig
from dbw_bridge.safety import DbwState

ARGS = ["run", "--config", str(REFERENCE_CONFIG), "--interface", "virtual", "--status", "never"]


def test_flags_override_the_config_bus_section() -> None:
    args = argparse.Namespace(interface="virtual", channel="x", bitrate=None, fd=None)
    bus = run_cli.bus_config(args, BusConfig("socketcan", "can0", 500000))
    assert bus == BusConfig("virtual", "x", 500000)


def test_unknown_interface_exits_2(restore_signals, capsys) -> None:
    assert main(["run", "--config", str(REFERENCE_CONFIG), "--interface", "nosuchbus"]) == 2
    assert "'nosuchbus' is not a python-can interface" in capsys.readouterr().err


def test_fd_on_a_classic_bus_exits_2(restore_signals, channel, capsys) -> None:
    assert main([*ARGS, "--channel", channel, "--fd"]) == 2
    assert "not CAN FD" in capsys.readouterr().err


def test_no_retry_and_no_bus_exits_3(restore_signals, monkeypatch, capsys) -> None:
    def factory_that_fails(bus, filters):
        def open_bus() -> can.BusABC:
            raise can.CanInitializationError("no such device (test)")

        return open_bus

    monkeypatch.setattr(run_cli, "make_bus_factory", factory_that_fails)
    assert main([*ARGS, "--no-retry"]) == 3
    assert "cannot open the bus: no such device" in capsys.readouterr().err


def test_signal_handler_sets_the_stop_event(restore_signals) -> None:
    stop = threading.Event()
    handler = run_cli.install_signal_handlers(stop)
    assert signal.getsignal(signal.SIGTERM) is handler and signal.getsignal(signal.SIGINT) is handler
    handler(signal.SIGINT, None)
    assert stop.is_set()


@pytest.mark.realtime
def test_sigterm_stops_cleanly_with_enable_0_and_json_logs(restore_signals, channel, vehicle, capsys) -> None:
    """The whole command: SIGTERM from another thread once the handler is in place, exit 0."""
    original = signal.getsignal(signal.SIGTERM)
    vehicle.inputs.target_speed = 5.0

    def engage_then_terminate() -> None:
        deadline = time.monotonic() + 3.0
        while signal.getsignal(signal.SIGTERM) is original:  # never kill before the handler is in place
            if time.monotonic() > deadline:
                return
            time.sleep(0.005)
        vehicle.wait_for("DBW_STATUS", lambda v: v["DBW_STATE"] == DbwState.READY, 1.0)
        vehicle.inputs.engage_request = True
        vehicle.wait_for("DBW_STATUS", lambda v: v["DBW_STATE"] == DbwState.ENGAGED, 1.0)
        os.kill(os.getpid(), signal.SIGTERM)

    killer = threading.Thread(target=engage_then_terminate, daemon=True)
    killer.start()
    code = main(["--log-level", "INFO", *ARGS, "--channel", channel, "--log-format", "json"])
    killer.join(2.0)
    time.sleep(0.05)
    assert code == 0
    status = vehicle.frames("DBW_STATUS")
    assert any(v["DBW_STATE"] == DbwState.ENGAGED for _, v in status)
    assert status[-1][1]["DBW_STATE"] == DbwState.OFF
    assert vehicle.frames("THROTTLE_CMD")[-1][1]["THROTTLE_ENABLE"] == 0
    assert vehicle.frames("BRAKE_CMD")[-1][1]["BRAKE_ENABLE"] == 0
    records = [json.loads(line) for line in capsys.readouterr().err.splitlines() if line.startswith("{")]
    messages = [r["message"] for r in records]
    assert "SIGTERM received: stopping" in messages
    assert any(m.startswith("READY -> ENGAGED") for m in messages)
    final = records[-1]
    assert final["message"].startswith("stopped after") and final["daemon"]["tx_errors"] == 0
