"""The premises of `samples.make_judge` 6's verdict "equivalent" (docs/safety.md, Mutation testing): a role
without an SI unit is a flag or an enum (every numeric quantity has a unit), an enum is judged as an enum
before the unit is looked at, and a flag role has no DBC range and reads as a bool (the config refuses an
IEEE float signal for a flag, so no NaN), so a range check of it (the mutant's) passes every reading, as no
check does. Should one of these change, the verdict must be looked at again.
"""

from __future__ import annotations

from reference_car import reference_document

from dbw_bridge.config import INPUT_ROLES, QUANTITIES, config_from_mapping
from dbw_bridge.inputs import role_reading
from dbw_bridge.safety.samples import ENUM, _range_of, make_judge


def test_only_flags_and_enums_have_no_si_unit():
    assert {q for q, (unit, _known) in QUANTITIES.items() if unit == ""} == {"flag", "enum"}


def test_a_flag_role_has_no_range_and_reads_as_a_bool_even_on_a_signal_with_a_dbc_range():
    # the reference DBC gives BRAKE_PRESSED, DISENGAGE_BUTTON and ENGAGE_REQUEST a range of [0|1]
    config = config_from_mapping(reference_document(), "reference.yaml")
    roles = [role for role, cfg in config.inputs.items() if cfg.si_unit == ""]
    assert {INPUT_ROLES[r] for r in roles} == {"flag", "enum"}
    for role in roles:
        cfg = config.inputs[role]
        if INPUT_ROLES[role] == "enum":
            assert cfg.values is not None and make_judge(config, role) == (ENUM, None)
            continue
        assert cfg.minimum is None and cfg.maximum is None  # no DBC range is kept for a flag
        low, high = _range_of(config, role)
        reading = role_reading(cfg)
        for raw in (0, 1, 5, -3):
            value = reading.convert({name: raw for name in cfg.signals})
            assert value is (raw != 0)
            assert low <= value <= high  # a range check would pass every reading

