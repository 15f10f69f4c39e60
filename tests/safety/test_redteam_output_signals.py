"""Red team: a DBC whose command signals do not carry what the bridge sends (units, ranges).

The bridge sends pedal commands in percent and accelerations in m/s^2, clamped into the DBC signal's
range, without converting units (``bridge._Tx``). A DBC is one file away from the config, so a DBC
that disagrees must be refused at load time, naming the key, before any frame goes out:

- a throttle command given as a fraction (``[0|1] ""``): every command above 1 % is clamped to 1.0,
  full throttle on the wire for a 2 % request;
- a throttle command whose range does not hold 0 (an offset of 5 %): the clamp turns "no throttle"
  into 5 %, sent with ENABLE = 1 while the bridge brakes (throttle and brake together); or whose
  raw range cannot carry 0 (the frame could not be encoded: none sent);
- a brake command whose range ends below ``max_brake_pct``: SAFE_STOP and the stop escalation are
  clamped to the DBC's top (here 10 %: the car coasts);
- an acceleration command in g: every value sent 9.8 times too large;
- an ENABLE signal that cannot carry 0 (an offset of 0.5: ENABLE = 0 clamped to 0.5, not 0) or 1.

Each case was accepted (and, for the first two, engaged and sent) before the check in
``config._load_outputs``.
"""

from __future__ import annotations

import re

import pytest
from dbc_variant import variant_document
from reference_car import DB, engaged, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import ConfigError, config_from_mapping

THROTTLE = ' SG_ THROTTLE_PEDAL_CMD : 0|16@1+ (0.01,0) [0|100] "%" VEHICLE'
BRAKE = ' SG_ BRAKE_PEDAL_CMD : 0|16@1+ (0.01,0) [0|100] "%" VEHICLE'
ACCEL = ' SG_ ACCEL_CMD : 24|16@1- (0.001,0) [-32.768|32.767] "m/s^2" VEHICLE'


def _config(tmp_path, old: str, new: str, **safety: float):
    doc = variant_document(tmp_path, old, new)
    doc["safety"] = dict(safety)
    return config_from_mapping(doc, "variant.yaml")


@pytest.mark.parametrize(
    ("old", "new", "where", "what"),
    [
        (THROTTLE, ' SG_ THROTTLE_PEDAL_CMD : 0|16@1+ (0.0001,0) [0|1] "" VEHICLE',
         "outputs.throttle.command", "unit ''"),
        (THROTTLE, ' SG_ THROTTLE_PEDAL_CMD : 0|16@1+ (0.01,5) [5|100] "%" VEHICLE',
         "outputs.throttle.command", "0"),
        (THROTTLE, ' SG_ THROTTLE_PEDAL_CMD : 0|16@1+ (0.01,5) [0|100] "%" VEHICLE',
         "outputs.throttle.command", "of 0"),
        (BRAKE, ' SG_ BRAKE_PEDAL_CMD : 0|16@1+ (0.01,0) [0|10] "%" VEHICLE',
         "outputs.brake.command", "max_brake_pct"),
        (BRAKE, ' SG_ BRAKE_PEDAL_CMD : 0|16@1+ (0.01,0) [0|100] "bar" VEHICLE',
         "outputs.brake.command", "unit 'bar'"),
        (ACCEL, ' SG_ ACCEL_CMD : 24|16@1- (0.001,0) [-3|3] "g" VEHICLE',
         "outputs.status.accel_cmd", "unit 'g'"),
        (ACCEL, ' SG_ ACCEL_CMD : 24|16@1- (0.001,1) [0.5|3] "m/s^2" VEHICLE',
         "outputs.status.accel_cmd", "0"),
        (' SG_ THROTTLE_ENABLE : 16|1@1+ (1,0) [0|1] "" VEHICLE',
         ' SG_ THROTTLE_ENABLE : 16|1@1+ (1,0.5) [0.5|1.5] "" VEHICLE', "outputs.throttle.enable", "ENABLE is 0 or 1"),
        (' SG_ BRAKE_ENABLE : 16|1@1+ (1,0) [0|1] "" VEHICLE', ' SG_ BRAKE_ENABLE : 16|2@1+ (2,0) [0|6] "" VEHICLE',
         "outputs.brake.enable", "ENABLE is 0 or 1"),
    ],
    ids=["throttle-fraction", "throttle-offset", "throttle-raw-zero", "brake-short", "brake-bar", "accel-g",
         "accel-offset", "enable-offset", "enable-scale"],
)
def test_a_command_signal_that_cannot_carry_what_the_bridge_sends_is_refused(tmp_path, old, new, where, what):
    with pytest.raises(ConfigError, match=re.escape(f"variant.yaml: {where}: ")) as error:
        _config(tmp_path, old, new)
    assert what in str(error.value)


def test_a_brake_signal_reaching_max_brake_pct_loads(tmp_path):
    # the bound is the config's own max_brake_pct: a DBC brake topping out at 80 % loads with 80 %
    new = ' SG_ BRAKE_PEDAL_CMD : 0|16@1+ (0.01,0) [0|80] "%" VEHICLE'
    config = _config(tmp_path, BRAKE, new, max_brake_pct=80.0)
    assert config.safety.max_brake_pct == 80.0
    with pytest.raises(ConfigError, match="outputs.brake.command"):
        _config(tmp_path, BRAKE, new, max_brake_pct=81.0)


def test_a_pct_throttle_with_a_wider_range_still_has_the_envelope_ceiling(tmp_path):
    # a wider DBC range is no reason to refuse: the envelope's max_throttle_pct holds on the wire
    config = _config(tmp_path, THROTTLE, ' SG_ THROTTLE_PEDAL_CMD : 0|16@1+ (0.01,0) [0|200] "pct" VEHICLE',
                     max_throttle_pct=30.0)
    h = engaged(Bridge(config), 36.0)
    h.inputs.TARGET_SPEED = 30.0
    sent = []
    for cycle in h.run(3.0):
        for frame in cycle.frames:
            if frame.arbitration_id == DB.get_message_by_name("THROTTLE_CMD").frame_id:
                sent.append(int.from_bytes(frame.data[0:2], "little") * 0.01)
    assert max(sent) == pytest.approx(config.safety.max_throttle_pct)


def test_a_throttle_output_without_a_brake_output_is_refused():
    # SAFE_STOP's brake (at least 20 %: "0 cannot make SAFE_STOP coast") needs a brake output to go
    # out on; without one, a config with a throttle output loaded, drove, and every stop coasted
    doc = reference_document()
    del doc["outputs"]["brake"]
    with pytest.raises(ConfigError, match=re.escape("no_brake.yaml: outputs.brake: missing")):
        config_from_mapping(doc, "no_brake.yaml")
    del doc["outputs"]["throttle"]  # no pedal outputs at all (a monitoring config): fine
    assert "brake" not in config_from_mapping(doc, "monitor.yaml").outputs
