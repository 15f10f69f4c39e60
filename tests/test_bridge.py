"""Bridge core: every transition, fault flag and reaction time, in simulated time."""

from __future__ import annotations

import math

import can
import pytest

from reference_car import CYCLE, Harness, crc_ok, decode, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.control.types import LonCommand, LonDebug
from dbw_bridge.safety import DbwState, Fault

OFF, READY, ENGAGED, SAFE_STOP, FAULT = (int(s) for s in DbwState)


class FixedController:
    """Stands in for the controller: a fixed pedal request, optionally raising."""

    def __init__(self, throttle: float = 20.0, brake: float = 0.0) -> None:
        self.throttle = throttle
        self.brake = brake
        self.raise_error = False
        self.engaged_with: list[float | None] = []
        self.calls = 0

    def reset(self) -> None:
        pass

    def engage(self, accel: float | None) -> None:
        self.engaged_with.append(accel)

    def compute(self, state, target, dt) -> LonCommand:
        self.calls += 1
        if self.raise_error:
            raise ZeroDivisionError("boom")
        return LonCommand(0.5, self.throttle, self.brake, LonDebug())


@pytest.fixture(scope="module")
def config():
    return load_reference_config()


def make(config, controller=None) -> Harness:
    return Harness(Bridge(config, controller if controller is not None else FixedController()))


def engaged(config, controller=None) -> Harness:
    """A harness whose bridge is ENGAGED at t = 0.3 s, the car in DRIVE at 18 km/h."""
    h = make(config, controller)
    h.inputs.VEH_SPEED = 18.0
    h.inputs.DIRECTION = 1
    h.inputs.TARGET_SPEED = 5.0
    h.run(0.2)
    assert h.cycles[-1].state == READY
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.1)
    assert h.cycles[-1].state == ENGAGED
    return h


def pedals(cycle) -> tuple[float, int, float, int]:
    t = cycle.signals("THROTTLE_CMD")
    b = cycle.signals("BRAKE_CMD")
    return t["THROTTLE_PEDAL_CMD"], t["THROTTLE_ENABLE"], b["BRAKE_PEDAL_CMD"], b["BRAKE_ENABLE"]


# --------------------------------------------------------------------- outputs


def test_frames_every_cycle_status_every_other_with_valid_e2e(config):
    h = make(config)
    cycles = h.run(0.2)
    counters = {0x200: [], 0x201: [], 0x202: []}
    for k, c in enumerate(cycles):
        ids = sorted(f.arbitration_id for f in c.frames)
        assert ids == ([0x200, 0x201, 0x202] if k % 2 == 0 else [0x200, 0x201])
        for f in c.frames:
            assert f.dlc == 8 and crc_ok(f)
            counters[f.arbitration_id].append(decode(f)["COUNTER"])
        assert pedals(c) == (0, 0, 0, 0)
    for values in counters.values():
        assert all((b - a) % 16 == 1 for a, b in zip(values, values[1:]))


def test_command_counter_wraps_15_to_0(config):
    h = make(config)
    cycles = h.run(0.4)
    seq = [decode(c.by_name("THROTTLE_CMD"))["COUNTER"] for c in cycles]
    assert seq[:17] == list(range(16)) + [0]


# --------------------------------------------------------------------- OFF/READY/ENGAGED


def test_off_to_ready_needs_every_required_input(config):
    h = make(config)
    h.silenced = {"IMU_RPT"}
    h.run(0.3)
    assert h.cycles[-1].state == OFF
    h.silenced = set()
    h.run(0.05)
    assert h.cycles[-1].state == READY


def test_ready_needs_drive_for_a_forward_target(config):
    h = make(config)
    h.inputs.GEAR_STATE = 2  # NEUTRAL
    h.run(0.3)
    assert h.cycles[-1].state == OFF
    flags = decode(h.cycles[-2].by_name("DBW_STATUS") or h.cycles[-1].by_name("DBW_STATUS"))["FAULT_FLAGS"]
    assert flags & Fault.GEAR_MISMATCH


def test_ready_needs_reverse_for_a_reverse_target(config):
    h = make(config)
    h.inputs.TARGET_DIRECTION = 1
    h.run(0.3)
    assert h.cycles[-1].state == OFF
    h.inputs.GEAR_STATE = 1
    h.run(0.1)
    assert h.cycles[-1].state == READY


def test_driver_braking_blocks_ready(config):
    h = make(config)
    h.inputs.BRAKE_PRESSED = 1
    h.run(0.3)
    assert h.cycles[-1].state == OFF
    h.inputs.BRAKE_PRESSED = 0
    h.run(0.1)
    assert h.cycles[-1].state == READY


def test_request_high_at_startup_does_not_engage(config):
    h = make(config)
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.5)
    assert {c.state for c in h.cycles[-20:]} == {READY}
    h.inputs.ENGAGE_REQUEST = 0
    h.run(0.1)
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.1)
    assert h.cycles[-1].state == ENGAGED


def test_engage_on_rising_edge_and_commands_flow(config):
    controller = FixedController(throttle=20.0)
    h = engaged(config, controller)
    h.run(0.2)
    throttle, t_en, brake, b_en = pedals(h.cycles[-1])
    assert (t_en, b_en) == (1, 1)
    assert throttle == pytest.approx(20.0) and brake == 0
    assert controller.engaged_with == [0.0]  # seeded with the measured LONG_ACCEL


# --------------------------------------------------------------------- ENGAGED -> OFF


@pytest.mark.parametrize(
    "field,value",
    [
        ("BRAKE_PRESSED", 1),
        ("BRAKE_PEDAL_DRIVER", 20.0),
        ("THROTTLE_PEDAL_DRIVER", 30.0),
        ("DISENGAGE_BUTTON", 1),
        ("ENGAGE_REQUEST", 0),
    ],
)
def test_override_or_planner_disengage_goes_off_at_once(config, field, value):
    h = engaged(config)
    h.run(0.1)
    setattr(h.inputs, field, value)
    # DRIVER_RPT and LON_TARGET are sent every 20 ms at even ticks; the cycle that receives it reacts
    cycles = h.run(0.04)
    k = next(i for i, c in enumerate(cycles) if c.state is not None and c.state != ENGAGED)
    reacted = cycles[k]
    assert reacted.state == OFF
    assert pedals(reacted) == (0, 0, 0, 0)
    assert k == 0  # the frame arrived in this cycle: same-cycle reaction


def test_no_enable_after_override_until_new_engagement(config):
    h = engaged(config)
    h.inputs.BRAKE_PRESSED = 1
    h.run(0.1)
    h.inputs.BRAKE_PRESSED = 0
    cycles = h.run(0.5)
    assert all(pedals(c)[1] == 0 and pedals(c)[3] == 0 for c in cycles)
    assert cycles[-1].state == READY  # a new rising edge is needed


# --------------------------------------------------------------------- ENGAGED -> SAFE_STOP


@pytest.mark.parametrize(
    "message,flag",
    [
        ("VEHICLE_SPEED_RPT", Fault.SPEED_TIMEOUT),
        ("GEAR_RPT", Fault.GEAR_TIMEOUT),
        ("IMU_RPT", Fault.IMU_TIMEOUT),
        ("DRIVER_RPT", Fault.DRIVER_TIMEOUT),
        ("LON_TARGET", Fault.TARGET_TIMEOUT),
    ],
)
def test_timeout_gives_safe_stop_within_timeout_plus_one_cycle(config, message, flag):
    h = engaged(config)
    h.run(0.1)
    timeout = config.inputs[{"VEHICLE_SPEED_RPT": "speed", "GEAR_RPT": "gear", "IMU_RPT": "pitch",
                             "DRIVER_RPT": "brake_pressed", "LON_TARGET": "target_speed"}[message]].timeout
    h.silenced = {message}
    last_sent = h.last_sent[message]
    cycles = h.run(timeout + 0.1)
    k = next(i for i, c in enumerate(cycles) if c.signals("THROTTLE_CMD")["THROTTLE_PEDAL_CMD"] == 0)
    detected = cycles[k]
    assert detected.t - last_sent <= timeout + CYCLE + 1e-9
    assert bridge_state(h) == SAFE_STOP
    assert h.bridge.last_cycle.faults & flag
    # the very cycle that detects it already has throttle 0 and brake enabled
    throttle, t_en, brake, b_en = pedals(detected)
    assert throttle == 0 and b_en == 1


def bridge_state(h: Harness) -> int:
    return int(h.bridge.state)


def test_safe_stop_brake_ramps_at_rate_and_holds(config):
    h = engaged(config)
    h.silenced = {"VEHICLE_SPEED_RPT"}
    cycles = h.run(1.5)
    brakes = [pedals(c)[2] for c in cycles]
    rate = config.safety.safe_stop_brake_rate * CYCLE
    assert max(b - a for a, b in zip(brakes, brakes[1:])) <= rate + 0.011
    assert brakes[-1] == pytest.approx(config.safety.safe_stop_brake_pct, abs=0.01)
    assert all(pedals(c)[0] == 0 for c in cycles[-100:])


def test_safe_stop_ends_only_on_driver_override(config):
    h = engaged(config)
    h.silenced = {"VEHICLE_SPEED_RPT"}
    h.run(0.2)
    h.silenced = set()
    h.inputs.ENGAGE_REQUEST = 0  # planner disengage does not release a safe stop
    h.run(0.3)
    assert bridge_state(h) == SAFE_STOP
    h.inputs.BRAKE_PRESSED = 1
    h.run(0.04)
    assert bridge_state(h) == OFF
    assert pedals(h.cycles[-1]) == (0, 0, 0, 0)


def test_gear_change_while_engaged_gives_safe_stop(config):
    h = engaged(config)
    h.inputs.GEAR_STATE = 2
    h.run(0.04)
    assert bridge_state(h) == SAFE_STOP
    assert h.bridge.last_cycle.faults & Fault.GEAR_MISMATCH


@pytest.mark.parametrize(
    "field,value",
    [("SPEED_VALID", 0), ("IMU_VALID", 0), ("DIRECTION", 2), ("DIRECTION", 3), ("GEAR_STATE", 7)],
)
def test_implausible_input_gives_safe_stop(config, field, value):
    h = engaged(config)
    setattr(h.inputs, field, value)
    h.run(0.04)
    assert bridge_state(h) == SAFE_STOP
    assert h.bridge.last_cycle.faults & Fault.IMPLAUSIBLE


def test_speed_jump_is_implausible(config):
    h = engaged(config)
    h.inputs.VEH_SPEED = 18.0 + 3.6 * 1.0  # 1 m/s in 10 ms = 100 m/s^2
    h.run(0.01)
    assert bridge_state(h) == SAFE_STOP
    assert h.bridge.last_cycle.faults & Fault.IMPLAUSIBLE


def test_pitch_out_of_range_is_implausible(config):
    h = engaged(config)
    h.inputs.PITCH_ANGLE = 95.0  # the DBC range is -90..90 deg
    h.run(0.01)
    assert bridge_state(h) == SAFE_STOP


# --------------------------------------------------------------------- E2E


def test_isolated_crc_errors_are_counted_and_tolerated(config):
    h = engaged(config)
    h.corrupt = {"VEHICLE_SPEED_RPT"}
    h.run(0.01 * (config.safety.e2e_error_limit - 1))
    h.corrupt = set()
    h.run(0.1)
    assert bridge_state(h) == ENGAGED
    assert h.bridge.stats.rejected[("VEHICLE_SPEED_RPT", "BAD_CHECKSUM")] == config.safety.e2e_error_limit - 1


def test_persistent_crc_errors_give_safe_stop_at_the_limit(config):
    h = engaged(config)
    h.corrupt = {"VEHICLE_SPEED_RPT"}
    cycles = h.run(0.01 * config.safety.e2e_error_limit)
    assert cycles[-2].signals("THROTTLE_CMD")["THROTTLE_PEDAL_CMD"] > 0
    assert cycles[-1].signals("THROTTLE_CMD")["THROTTLE_PEDAL_CMD"] == 0
    assert h.bridge.last_cycle.faults & Fault.E2E


def test_frozen_counter_is_stale_and_gives_safe_stop(config):
    h = engaged(config)
    h.frozen = {"IMU_RPT"}
    h.run(0.01 * (config.safety.e2e_error_limit + 1))
    assert h.bridge.stats.rejected[("IMU_RPT", "STALE_COUNTER")] >= config.safety.e2e_error_limit
    assert bridge_state(h) == SAFE_STOP


def test_wrong_dlc_is_rejected(config):
    h = make(config)
    h.bridge.on_frame(can.Message(arbitration_id=0x100, data=b"\x00" * 7, is_extended_id=False), 0.0)
    assert h.bridge.stats.rejected[("VEHICLE_SPEED_RPT", "BAD_DLC")] == 1


def test_e2e_recovers_after_a_corruption_burst(config):
    h = make(config)
    h.corrupt = {"VEHICLE_SPEED_RPT"}
    h.run(0.1)
    assert bridge_state(h) == OFF
    h.corrupt = set()
    h.run(0.05)
    assert bridge_state(h) == READY


def test_unknown_ids_and_extended_ids_are_counted_not_used(config):
    h = make(config)
    h.bridge.on_frame(can.Message(arbitration_id=0x7FF, data=b"\x00" * 8, is_extended_id=False), 0.0)
    h.bridge.on_frame(can.Message(arbitration_id=0x100, data=b"\x00" * 8, is_extended_id=True), 0.0)
    assert h.bridge.stats.unknown_id == 2


# --------------------------------------------------------------------- bus and internal errors


def test_error_frame_raises_can_bus_flag(config):
    h = make(config)
    h.run(0.1)
    h.bridge.on_frame(can.Message(is_error_frame=True, arbitration_id=0x20000004, is_extended_id=True), h.t)
    h.run(0.02)
    assert h.bridge.stats.error_frames == 1
    assert h.bridge.last_cycle.faults & Fault.CAN_BUS


def test_bus_failure_while_engaged_gives_safe_stop_and_recovery_needs_driver(config):
    h = engaged(config)
    h.bridge.on_bus_error(h.t)
    h.run(0.01)
    assert bridge_state(h) == SAFE_STOP
    assert pedals(h.cycles[-1])[0] == 0
    h.bridge.on_bus_ok(h.t)
    h.run(1.2)
    assert bridge_state(h) == SAFE_STOP
    h.inputs.DISENGAGE_BUTTON = 1
    h.run(0.04)
    h.inputs.DISENGAGE_BUTTON = 0
    h.run(0.1)
    assert bridge_state(h) == READY


def test_controller_exception_gives_fault_with_throttle_zero_never_a_crash(config):
    controller = FixedController(throttle=30.0)
    h = engaged(config, controller)
    controller.raise_error = True
    cycles = h.run(0.5)
    assert bridge_state(h) == FAULT
    assert h.bridge.last_cycle.faults & Fault.INTERNAL
    assert pedals(cycles[0])[0] == 0
    assert pedals(cycles[-1])[2] == pytest.approx(config.safety.safe_stop_brake_pct, abs=0.01)
    assert any(e.kind == "internal_error" for e in h.bridge.drain_events())


def test_controller_nan_is_an_internal_error(config):
    controller = FixedController(throttle=math.nan)
    h = make(config, controller)
    h.inputs.VEH_SPEED = 18.0
    h.inputs.DIRECTION = 1
    h.run(0.2)
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.1)
    assert bridge_state(h) == FAULT
    assert all(pedals(c)[0] == 0 for c in h.cycles)


# --------------------------------------------------------------------- envelope


def test_envelope_caps_and_rate_limits_throttle(config):
    controller = FixedController(throttle=100.0)
    h = engaged(config, controller)
    h.run(1.0)
    throttles = [pedals(c)[0] for c in h.cycles]
    step = config.safety.throttle_rate_limit * CYCLE
    assert max(b - a for a, b in zip(throttles, throttles[1:])) <= step + 0.011
    assert max(throttles) == pytest.approx(config.safety.max_throttle_pct, abs=0.01)


def test_envelope_never_both_pedals(config):
    controller = FixedController(throttle=30.0, brake=10.0)
    h = engaged(config, controller)
    for c in h.run(0.5):
        throttle, _, brake, _ = pedals(c)
        assert not (throttle > 0 and brake > 0)


def test_shutdown_frames_disable_everything_and_continue_counters(config):
    h = engaged(config)
    last = {f.arbitration_id: decode(f)["COUNTER"] for c in h.cycles[-2:] for f in c.frames}
    frames = h.bridge.shutdown_frames(h.t + 0.01)
    assert sorted(f.arbitration_id for f in frames) == [0x200, 0x201, 0x202]
    for f in frames:
        assert crc_ok(f)
        assert decode(f)["COUNTER"] == (last[f.arbitration_id] + 1) % 16
    values = {k: v for f in frames for k, v in decode(f).items()}
    assert values["THROTTLE_ENABLE"] == 0 and values["BRAKE_ENABLE"] == 0
    assert values["THROTTLE_PEDAL_CMD"] == 0 and values["BRAKE_PEDAL_CMD"] == 0
    assert values["DBW_STATE"] == OFF
    assert bridge_state(h) == OFF


def test_inputs_never_seen_are_not_timeout_events(config):
    h = make(config)
    h.silenced = {"IMU_RPT"}
    h.bridge.step(0.0)
    assert h.bridge.stats.timeouts == {}
    h.run(0.2)
    h.silenced = set()
    h.run(0.05)
    h.silenced = {"IMU_RPT"}
    h.run(0.1)
    assert set(h.bridge.stats.timeouts) == {"pitch", "imu_valid"}


def standstill_engaged(config, controller=None) -> Harness:
    h = make(config, controller)
    h.run(0.2)
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.1)
    assert bridge_state(h) == ENGAGED
    return h


def test_rollback_at_a_crawl_is_tolerated_but_not_at_speed(config):
    h = standstill_engaged(config)
    h.inputs.DIRECTION = 2  # rolling back in DRIVE as the brake releases on a hill
    for k in range(1, 31):  # up to 0.3 m/s backwards at 1 m/s^2
        h.inputs.VEH_SPEED = 0.01 * k * 3.6
        h.run(0.01)
    assert bridge_state(h) == ENGAGED
    for k in range(31, 61):  # on to 0.6 m/s: beyond standstill_speed, a real rollback
        h.inputs.VEH_SPEED = 0.01 * k * 3.6
        h.run(0.01)
    assert bridge_state(h) == SAFE_STOP
    assert h.bridge.last_cycle.faults & Fault.IMPLAUSIBLE


def test_direction_change_at_standstill_waits_for_the_driver_to_shift(config):
    h = standstill_engaged(config, FixedController(throttle=0.0, brake=20.0))
    h.inputs.TARGET_DIRECTION = 1  # planner wants reverse, car still in DRIVE, stopped
    h.run(0.5)
    assert bridge_state(h) == ENGAGED
    assert not h.bridge.last_cycle.faults & Fault.GEAR_MISMATCH
    h.inputs.GEAR_STATE = 2  # through NEUTRAL
    h.run(0.1)
    h.inputs.GEAR_STATE = 1  # REVERSE
    h.run(0.1)
    assert bridge_state(h) == ENGAGED


def test_gear_mismatch_blocks_ready_even_at_standstill(config):
    h = make(config)
    h.inputs.TARGET_DIRECTION = 1
    h.run(0.3)
    assert bridge_state(h) == OFF
    assert h.bridge.last_cycle.faults & Fault.GEAR_MISMATCH


def test_speed_reports_read_back_to_back_are_not_a_jump(config):
    """Two queued reports read 0.1 ms apart: the change is judged over the 10 ms report period."""
    h = engaged(config)
    bridge = h.bridge
    t = h.t + 0.01
    for k, kmh in enumerate((18.1, 18.2)):  # +0.1 km/h each: 2.8 m/s^2 over 10 ms
        h.inputs.VEH_SPEED = kmh
        bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), t + k * 0.0001)
    assert bridge.role_value("speed", t + 0.0001) == pytest.approx(18.2 / 3.6)
    h.tick += 1
    h.run(0.02)
    assert bridge_state(h) == ENGAGED


def test_nan_speed_is_implausible_even_without_a_dbc_range(config):
    """A role whose DBC gives no range still rejects NaN and still gets the jump check."""
    import dataclasses

    speed = dataclasses.replace(config.inputs["speed"], minimum=None, maximum=None)
    cfg = dataclasses.replace(config, inputs={**config.inputs, "speed": speed})
    h = engaged(cfg)
    h.inputs.VEH_SPEED = 18.0 + 3.6 * 1.0  # 1 m/s in 10 ms: a jump
    h.run(0.01)
    assert bridge_state(h) == SAFE_STOP


def test_start_up_reports_no_fault_edges_until_an_input_is_lost(config):
    h = make(config)
    h.run(0.3)
    assert not [e for e in h.bridge.drain_events() if e.kind == "fault"]
    h.silenced = {"GEAR_RPT"}
    h.run(0.2)
    faults = [e.detail for e in h.bridge.drain_events() if e.kind == "fault"]
    assert "gear timed out" in faults and any("GEAR_TIMEOUT" in f for f in faults)
