"""The ``cruise_active`` input role in the bridge: optional, decoded, acted on by nothing (yet).

Calibration leaves out what the car's own cruise control drove (tests/calibrate/test_cruise_control.py).
The bridge only receives the role: a config mapping it goes READY and engages without ever hearing of it,
and the flag set changes no command. That last part is a Limit (docs/safety.md, "Limits": noted, not
built); a supervisor that acts on it must change this test and that note together.
"""

from __future__ import annotations

import can
from cruise_drive import CRUISE_ID, cruise_dbc, cruise_document
from reference_car import engaged

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.sim._frames import TxMessage, load_codec


def _commands(harness) -> list[tuple[float, float, bool]]:
    return [(c.command.throttle_pct, c.command.brake_pct, c.command.enable) for c in harness.cycles]


def test_a_mapped_role_never_received_keeps_nothing_from_ready_and_changes_no_command(tmp_path):
    dbc = cruise_dbc(tmp_path)
    config = config_from_mapping(cruise_document(dbc), "cruise.yaml")
    assert not config.inputs["cruise_active"].required
    plain = engaged(Bridge(config_from_mapping(cruise_document(dbc, mapped=False), "plain.yaml")), 36.0)
    mapped = engaged(Bridge(config), 36.0)  # asserts READY, then ENGAGED
    for harness in (plain, mapped):
        harness.inputs.TARGET_SPEED = 12.0
        harness.run(1.0)
    assert _commands(mapped) == _commands(plain)
    assert mapped.bridge.last_cycle.faults == plain.bridge.last_cycle.faults == 0


def test_the_flag_set_is_received_and_changes_no_command(tmp_path):
    dbc = cruise_dbc(tmp_path)
    codec = load_codec(dbc)
    harnesses = {}
    for flag in (0, 1):
        harness = engaged(Bridge(config_from_mapping(cruise_document(dbc), "cruise.yaml")), 36.0)
        cruise = TxMessage(codec, "CRUISE_RPT")
        cruise.values["CRUISE_ACTIVE"] = flag
        for _ in range(100):
            frame = cruise.frame(harness.t)
            harness.bridge.on_frame(can.Message(arbitration_id=CRUISE_ID, data=frame.data, is_extended_id=False,
                                                timestamp=harness.t), harness.t)
            harness.run(0.02)
        assert harness.bridge.supervisor.samples.value["cruise_active"] is bool(flag)
        assert harness.cycles[-1].state == 2  # still ENGAGED
        harnesses[flag] = harness
    assert _commands(harnesses[1]) == _commands(harnesses[0])
