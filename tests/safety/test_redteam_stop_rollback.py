"""Red team: a stopping car that rolls back against its gear gets the full brake.

SAFE_STOP goes on to ``max_brake_pct`` when the stopping car gains more than ``REGAIN`` above the
lowest speed of its stop (a throttle stuck harder than the brake holds, a steep hill). A car in DRIVE
rolling backwards is such a car, but the direction check (DIRECTION = reverse in DRIVE while moving)
and the speed cross-check void its speed for control, and the ramp saw no usable speed: on the
reference car the brake stayed at ``safe_stop_brake_pct`` (40 %) while the car rolled back to 25 km/h.
For a DBC whose speed is signed (negative rolling against the gear, docs/control.md) the lowest speed
kept falling and the stop never counted as regained.

The stop now judges the regain on the speed sample itself (fresh, plausible on arrival; the latch of
the checks that void it for control does not hide it) and on its magnitude.
"""

from __future__ import annotations

import can
import pytest
from dbc_variant import variant_document
from reference_car import DB, Harness, load_reference_config, protect

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState
from dbw_bridge.safety.safe_stop import REGAIN

SPEED_ID = DB.get_message_by_name("VEHICLE_SPEED_RPT").frame_id
UNSIGNED = ' SG_ VEH_SPEED : 0|16@1+ (0.01,0) [0|655.35] "km/h" DBW_BRIDGE'
SIGNED = ' SG_ VEH_SPEED : 0|16@1- (0.01,0) [-327.68|327.67] "km/h" DBW_BRIDGE'


class SignedSpeedHarness(Harness):
    """The scripted car with a signed VEH_SPEED (the reference DBC's encoder cannot write a negative one)."""

    def frame(self, name: str) -> can.Message:
        kmh = self.inputs.VEH_SPEED
        self.inputs.VEH_SPEED = abs(kmh)
        try:
            msg = super().frame(name)
        finally:
            self.inputs.VEH_SPEED = kmh
        if name != "VEHICLE_SPEED_RPT":
            return msg
        payload = bytearray(msg.data)
        payload[0:2] = round(kmh * 100).to_bytes(2, "little", signed=True)
        return can.Message(arbitration_id=SPEED_ID, is_extended_id=False, timestamp=self.t,
                           data=protect(SPEED_ID, payload, payload[6] & 0x0F))


def _signed_config(tmp_path):
    return config_from_mapping(variant_document(tmp_path, UNSIGNED, SIGNED, "signed_speed.dbc"), "signed.yaml")


def _roll_back(h: Harness, signed: bool) -> list[tuple[float, float]]:
    """Engaged at 5 km/h, an IMU glitch (SAFE_STOP), then the car slows at 1.5 m/s^2 and keeps going
    backwards at that rate in DRIVE (consistent LONG_ACCEL and DIRECTION): (velocity, brake) per cycle."""
    h.inputs.VEH_SPEED, h.inputs.TARGET_SPEED = 5.0, 5.0 / 3.6
    h.inputs.DIRECTION, h.inputs.GEAR_STATE, h.inputs.TARGET_DIRECTION = 1, 3, 0
    h.run(0.3)
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.3)
    assert h.bridge.state == DbwState.ENGAGED
    h.inputs.IMU_VALID = 0
    h.run(0.02)
    h.inputs.IMU_VALID = 1
    assert h.bridge.state == DbwState.SAFE_STOP
    v = 5.0 / 3.6
    out = []
    for _ in range(400):
        v -= 0.015
        h.inputs.VEH_SPEED = (v if signed else abs(v)) * 3.6
        h.inputs.DIRECTION = 1 if v > 0.05 else (2 if v < -0.05 else 0)
        h.inputs.LONG_ACCEL = -1.5
        cycle = h.run(0.01)[-1]
        assert cycle.state == DbwState.SAFE_STOP
        out.append((v, cycle.command.brake_pct))
    return out


@pytest.mark.parametrize("signed", [False, True], ids=["unsigned-speed", "signed-speed"])
def test_a_stopping_car_rolling_back_in_drive_gets_the_full_brake(tmp_path, signed):
    config = _signed_config(tmp_path) if signed else load_reference_config()
    h = (SignedSpeedHarness if signed else Harness)(Bridge(config))
    trace = _roll_back(h, signed)
    full = config.safety.max_brake_pct
    assert full > config.safety.safe_stop_brake_pct
    # the lowest speed of the stop is about 0; once it rolls back faster than REGAIN (plus the ramp's
    # time from 40 % to 100 % at safe_stop_brake_rate and a report period), the brake is full
    ramp = (full - config.safety.safe_stop_brake_pct) / config.safety.safe_stop_brake_rate
    late = [brake for v, brake in trace if v < -(REGAIN + 1.5 * (ramp + 0.05))]
    assert late, "the trace never rolled back that far"
    assert min(late) == full
