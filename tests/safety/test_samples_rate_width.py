"""The width of the rate check on arrival (safety/samples.py, docs/safety.md "Plausibility on arrival").

A sample's measurement interval is its value +/- ``width``, with ``width`` one report period of the role
at the rate limit plus 1.5 times the signal's resolution (the DBC scale in SI units). Two reports
received at the same time may therefore differ by up to ``2 * width`` and no more. The period is the
role's page's for a signal on a multiplexed page, else the message's (the DBC's or the config's
``messages.<name>.period``). Widths computed here from the DBC (cantools) and the documented formula.
"""

from __future__ import annotations

import math
import struct

import pytest
from reference_car import DB, Harness, load_reference_config, reference_document
from test_config_codec import _config, _page, _paged

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping, load_config

MARGIN = 0.03  # how far inside or outside 2 * width the second report lands [SI units]


def width(rate: float, period: float, scale_si: float) -> float:
    return rate * period + 1.5 * scale_si


def speed_scale_si() -> float:
    return DB.get_message_by_name("VEHICLE_SPEED_RPT").get_signal_by_name("VEH_SPEED").scale / 3.6


def two_speed_reports(config, first_ms: float, second_ms: float) -> bool:
    """The verdict of the second of two VEHICLE_SPEED_RPT frames received at the same time."""
    bridge = Bridge(config)
    h = Harness(bridge)
    for v in (first_ms, second_ms):
        h.inputs.VEH_SPEED = round(v * 3.6, 2)
        bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), 1.0)
    assert bridge.stats.accepted["VEHICLE_SPEED_RPT"] == 2
    return bridge.supervisor.samples.ok["speed"]


@pytest.mark.parametrize("period", [None, 0.02])
def test_two_speed_reports_at_once_may_differ_by_twice_the_width_of_their_period(period):
    doc = reference_document()
    if period is not None:
        doc["messages"]["VEHICLE_SPEED_RPT"]["period"] = period
    config = config_from_mapping(doc, "period.yaml")
    report = DB.get_message_by_name("VEHICLE_SPEED_RPT").cycle_time / 1000.0 if period is None else period
    assert report == config.messages["VEHICLE_SPEED_RPT"].period
    w = width(config.safety.max_speed_jump_accel, report, speed_scale_si())
    assert two_speed_reports(config, 10.0, 10.0 + 2 * w - MARGIN)
    assert two_speed_reports(config, 10.0, 10.0 - 2 * w + MARGIN)
    assert not two_speed_reports(config, 10.0, 10.0 + 2 * w + MARGIN)
    assert not two_speed_reports(config, 10.0, 10.0 - 2 * w - MARGIN)


def test_two_pitch_reports_at_once_may_differ_by_twice_the_width():
    config = load_reference_config()
    signal = DB.get_message_by_name("IMU_RPT").get_signal_by_name("PITCH_ANGLE")
    period = config.messages["IMU_RPT"].period
    w = width(config.safety.max_pitch_rate, period, signal.scale)  # [deg]

    def second_ok(second_deg: float) -> bool:
        bridge = Bridge(config)
        h = Harness(bridge)
        h.inputs.IMU_VALID = 1
        for deg in (2.0, second_deg):
            h.inputs.PITCH_ANGLE = round(deg, 2)
            bridge.on_frame(h.frame("IMU_RPT"), 1.0)
        assert bridge.last_values["pitch"] == pytest.approx(math.radians(round(second_deg, 2)))
        return bridge.supervisor.samples.ok["pitch"]

    assert second_ok(2.0 + 2 * w - 0.05)
    assert not second_ok(2.0 + 2 * w + 0.05)
    assert not second_ok(2.0 - 2 * w - 0.05)


def test_a_speed_on_a_multiplexed_page_gets_the_width_of_its_page_period(tmp_path):
    config = load_config(_config(tmp_path, _paged))
    page_period = config.inputs["speed"].period
    assert page_period == 0.04 and config.messages["SPEED_PAGES"].period != page_period
    w = width(config.safety.max_speed_jump_accel, page_period, 0.01 / 3.6)

    def second_ok(second_ms: float) -> bool:
        bridge = Bridge(config)
        for v in (10.0, second_ms):
            bridge.on_raw(0x500, _page(2, round(v * 360)), 1.0)
        return bridge.supervisor.samples.ok["speed"]

    assert second_ok(10.0 + 2 * w - MARGIN)
    assert not second_ok(10.0 + 2 * w + MARGIN)


def test_a_speed_from_a_message_without_a_period_gets_the_width_of_one_control_cycle(tmp_path):
    # SPEED_FLOAT has no GenMsgCycleTime and the config gives none: the control cycle stands in for it
    def edit(doc: dict) -> None:
        doc["inputs"]["speed"] = {"message": "SPEED_FLOAT", "signal": "FLOAT_SPEED", "timeout": 0.05}
        doc["acknowledge"] = {**(doc.get("acknowledge") or {}), "e2e_none": ["SPEED_FLOAT"]}

    config = load_config(_config(tmp_path, edit))
    assert config.messages["SPEED_FLOAT"].period is None
    w = width(config.safety.max_speed_jump_accel, config.cycle_time, 1.0 / 3.6)  # FLOAT_SPEED: scale 1 km/h

    def second_ok(second_ms: float) -> bool:
        bridge = Bridge(config)
        for v in (10.0, second_ms):
            bridge.on_raw(0x501, struct.pack("<f", v * 3.6) + bytes(4), 1.0)
        return bridge.supervisor.samples.ok["speed"]

    assert second_ok(10.0 + 2 * w - MARGIN)
    assert not second_ok(10.0 + 2 * w + MARGIN)
