"""Test harness: a scripted reference vehicle and planner feeding a Bridge in simulated time.

Frames are built with cantools (an oracle independent of the project's codec)
and the spec's CRC-8/SAE-J1850 written out bitwise here, so the bridge's own
codec and E2E code are never used to check themselves. Outputs are decoded
with cantools too.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import can
import cantools
from oracles import crc8_j1850_bitwise as crc8_j1850
from paths import REFERENCE_CONFIG, REFERENCE_DBC

DB = cantools.database.load_file(str(REFERENCE_DBC))

#: (message, period [s]) the car and the planner send.
PERIODIC = {
    "VEHICLE_SPEED_RPT": 0.01,
    "GEAR_RPT": 0.02,
    "IMU_RPT": 0.01,
    "DRIVER_RPT": 0.02,
    "LON_TARGET": 0.02,
}

CYCLE = 0.01


def protect(frame_id: int, payload: bytearray, counter: int) -> bytes:
    payload[6] = (payload[6] & 0xF0) | (counter & 0x0F)
    payload[7] = crc8_j1850(bytes([frame_id & 0xFF, frame_id >> 8]) + bytes(payload[:7]))
    return bytes(payload)


def crc_ok(msg: can.Message) -> bool:
    fid = msg.arbitration_id
    return msg.data[7] == crc8_j1850(bytes([fid & 0xFF, fid >> 8]) + bytes(msg.data[:7]))


def decode(msg: can.Message) -> dict:
    return DB.decode_message(msg.arbitration_id, msg.data, decode_choices=False)


@dataclass
class CarInputs:
    """Physical values the scripted car and planner report (DBC units)."""

    VEH_SPEED: float = 0.0  # km/h
    DIRECTION: int = 0
    SPEED_VALID: int = 1
    GEAR_STATE: int = 3  # DRIVE
    PITCH_ANGLE: float = 0.0  # deg
    LONG_ACCEL: float = 0.0
    IMU_VALID: int = 1
    BRAKE_PEDAL_DRIVER: float = 0.0
    THROTTLE_PEDAL_DRIVER: float = 0.0
    BRAKE_PRESSED: int = 0
    DISENGAGE_BUTTON: int = 0
    TARGET_SPEED: float = 0.0  # m/s
    TARGET_ACCEL: float = 0.0
    STOP_DISTANCE: float = 655.35
    ENGAGE_REQUEST: int = 0
    TARGET_DIRECTION: int = 0


@dataclass
class Cycle:
    """One control cycle's result."""

    t: float
    frames: list[can.Message]
    state: int  # the bridge's state after the step (checked against DBW_STATUS when sent)
    command: object = None  # the bridge's PedalCommand of the cycle

    def by_name(self, name: str) -> can.Message | None:
        fid = DB.get_message_by_name(name).frame_id
        for f in self.frames:
            if f.arbitration_id == fid:
                return f
        return None

    def signals(self, name: str) -> dict | None:
        f = self.by_name(name)
        return decode(f) if f is not None else None


@dataclass
class Harness:
    """Drives ``bridge`` with the scripted car: inputs due at t, then ``step(t)``."""

    bridge: object
    inputs: CarInputs = field(default_factory=CarInputs)
    silenced: set[str] = field(default_factory=set)
    corrupt: set[str] = field(default_factory=set)  # messages sent with a bad CRC
    frozen: set[str] = field(default_factory=set)  # messages whose counter stops
    t: float = 0.0
    cycles: list[Cycle] = field(default_factory=list)
    counters: dict[str, int] = field(default_factory=dict)
    tick: int = 0
    last_sent: dict[str, float] = field(default_factory=dict)

    def frame(self, name: str) -> can.Message:
        message = DB.get_message_by_name(name)
        values = {s.name: getattr(self.inputs, s.name, 0) for s in message.signals}
        values["COUNTER"] = 0
        values["CHECKSUM"] = 0
        payload = bytearray(message.encode(values, strict=False))
        counter = self.counters.get(name, 0)
        data = protect(message.frame_id, payload, counter)
        if name not in self.frozen:
            self.counters[name] = (counter + 1) % 16
        if name in self.corrupt:
            data = data[:7] + bytes([data[7] ^ 0x5A])
        return can.Message(arbitration_id=message.frame_id, is_extended_id=False, data=data, timestamp=self.t)

    def run(self, seconds: float) -> list[Cycle]:
        """Advance ``seconds`` of simulated time in 10 ms cycles; return those cycles."""
        out = []
        for _ in range(round(seconds / CYCLE)):
            self.t = round(self.tick * CYCLE, 6)
            for name, period in PERIODIC.items():
                every = round(period / CYCLE)
                if self.tick % every == 0 and name not in self.silenced:
                    self.bridge.on_frame(self.frame(name), self.t)
                    self.last_sent[name] = self.t
            frames = self.bridge.step(self.t)
            status = next((f for f in frames if f.arbitration_id == 0x202), None)
            cycle = Cycle(self.t, frames, int(self.bridge.state), self.bridge.last_cycle.command)
            if status is not None:
                assert decode(status)["DBW_STATE"] == cycle.state, "DBW_STATUS disagrees with the bridge state"
            out.append(cycle)
            self.cycles.append(cycle)
            self.tick += 1
        return out


def engaged(bridge, kmh: float, pitch_deg: float = 0.0, reverse: bool = False, harness: type = Harness) -> Harness:
    """``bridge`` engaged by the scripted car at ``kmh`` (forwards, or in reverse), target the same speed,
    the nose ``pitch_deg`` up, steady (LONG_ACCEL the specific force of standing still on that pitch);
    ``harness``: the scripted car's class (a :class:`Harness`)."""
    import math

    h = harness(bridge)
    h.inputs.VEH_SPEED, h.inputs.TARGET_SPEED = kmh, kmh / 3.6
    h.inputs.DIRECTION, h.inputs.GEAR_STATE, h.inputs.TARGET_DIRECTION = (2, 1, 1) if reverse else (1, 3, 0)
    h.inputs.PITCH_ANGLE = pitch_deg
    h.inputs.LONG_ACCEL = 9.80665 * math.sin(math.radians(pitch_deg))
    h.run(0.3)
    assert h.cycles[-1].state == 1, "not READY"
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.3)
    assert h.cycles[-1].state == 2, "not ENGAGED"
    return h


def load_reference_config():
    from dbw_bridge.config import load_config

    return load_config(REFERENCE_CONFIG)


def reference_document() -> dict:
    """configs/reference.yaml as a mapping, its paths made absolute (for variants of it)."""
    import yaml

    doc = yaml.safe_load(REFERENCE_CONFIG.read_text())
    doc["dbc"] = str((REFERENCE_CONFIG.parent / doc["dbc"]).resolve())
    doc["calibration"] = str((REFERENCE_CONFIG.parent / doc["calibration"]).resolve())
    return doc


def cruising(config) -> Harness:
    """A bridge on the scripted car: 36 km/h forwards, a 10 m/s target (nothing run yet)."""
    from dbw_bridge.bridge import Bridge

    h = Harness(Bridge(config))
    h.inputs.VEH_SPEED, h.inputs.DIRECTION, h.inputs.TARGET_SPEED = 36.0, 1, 10.0
    return h


def load_with_reduction_warnings(doc: dict, caplog, source: str = "x.yaml"):
    """``config_from_mapping(doc, source)`` and the safety-reduction warnings it logged."""
    import logging

    from dbw_bridge.config import config_from_mapping

    caplog.clear()
    with caplog.at_level(logging.WARNING):
        config = config_from_mapping(doc, source)
    return config, [r.getMessage() for r in caplog.records if "safety reduction" in r.getMessage()]
