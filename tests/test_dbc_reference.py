"""dbc/dbw_reference.dbc against the reference vehicle's CAN spec (markdown tables)."""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import cantools
import pytest

from tests.conftest import REFERENCE_DBC

#: Section heading of the spec -> (sender node, receiver node) in the DBC.
DIRECTIONS = {
    "Vehicle -> bridge": ("VEHICLE", "DBW_BRIDGE"),
    "Upstream planner -> bridge": ("PLANNER", "DBW_BRIDGE"),
    "Bridge -> vehicle": ("DBW_BRIDGE", "VEHICLE"),
}


@dataclass(frozen=True)
class SpecSignal:
    name: str
    start: int
    length: int
    signed: bool
    scale: float
    unit: str
    minimum: float | None
    maximum: float | None
    choices: dict[int, str] | None


@dataclass(frozen=True)
class SpecMessage:
    frame_id: int
    name: str
    period_ms: int
    sender: str
    receiver: str
    signals: list[SpecSignal]


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def _range(text: str) -> tuple[float | None, float | None, dict[int, str] | None]:
    """Minimum, maximum and value table from the spec's "Range / values" cell."""
    m = re.match(r"^(-?[\d.]+)\.\.(-?[\d.]+)", text)
    if m:
        return float(m.group(1)), float(m.group(2)), None
    pairs = re.findall(r"(\d+) ([A-Z_]+)(?:,|$)", text)
    if pairs and re.fullmatch(r"(\d+ [A-Z_]+)(, \d+ [A-Z_]+)*", text):
        choices = {int(v): n for v, n in pairs}
        return 0, max(choices), choices
    return None, None, None


def parse_spec(text: str) -> tuple[list[SpecMessage], dict[str, tuple[int, int]]]:
    """The message tables and the E2E signals (name -> (start, length)) of the spec."""
    e2e = {
        name: (int(start), int(length))
        for name, start, length in re.findall(r"`(\w+)`: start bit (\d+), (\d+) bits", text)
    }
    messages: list[SpecMessage] = []
    direction: tuple[str, str] | None = None
    current: dict | None = None
    for line in text.splitlines():
        if line.startswith("## "):
            heading = line[3:].split("(")[0].strip()
            direction = DIRECTIONS.get(heading)
            continue
        if not line.startswith("|") or direction is None:
            continue
        cells = _cells(line)
        if cells[0] == "ID" or set(cells[0]) <= {"-"} and cells[0]:
            continue
        frame_id, name, period, sig, start, length, signed, scale, unit, rng = cells
        if frame_id:
            current = {
                "frame_id": int(frame_id, 16),
                "name": name,
                "period_ms": int(period.split()[0]),
                "sender": direction[0],
                "receiver": direction[1],
                "signals": [],
            }
            messages.append(SpecMessage(**current))
        assert current is not None, line
        minimum, maximum, choices = _range(rng)
        messages[-1].signals.append(
            SpecSignal(sig, int(start), int(length), signed == "yes", float(scale), unit,
                       minimum, maximum, choices)
        )
    return messages, e2e


def _expected_range(s: SpecSignal) -> tuple[float, float]:
    """The spec's range if it gives one, 0..1 for flags, else the whole raw range."""
    if s.minimum is not None and s.maximum is not None:
        return s.minimum, s.maximum
    if s.length == 1:
        return 0, 1
    if s.signed:
        return -(1 << (s.length - 1)) * s.scale, ((1 << (s.length - 1)) - 1) * s.scale
    return 0, ((1 << s.length) - 1) * s.scale


@pytest.fixture(scope="module")
def db() -> cantools.database.can.Database:
    return cantools.database.load_file(str(REFERENCE_DBC), strict=True)


@pytest.fixture
def spec(spec_path: Path) -> tuple[list[SpecMessage], dict[str, tuple[int, int]]]:
    messages, e2e = parse_spec(spec_path.read_text(encoding="utf-8"))
    assert len(messages) == 8, "the spec parser lost a message table"
    assert e2e == {"COUNTER": (48, 4), "CHECKSUM": (56, 8)}
    return messages, e2e


def test_hard_facts_without_spec(db: cantools.database.can.Database) -> None:
    """A few facts of the contract, checked even without ../shared."""
    ids = {m.name: m.frame_id for m in db.messages}
    assert ids == {
        "VEHICLE_SPEED_RPT": 0x100, "GEAR_RPT": 0x101, "IMU_RPT": 0x102, "DRIVER_RPT": 0x103,
        "LON_TARGET": 0x300, "THROTTLE_CMD": 0x200, "BRAKE_CMD": 0x201, "DBW_STATUS": 0x202,
    }
    assert {n.name for n in db.nodes} == {"VEHICLE", "DBW_BRIDGE", "PLANNER"}
    for m in db.messages:
        assert m.length == 8 and not m.is_extended_frame and not m.is_fd, m.name
        assert all(s.byte_order == "little_endian" for s in m.signals), m.name
        counter, checksum = m.get_signal_by_name("COUNTER"), m.get_signal_by_name("CHECKSUM")
        assert (counter.start, counter.length, counter.is_signed) == (48, 4, False)
        assert (checksum.start, checksum.length, checksum.is_signed) == (56, 8, False)


@pytest.mark.shared
def test_every_spec_message_matches_the_dbc(db: cantools.database.can.Database, spec) -> None:
    messages, e2e = spec
    assert {m.name for m in messages} == {m.name for m in db.messages}
    for sm in messages:
        m = db.get_message_by_name(sm.name)
        assert m.frame_id == sm.frame_id, sm.name
        assert m.cycle_time == sm.period_ms, sm.name
        assert m.length == 8
        assert m.senders == [sm.sender], sm.name
        expected_names = [s.name for s in sm.signals] + list(e2e)
        assert sorted(s.name for s in m.signals) == sorted(expected_names), sm.name
        for s in m.signals:
            assert m.receivers == {sm.receiver} and s.receivers == [sm.receiver], (sm.name, s.name)
        for name, (start, length) in e2e.items():
            s = m.get_signal_by_name(name)
            assert (s.start, s.length, s.is_signed, s.scale, s.offset) == (start, length, False, 1, 0)
            assert (s.minimum, s.maximum) == (0, (1 << length) - 1)


@pytest.mark.shared
def test_every_spec_signal_matches_the_dbc(db: cantools.database.can.Database, spec) -> None:
    messages, _ = spec
    checked = 0
    for sm in messages:
        m = db.get_message_by_name(sm.name)
        for ss in sm.signals:
            s = m.get_signal_by_name(ss.name)
            where = f"{sm.name}.{ss.name}"
            assert s.byte_order == "little_endian", where
            assert (s.start, s.length, s.is_signed) == (ss.start, ss.length, ss.signed), where
            assert s.scale == ss.scale and s.offset == 0, where
            assert (s.unit or "") == ss.unit, where
            low, high = _expected_range(ss)
            assert s.minimum == pytest.approx(low) and s.maximum == pytest.approx(high), where
            assert (dict(s.choices) if s.choices else None) == ss.choices, where
            checked += 1
    assert checked == 23


@pytest.mark.shared
def test_spec_parser_reads_values_and_ranges(spec) -> None:
    """Guard the parser itself: a few cells read as the spec writes them."""
    messages, _ = spec
    by_name = {s.name: s for m in messages for s in m.signals}
    assert by_name["DIRECTION"].choices == {0: "STANDSTILL", 1: "FORWARD", 2: "REVERSE", 3: "INVALID"}
    assert (by_name["PITCH_ANGLE"].minimum, by_name["PITCH_ANGLE"].maximum) == (-90, 90)
    assert by_name["SPEED_VALID"].minimum is None and by_name["STOP_DISTANCE"].choices is None
    assert by_name["LONG_ACCEL"].unit == "m/s^2" and by_name["GEAR_STATE"].choices[7] == "INVALID"
