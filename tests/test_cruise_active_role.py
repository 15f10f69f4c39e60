"""The ``cruise_active`` input role in the bridge: optional, so a config mapping it goes READY and engages
without ever hearing of it, with the commands of the same config without it.

Calibration leaves out what the car's own cruise control drove (tests/calibrate/test_cruise_control.py); the
bridge hands the car back when it takes over (tests/safety/test_cruise_control_override.py).
"""

from __future__ import annotations

from cruise_drive import cruise_dbc, cruise_document
from reference_car import engaged

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping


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
