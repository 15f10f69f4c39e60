"""A scripted reference vehicle and planner on a real python-can bus (tests and benchmarks).

:class:`ScriptedVehicle` sends the reference vehicle's reports and the
planner's target on their periods from the DBC (VEHICLE_SPEED_RPT and IMU_RPT
every 10 ms, GEAR_RPT, DRIVER_RPT and LON_TARGET every 20 ms) with valid
counters and CRC, and records every frame it receives with its monotonic
receive time. Its inputs (:class:`VehicleInputs`) may be changed while it
runs. It speaks the reference vehicle's DBC (``dbc/dbw_reference.dbc``), not
an arbitrary config.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import can

from dbw_bridge.codec import DbcCodec
from dbw_bridge.e2e import E2ESender, make_scheme

log = logging.getLogger(__name__)

REPORTS = ("VEHICLE_SPEED_RPT", "GEAR_RPT", "IMU_RPT", "DRIVER_RPT", "LON_TARGET")
GEARS = {"park": 0, "reverse": 1, "neutral": 2, "drive": 3, "invalid": 7}


@dataclass(slots=True)
class VehicleInputs:
    """What the scripted vehicle and planner report (changed freely while running)."""

    speed_kph: float = 0.0
    direction: int = 0  # 0 STANDSTILL, 1 FORWARD, 2 REVERSE
    gear: str = "drive"
    pitch_deg: float = 0.0
    long_accel: float = 0.0
    driver_brake_pct: float = 0.0
    driver_throttle_pct: float = 0.0
    brake_pressed: bool = False
    disengage_button: bool = False
    target_speed: float = 0.0  # [m/s]
    target_accel: float = 0.0  # [m/s^2]
    stop_distance: float = 655.35  # [m]; 655.35 = no stop ahead
    engage_request: bool = False
    target_reverse: bool = False


class ScriptedVehicle:
    """Sends the reference reports from a thread and records what it receives.

    ``bus`` is an open bus of its own (e.g. another ``virtual`` bus object on
    the daemon's channel); the vehicle closes it in :meth:`stop`.
    """

    def __init__(self, bus: can.BusABC, dbc_path: Any, inputs: VehicleInputs | None = None) -> None:
        self.bus = bus
        self.inputs = inputs if inputs is not None else VehicleInputs()
        self.codec = DbcCodec.from_file(dbc_path)
        self.received: list[tuple[float, can.Message]] = []
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._threads: list[threading.Thread] = []
        self._send_errors = 0
        self._plan = []
        for name in REPORTS:
            layout = self.codec.message(name)
            sender = E2ESender(make_scheme("crc8_j1850", layout.length), layout.frame_id)
            self._plan.append((name, layout.frame_id, layout.cycle_time or 0.01, sender))

    # --- lifecycle

    def start(self, send: bool = True) -> ScriptedVehicle:
        """Start recording, and sending unless ``send`` is false (a silent listener)."""
        loops = ((self._send_loop, "vehicle-tx"), (self._recv_loop, "vehicle-rx")) if send else (
            (self._recv_loop, "vehicle-rx"),
        )
        for target, name in loops:
            thread = threading.Thread(target=target, name=name, daemon=True)
            thread.start()
            self._threads.append(thread)
        return self

    def stop(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(timeout=2.0)
        self._threads.clear()
        self.bus.shutdown()

    def __enter__(self) -> ScriptedVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- frames

    def payload(self, name: str) -> dict[str, float]:
        """The signal values of one report from the current inputs (COUNTER/CHECKSUM filled later)."""
        i = self.inputs
        if name == "VEHICLE_SPEED_RPT":
            values = {"VEH_SPEED": i.speed_kph, "DIRECTION": i.direction, "SPEED_VALID": 1}
        elif name == "GEAR_RPT":
            values = {"GEAR_STATE": GEARS[i.gear]}
        elif name == "IMU_RPT":
            values = {"PITCH_ANGLE": i.pitch_deg, "LONG_ACCEL": i.long_accel, "IMU_VALID": 1}
        elif name == "DRIVER_RPT":
            values = {
                "BRAKE_PEDAL_DRIVER": i.driver_brake_pct,
                "THROTTLE_PEDAL_DRIVER": i.driver_throttle_pct,
                "BRAKE_PRESSED": int(i.brake_pressed),
                "DISENGAGE_BUTTON": int(i.disengage_button),
            }
        else:
            values = {
                "TARGET_SPEED": i.target_speed,
                "TARGET_ACCEL": i.target_accel,
                "STOP_DISTANCE": i.stop_distance,
                "ENGAGE_REQUEST": int(i.engage_request),
                "TARGET_DIRECTION": int(i.target_reverse),
            }
        values.update(COUNTER=0, CHECKSUM=0)
        return values

    def frame(self, name: str, frame_id: int, sender: E2ESender) -> can.Message:
        data = sender.protect(self.codec.encode(name, self.payload(name)))
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False)

    def frames_for_cycle(self, k: int) -> list[can.Message]:
        """The reports due in 10 ms cycle ``k`` (each call advances their E2E counters)."""
        return [
            self.frame(name, frame_id, sender)
            for name, frame_id, period, sender in self._plan
            if k % max(1, round(period / 0.01)) == 0
        ]

    def _send_loop(self) -> None:
        t0 = time.monotonic()
        k = 0
        while not self._stop.is_set():
            now = t0 + k * 0.01
            delay = now - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            for msg in self.frames_for_cycle(k):
                try:
                    self.bus.send(msg)
                except can.CanError:
                    self._send_errors += 1
            k += 1

    def _recv_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.bus.recv(0.05)
            except can.CanError:
                self._stop.wait(0.05)
                continue
            if msg is not None:
                with self._lock:
                    self.received.append((time.monotonic(), msg))

    # --- what was received

    def messages(self, name: str) -> list[can.Message]:
        """Every received frame of message ``name``, as received."""
        frame_id = self.codec.message(name).frame_id
        with self._lock:
            return [m for _, m in self.received if m.arbitration_id == frame_id]

    def frames(self, name: str) -> list[tuple[float, dict[str, float | int]]]:
        """``(receive time, decoded values)`` of every received frame of message ``name``."""
        frame_id = self.codec.message(name).frame_id
        with self._lock:
            got = [(t, m) for t, m in self.received if m.arbitration_id == frame_id]
        return [(t, self.codec.decode(frame_id, bytes(m.data))) for t, m in got]

    def last(self, name: str) -> dict[str, float | int] | None:
        """The last received frame of ``name``, decoded (None before the first)."""
        frames = self.frames(name)
        return frames[-1][1] if frames else None

    def wait_for(self, name: str, predicate: Any, timeout: float = 1.0) -> dict[str, float | int] | None:
        """Wait until a frame of ``name`` received from now on satisfies ``predicate``; None on timeout."""
        start = time.monotonic()
        deadline = start + timeout
        while time.monotonic() < deadline:
            for t, values in reversed(self.frames(name)):
                if t < start:
                    break
                if predicate(values):
                    return values
            time.sleep(0.005)
        return None
