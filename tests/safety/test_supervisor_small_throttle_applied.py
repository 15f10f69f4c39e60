"""The released-throttle check judges a car whose throttle *command is 0* (tracking.py): any throttle above
0 %, however small, is applied, and the supervisor hands the tracking monitor what it was asked for.

A car with a sensitive pedal map (1 % of throttle is 1 m/s^2, a light car or an aggressive table) holds its
speed up a 5 degree hill on about 0.95 % of throttle: the pedals produce g*sin(5 deg) = 0.85 m/s^2, more
than ``coast_margin`` above nothing, which is right for an applied throttle and would be a stuck throttle
for a released one. Kills `Supervisor.outputs` 28 (a throttle of at most 1 % taken as released).
Driven with the scripted reference car (cantools, bitwise CRC); the car follows the bridge's command.
"""

from __future__ import annotations

import math

from reference_car import CYCLE, engaged, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.physics import GRAVITY
from dbw_bridge.safety import DbwState, Fault

KMH = 3.6
PITCH = 5.0
#: (command %, acceleration m/s^2 on a flat road) at every speed: drag 0.1 m/s^2, 1 m/s^2 per % at first
PEDAL_MAP = [(-100, -6.0), (-50, -3.0), (-20, -1.3), (0, -0.1), (1, 0.9), (2, 1.9), (5, 3.0), (100, 4.0)]


def sensitive_pedal_config(tmp_path):
    table = tmp_path / "sensitive.csv"
    rows = [f"{speed},{accel},{command}" for speed in (0, 10, 20, 30, 40, 50) for command, accel in PEDAL_MAP]
    table.write_text("speed_mps,accel_mps2,command_pct\n" + "\n".join(rows) + "\n")
    doc = reference_document()
    doc["calibration"] = str(table)
    doc.setdefault("control", {})["enable_slope_offset"] = True
    return config_from_mapping(doc, "sensitive.yaml")


def test_a_throttle_below_one_percent_is_applied_not_released(tmp_path):
    config = sensitive_pedal_config(tmp_path)
    assert config.safety.coast_margin < GRAVITY * math.sin(math.radians(PITCH))
    h = engaged(Bridge(config), 36.0, pitch_deg=PITCH)
    g_sin = GRAVITY * math.sin(math.radians(PITCH))
    throttles = []
    for _ in range(round(4.0 / CYCLE)):
        command = h.cycles[-1].command
        accel = command.accel_cmd - h.bridge.last_cycle.debug.slope_offset_compensation  # along the road
        h.inputs.LONG_ACCEL = accel + g_sin
        h.inputs.VEH_SPEED = max(0.0, h.inputs.VEH_SPEED + accel * CYCLE * KMH)
        h.run(CYCLE)
        assert h.bridge.state == DbwState.ENGAGED, h.bridge.last_cycle.faults
        assert not h.bridge.last_cycle.faults & Fault.TRACKING
        throttles.append(h.cycles[-1].command.throttle_pct)
    assert all(0.0 < t <= 1.0 for t in throttles[100:])  # the last 3 s: applied, and below 1 %
    assert abs(h.inputs.VEH_SPEED - 36.0) < 1.0  # it held its speed on that throttle
