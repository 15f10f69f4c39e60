"""No usable engage request, no engagement: with ``engage_request`` optional (acknowledged) and carried by
another message than the target, losing that message never engages a READY bridge and disengages an
ENGAGED one (the planner no longer asks), while the target alone stays usable. Kills
`Supervisor.assess` 312 (the request assumed set), 314 (a rising edge assumed) and 315 (the request read
when only the target is usable). Driven with the scripted reference car (cantools, bitwise CRC): the
request is carried here by IMU_RPT.IMU_VALID, and the IMU report is silenced (pitch made optional).
"""

from __future__ import annotations

from reference_car import Harness, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState


def request_on_imu_config():
    doc = reference_document()
    doc["inputs"]["engage_request"] = {"message": "IMU_RPT", "signal": "IMU_VALID", "required": False}
    doc["inputs"].pop("imu_valid", None)
    doc["inputs"]["pitch"]["required"] = False  # the IMU may go silent without a fault of its own
    doc.setdefault("acknowledge", {}).setdefault("optional_inputs", []).append("engage_request")
    return config_from_mapping(doc, "request_on_imu.yaml")


def cruising(request: int) -> Harness:
    h = Harness(Bridge(request_on_imu_config()))
    h.inputs.VEH_SPEED, h.inputs.DIRECTION, h.inputs.TARGET_SPEED = 36.0, 1, 10.0
    h.inputs.IMU_VALID = request
    return h


def test_a_ready_bridge_without_a_usable_request_never_engages():
    h = cruising(0)
    h.run(0.3)
    assert h.bridge.state == DbwState.READY
    h.silenced.add("IMU_RPT")  # the request is no longer usable, the target still is
    for _ in range(50):
        h.run(0.01)
        assert h.bridge.state == DbwState.READY, h.bridge.last_cycle.faults


def test_an_engaged_bridge_whose_request_is_no_longer_usable_disengages():
    h = cruising(0)
    h.run(0.3)
    h.inputs.IMU_VALID = 1  # the rising edge
    h.run(0.3)
    assert h.bridge.state == DbwState.ENGAGED
    h.silenced.add("IMU_RPT")
    h.run(0.5)
    assert h.bridge.state == DbwState.OFF or h.bridge.state == DbwState.READY
    assert h.bridge.last_cycle.command.throttle_pct == 0.0
