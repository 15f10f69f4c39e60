"""Red team: a role's signal on the bytes the E2E scheme writes.

A message's E2E scheme writes its counter and checksum where ``messages.<name>.options`` say (for
crc8_j1850 by default the last two bytes), whatever the DBC's own COUNTER and CHECKSUM signals say.
A DBC that puts THROTTLE_PEDAL_CMD on bytes 6-7 (and its COUNTER and CHECKSUM in bytes 0-1) loaded with
the default options: the bridge encoded 0 %, the scheme overwrote the signal with counter and checksum,
and a vehicle decoding the frame with the DBC read 133 to 494 % of throttle. On an input the bridge
would decode the checksum as the value. The loader now refuses a mapped signal that overlaps the
bits the scheme writes, naming the key.
"""

from __future__ import annotations

import re

import cantools
import pytest
from dbc_variant import variant_document
from reference_car import engaged

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import ConfigError, config_from_mapping

THROTTLE = ''' SG_ THROTTLE_PEDAL_CMD : 0|16@1+ (0.01,0) [0|100] "%" VEHICLE
 SG_ THROTTLE_ENABLE : 16|1@1+ (1,0) [0|1] "" VEHICLE
 SG_ COUNTER : 48|4@1+ (1,0) [0|15] "" VEHICLE
 SG_ CHECKSUM : 56|8@1+ (1,0) [0|255] "" VEHICLE'''
MOVED = ''' SG_ THROTTLE_PEDAL_CMD : 48|16@1+ (0.01,0) [0|100] "%" VEHICLE
 SG_ THROTTLE_ENABLE : 16|1@1+ (1,0) [0|1] "" VEHICLE
 SG_ COUNTER : 0|4@1+ (1,0) [0|15] "" VEHICLE
 SG_ CHECKSUM : 8|8@1+ (1,0) [0|255] "" VEHICLE'''
SPEED = ' SG_ VEH_SPEED : 0|16@1+ (0.01,0) [0|655.35] "km/h" DBW_BRIDGE'


def _doc(tmp_path, old: str, new: str) -> dict:
    return variant_document(tmp_path, old, new, "moved.dbc")


def test_a_command_signal_on_the_e2e_bytes_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=re.escape("moved.yaml: outputs.throttle.command: ")) as error:
        config_from_mapping(_doc(tmp_path, THROTTLE, MOVED), "moved.yaml")
    assert "THROTTLE_CMD" in str(error.value) and "crc8_j1850" in str(error.value)


def test_an_input_signal_on_the_e2e_bytes_is_refused(tmp_path):
    # VEH_SPEED on bytes 6-7, the DBC's COUNTER and CHECKSUM on bytes 3-4: the scheme's default bytes
    old = SPEED + """
 SG_ DIRECTION : 16|2@1+ (1,0) [0|3] "" DBW_BRIDGE
 SG_ SPEED_VALID : 18|1@1+ (1,0) [0|1] "" DBW_BRIDGE
 SG_ COUNTER : 48|4@1+ (1,0) [0|15] "" DBW_BRIDGE
 SG_ CHECKSUM : 56|8@1+ (1,0) [0|255] "" DBW_BRIDGE"""
    new = old.replace("VEH_SPEED : 0|16", "VEH_SPEED : 48|16").replace("COUNTER : 48|4", "COUNTER : 24|4") \
        .replace("CHECKSUM : 56|8", "CHECKSUM : 32|8")
    with pytest.raises(ConfigError, match=re.escape("moved.yaml: inputs.speed.signal: ")):
        config_from_mapping(_doc(tmp_path, old, new), "moved.yaml")


def test_the_scheme_moved_to_where_the_dbc_puts_counter_and_checksum_loads_and_sends_what_it_commands(tmp_path):
    doc = _doc(tmp_path, THROTTLE, MOVED)
    doc["messages"]["THROTTLE_CMD"] = {"e2e": "crc8_j1850", "options": {"counter_byte": 0, "checksum_byte": 1}}
    config = config_from_mapping(doc, "moved.yaml")
    db = cantools.database.load_file(doc["dbc"])
    h = engaged(Bridge(config), 36.0)
    h.inputs.TARGET_SPEED = 15.0
    for cycle in h.run(0.5):
        frame = next(f for f in cycle.frames if f.arbitration_id == 0x200)
        assert db.decode_message(0x200, frame.data)["THROTTLE_PEDAL_CMD"] == pytest.approx(
            cycle.command.throttle_pct, abs=0.006)
