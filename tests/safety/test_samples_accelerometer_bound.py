"""LONG_ACCEL's plausible range (safety/samples.py): ``max_speed_jump_accel`` for the acceleration itself
(``kind: kinematic``), plus g for an accelerometer (``kind: specific_force``, the reference config), which
reads a + g*sin(pitch). Frames built with cantools and a bitwise CRC (reference_car).
"""

from __future__ import annotations

import pytest
from reference_car import Harness, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.physics import GRAVITY


def long_accel_ok(config, value: float) -> bool:
    bridge = Bridge(config)
    h = Harness(bridge)
    h.inputs.IMU_VALID = 1
    h.inputs.LONG_ACCEL = value
    bridge.on_frame(h.frame("IMU_RPT"), 1.0)
    assert bridge.last_values["long_accel"] == pytest.approx(value)
    return bridge.supervisor.samples.ok["long_accel"]


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_an_accelerometer_may_read_up_to_max_speed_jump_accel_plus_g(sign):
    config = load_reference_config()
    assert config.inputs["long_accel"].kind == "specific_force"
    bound = config.safety.max_speed_jump_accel + GRAVITY  # 24.80665 m/s^2; the signal's step is 0.001
    assert long_accel_ok(config, sign * 24.806)
    assert not long_accel_ok(config, sign * 24.807)
    assert 24.806 < bound < 24.807
