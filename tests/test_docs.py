"""The docs tell the truth: generated tables match their dataclasses, the README's state table matches the code."""

from __future__ import annotations

import re

import pytest

from paths import REPO

from dbw_bridge.docgen import BLOCKS, current_block
from dbw_bridge.safety import Conditions, DbwState, Fault, next_state

README = (REPO / "README.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("where", list(BLOCKS), ids=lambda w: f"{w[0]}:{w[1]}")
def test_generated_blocks_are_current(where):
    relative, name = where
    text = (REPO / relative).read_text(encoding="utf-8")
    assert current_block(text, name) == BLOCKS[where](), f"run tools/update-docs ({relative}: {name})"


def test_readme_starts_with_the_two_quick_start_commands():
    quick = README.split("## Quick start", 1)[1].split("##", 1)[0]
    commands = re.findall(r"^(tools/\S+)", quick, re.M)
    assert commands == ["tools/demo", "tools/test"]


QUIET = dict(
    faults=Fault(0), bus_failed=False, driver_braking=False, driver_override=False,
    engage_request=False, engage_edge=False, internal_error=False,
)

#: The README's condition column -> the Conditions that express it (and one that must not trigger it).
CONDITIONS = {
    "ready": dict(engage_request=False),
    "ready lost": dict(faults=Fault.SPEED_TIMEOUT),
    "rising edge": dict(engage_request=True, engage_edge=True),
    "driver override": dict(driver_override=True, driver_braking=True, faults=Fault.DRIVER_OVERRIDE, engage_request=True),
    "planner drops": dict(engage_request=False),
    "required input timeout": dict(faults=Fault.SPEED_TIMEOUT, engage_request=True),
    "internal error": dict(internal_error=True, engage_request=True),
}


def readme_rows():
    table = README.split("| from | condition | to |", 1)[1].split("\n\n", 1)[0]
    for line in table.strip().splitlines()[1:]:
        cells = [c.strip() for c in line.strip("|").split("|")]
        yield cells[0], cells[1], cells[2]


@pytest.mark.parametrize("row", list(readme_rows()), ids=lambda r: f"{r[0]}->{r[2]}")
def test_readme_state_table_matches_next_state(row):
    start, condition, end = row
    key = next(k for k in sorted(CONDITIONS, key=len, reverse=True) if condition.startswith(k))
    conditions = Conditions(**{**QUIET, **CONDITIONS[key]})
    assert next_state(DbwState[start], conditions) == DbwState[end]


def test_every_fault_that_readme_lists_for_safe_stop_stops():
    for fault in (Fault.SPEED_TIMEOUT, Fault.GEAR_TIMEOUT, Fault.IMU_TIMEOUT, Fault.DRIVER_TIMEOUT,
                  Fault.TARGET_TIMEOUT, Fault.E2E, Fault.GEAR_MISMATCH, Fault.IMPLAUSIBLE):
        c = Conditions(**{**QUIET, "faults": fault, "engage_request": True})
        assert next_state(DbwState.ENGAGED, c) == DbwState.SAFE_STOP, fault
    c = Conditions(**{**QUIET, "bus_failed": True, "engage_request": True})
    assert next_state(DbwState.ENGAGED, c) == DbwState.SAFE_STOP
