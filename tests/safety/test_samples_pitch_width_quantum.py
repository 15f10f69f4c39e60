"""The pitch's rate check to one quantum, as the speed's (test_samples_rate_width_quantum.py): two pitch
reports received at once may differ by ``2 * width`` (one report period at ``max_pitch_rate`` plus 1.5
times the 0.01 deg resolution) and not by one resolution step more. The neighbouring pitch test's
margin is five quanta; this one is one quantum either side of the bound."""

from __future__ import annotations

import math

import pytest
from reference_car import DB, Harness, load_reference_config
from test_samples_rate_width import width

from dbw_bridge.bridge import Bridge


def second_pitch_ok(config, first_deg: float, second_deg: float) -> bool:
    bridge = Bridge(config)
    h = Harness(bridge)
    h.inputs.IMU_VALID = 1
    for deg in (first_deg, second_deg):
        h.inputs.PITCH_ANGLE = deg
        bridge.on_frame(h.frame("IMU_RPT"), 1.0)
    assert bridge.last_values["pitch"] == pytest.approx(math.radians(second_deg))
    return bridge.supervisor.samples.ok["pitch"]


def test_one_pitch_quantum_beyond_twice_the_width_is_implausible() -> None:
    config = load_reference_config()
    quantum = DB.get_message_by_name("IMU_RPT").get_signal_by_name("PITCH_ANGLE").scale  # 0.01 deg
    w = width(config.safety.max_pitch_rate, config.messages["IMU_RPT"].period, quantum)  # [deg]
    first = 2.0
    beyond = round(first + 2 * w + quantum, 2)  # 2 * width + 0.5..1.5 quanta
    inside = round(first + 2 * w - quantum, 2)
    assert 2 * w + 0.4 * quantum < beyond - first < 2 * w + 1.6 * quantum
    assert second_pitch_ok(config, first, inside)
    assert not second_pitch_ok(config, first, beyond)
    assert not second_pitch_ok(config, first, round(first - 2 * w - quantum, 2))
