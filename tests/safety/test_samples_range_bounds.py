"""The range check on arrival (safety/samples.py) is a closed range: a value on a bound is plausible.

Bounds a decoded value can sit on exactly: ``max_speed_jump_accel`` for TARGET_ACCEL (15 m/s^2, raw
15000 at 0.001) and, for an accelerometer configured as ``kinematic``, +/- ``max_speed_jump_accel`` for
LONG_ACCEL. Frames built with cantools and a bitwise CRC (reference_car); the verdict read from the
supervisor's samples and, engaged, from the fault flags.
"""

from __future__ import annotations

import pytest
from paths import REFERENCE_DBC
from reference_car import DB, Harness, engaged, load_reference_config, protect, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState, Fault

SPEED_ID = DB.get_message_by_name("VEHICLE_SPEED_RPT").frame_id


@pytest.fixture(scope="module")
def config():
    return load_reference_config()


def verdict(bridge: Bridge, message: str, role: str, **signals: float) -> bool:
    """The on-arrival verdict of ``role`` in one ``message`` frame carrying ``signals``."""
    h = Harness(bridge)
    for name, value in signals.items():
        setattr(h.inputs, name, value)
    bridge.on_frame(h.frame(message), 0.0)
    assert bridge.last_values[role] == pytest.approx(next(iter(signals.values())))
    return bridge.supervisor.samples.ok[role]


def test_a_target_accel_of_exactly_max_speed_jump_accel_is_followed(config):
    top = config.safety.max_speed_jump_accel
    assert top == 15.0
    assert verdict(Bridge(config), "LON_TARGET", "target_accel", TARGET_ACCEL=top)
    assert not verdict(Bridge(config), "LON_TARGET", "target_accel", TARGET_ACCEL=top + 0.001)
    h = engaged(Bridge(config), 36.0)
    h.inputs.TARGET_ACCEL = top
    h.run(0.05)
    assert h.bridge.state == DbwState.ENGAGED
    assert not h.bridge.last_cycle.faults & Fault.IMPLAUSIBLE


@pytest.mark.parametrize("sign", [1.0, -1.0])
def test_a_kinematic_long_accel_of_exactly_its_bound_is_plausible(sign):
    doc = reference_document()
    doc["inputs"]["long_accel"]["kind"] = "kinematic"  # the acceleration itself: bounded without g
    config = config_from_mapping(doc, "kinematic.yaml")
    bound = config.safety.max_speed_jump_accel
    assert verdict(Bridge(config), "IMU_RPT", "long_accel", LONG_ACCEL=sign * bound, IMU_VALID=1)
    assert not verdict(Bridge(config), "IMU_RPT", "long_accel", LONG_ACCEL=sign * (bound + 0.001), IMU_VALID=1)


def test_a_value_below_its_dbc_minimum_is_implausible(tmp_path):
    # a DBC that sends the speed as a signed signal but says it is never negative ([0|327.67]): a raw
    # value below 0 is outside the DBC range, implausible on arrival (not a speed the car may go at)
    text = REFERENCE_DBC.read_text(encoding="ascii")
    unsigned = ' SG_ VEH_SPEED : 0|16@1+ (0.01,0) [0|655.35] "km/h" DBW_BRIDGE'
    assert unsigned in text
    dbc = tmp_path / "signed_speed.dbc"
    dbc.write_text(text.replace(unsigned, ' SG_ VEH_SPEED : 0|16@1- (0.01,0) [0|327.67] "km/h" DBW_BRIDGE'),
                   encoding="ascii")
    doc = reference_document()
    doc["dbc"] = str(dbc)
    config = config_from_mapping(doc, "signed.yaml")
    assert config.inputs["speed"].minimum == 0.0

    def speed_ok(kmh: float) -> bool:
        bridge = Bridge(config)
        h = Harness(bridge)
        h.inputs.SPEED_VALID = 1
        h.inputs.DIRECTION = 1
        frame = h.frame("VEHICLE_SPEED_RPT")
        payload = bytearray(frame.data)
        payload[0:2] = round(kmh * 100).to_bytes(2, "little", signed=True)
        bridge.on_raw(SPEED_ID, protect(SPEED_ID, payload, payload[6] & 0x0F), 1.0)
        assert bridge.last_values["speed"] == pytest.approx(kmh / 3.6)
        return bridge.supervisor.samples.ok["speed"]

    assert speed_ok(0.0)
    assert speed_ok(36.0)
    assert not speed_ok(-5.0)
