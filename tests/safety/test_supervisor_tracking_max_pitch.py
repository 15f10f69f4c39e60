"""The released-throttle check without a usable pitch assumes the configured steepest downhill
(``safety.max_pitch``), not a built-in one: a config that bounds the grade tighter gets the quicker check.

A car gaining 1.2 m/s^2 with the throttle released and no pitch report (the IMU is optional here): on a
road no steeper than 2 deg gravity gives at most g*sin(2 deg) = 0.34 m/s^2, so something else pushes the
car (a stuck throttle) and the released-throttle check trips within about half a second; on a road of
up to 15 deg (2.5 m/s^2) the hill could explain it, and only the command check (measured against
commanded acceleration, ``tracking_margin``) trips, later. Simulated time, deterministic.
"""

from __future__ import annotations

from reference_car import CYCLE, engaged, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState, Fault

KMH = 3.6


def tracking_trip_after(max_pitch_deg: float) -> float:
    """Seconds from the start of the run-away to SAFE_STOP with TRACKING."""
    doc = reference_document()
    doc.setdefault("safety", {})["max_pitch"] = max_pitch_deg
    for role in ("pitch", "imu_valid"):  # not safety inputs: their loss is no fault when not required
        doc["inputs"][role]["required"] = False
    h = engaged(Bridge(config_from_mapping(doc, "pitch.yaml")), 50.0)
    h.silenced.add("IMU_RPT")
    start = h.t
    for _ in range(round(3.0 / CYCLE)):
        h.inputs.VEH_SPEED += 1.2 * CYCLE * KMH  # the car gains speed, whatever the bridge asks
        h.run(CYCLE)
        if h.bridge.state is not DbwState.ENGAGED:
            break
    assert h.bridge.state is DbwState.SAFE_STOP and h.bridge.last_cycle.faults & Fault.TRACKING
    assert h.cycles[-2].command.throttle_pct == 0.0  # the throttle was released when it tripped
    return h.t - start


def test_a_tight_configured_grade_lets_the_released_throttle_check_trip_first():
    assert tracking_trip_after(2.0) <= 0.6


def test_a_steep_configured_grade_leaves_it_to_the_later_command_check():
    assert 0.8 <= tracking_trip_after(15.0) <= 1.2
