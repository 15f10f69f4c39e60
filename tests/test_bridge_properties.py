"""Safety invariants of the Bridge under random frames, timing and faults (hypothesis + fuzz)."""

from __future__ import annotations

import math
import random

import can
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from reference_car import CarInputs, Harness, crc_ok, decode, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.safety import DbwState

ACTIVE = (DbwState.ENGAGED, DbwState.SAFE_STOP, DbwState.FAULT)


@pytest.fixture(scope="module")
def config():
    return load_reference_config()


def check_outputs(bridge: Bridge, frames: list[can.Message], state: DbwState | None = None, cmd=None) -> None:
    """The envelope's promises, read back from the frames the bridge sent in a cycle ending in ``state``."""
    if state is None:  # checked right after the step
        state = bridge.state
        cmd = bridge.last_cycle.command
    if cmd is not None:
        assert math.isfinite(cmd.throttle_pct) and math.isfinite(cmd.brake_pct) and math.isfinite(cmd.accel_cmd)
    values = {}
    for f in frames:
        assert crc_ok(f)
        values.update(decode(f))
    if "THROTTLE_PEDAL_CMD" in values:
        throttle, brake = values["THROTTLE_PEDAL_CMD"], values["BRAKE_PEDAL_CMD"]
        assert not (throttle > 0 and brake > 0), "both pedals"
        if state != DbwState.ENGAGED:
            assert throttle == 0, f"throttle {throttle} in {state.name}"
        if state not in ACTIVE:
            assert values["THROTTLE_ENABLE"] == 0 and values["BRAKE_ENABLE"] == 0 and brake == 0
        assert 0 <= throttle <= 100 and 0 <= brake <= 100


FIELDS = [f for f in CarInputs.__dataclass_fields__]


def random_inputs(draw) -> dict:
    """Physical values, mostly plausible, sometimes not."""
    return {
        "VEH_SPEED": draw(st.floats(0, 200)),
        "DIRECTION": draw(st.integers(0, 3)),
        "SPEED_VALID": draw(st.sampled_from([1, 1, 1, 0])),
        "GEAR_STATE": draw(st.sampled_from([3, 3, 3, 1, 2, 0, 7])),
        "PITCH_ANGLE": draw(st.floats(-10, 10)),
        "LONG_ACCEL": draw(st.floats(-5, 5)),
        "IMU_VALID": draw(st.sampled_from([1, 1, 1, 0])),
        "BRAKE_PEDAL_DRIVER": draw(st.sampled_from([0.0, 0.0, 0.0, 50.0])),
        "THROTTLE_PEDAL_DRIVER": draw(st.sampled_from([0.0, 0.0, 0.0, 50.0])),
        "BRAKE_PRESSED": draw(st.sampled_from([0, 0, 0, 1])),
        "DISENGAGE_BUTTON": draw(st.sampled_from([0, 0, 0, 0, 1])),
        "TARGET_SPEED": draw(st.floats(0, 40)),
        "TARGET_ACCEL": draw(st.floats(-5, 5)),
        "STOP_DISTANCE": draw(st.sampled_from([655.35, 0.0, 3.0, 50.0])),
        "ENGAGE_REQUEST": draw(st.sampled_from([0, 1, 1])),
        "TARGET_DIRECTION": draw(st.sampled_from([0, 0, 0, 1])),
    }


@st.composite
def scenarios(draw):
    """A list of segments: (duration, inputs, silenced, corrupt, frozen, error_frames)."""
    segments = []
    for _ in range(draw(st.integers(2, 8))):
        segments.append(
            (
                draw(st.sampled_from([0.02, 0.05, 0.1, 0.3, 0.6])),
                random_inputs(draw),
                set(draw(st.lists(st.sampled_from(list(DB_RX)), max_size=2))),
                set(draw(st.lists(st.sampled_from(list(DB_RX)), max_size=1))),
                set(draw(st.lists(st.sampled_from(list(DB_RX)), max_size=1))),
                draw(st.booleans()),
                draw(st.booleans()),
            )
        )
    return segments


DB_RX = ("VEHICLE_SPEED_RPT", "GEAR_RPT", "IMU_RPT", "DRIVER_RPT", "LON_TARGET")


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenarios())
def test_random_inputs_and_faults_never_break_the_envelope(config, segments):
    h = Harness(Bridge(config))
    # always start with a clean engagement attempt so ENGAGED is actually explored
    h.inputs = CarInputs(VEH_SPEED=10.0, DIRECTION=1, TARGET_SPEED=3.0)
    for cycle in h.run(0.2):
        check_outputs(h.bridge, cycle.frames, DbwState(cycle.state), cycle.command)
    h.inputs.ENGAGE_REQUEST = 1
    for cycle in h.run(0.04):
        check_outputs(h.bridge, cycle.frames, DbwState(cycle.state), cycle.command)
    assert h.bridge.state == DbwState.ENGAGED  # every example starts from an engaged bridge
    for duration, values, silenced, corrupt, frozen, error_frame, bus_error in segments:
        for key, value in values.items():
            setattr(h.inputs, key, value)
        h.silenced, h.corrupt, h.frozen = silenced, corrupt, frozen
        if error_frame:
            h.bridge.on_frame(can.Message(is_error_frame=True, arbitration_id=0x20000004, is_extended_id=True), h.t)
        if bus_error:
            h.bridge.on_bus_error(h.t)
        else:
            h.bridge.on_bus_ok(h.t)
        for cycle in h.run(duration):
            check_outputs(h.bridge, cycle.frames, DbwState(cycle.state), cycle.command)


@settings(max_examples=40, deadline=None)
@given(
    st.lists(
        st.tuples(
            st.floats(0.0, 0.05),  # time advance
            st.sampled_from([0x100, 0x101, 0x102, 0x103, 0x300, 0x200, 0x202, 0x555]),
            st.binary(min_size=0, max_size=8),
        ),
        max_size=300,
    )
)
def test_random_payloads_and_timing_are_safe(config, events):
    bridge = Bridge(config)
    now = 0.0
    next_step = 0.0
    for dt, fid, data in events:
        now += dt
        while next_step <= now:
            check_outputs(bridge, bridge.step(next_step))
            next_step += config.cycle_time
        bridge.on_frame(can.Message(arbitration_id=fid, data=data, is_extended_id=False), now)


def test_fuzz_a_million_random_frames(config):
    """1,000,000 random frames (ids in and out of the DBC, random DLC and bytes, error frames)."""
    rng = random.Random(20261212)
    bridge = Bridge(config)
    ids = [0x100, 0x101, 0x102, 0x103, 0x300, 0x200, 0x201, 0x202] + [rng.randrange(0x800) for _ in range(24)]
    # a valid engagement first, so the fuzz also hits an engaged bridge
    h = Harness(bridge)
    h.inputs = CarInputs(VEH_SPEED=10.0, DIRECTION=1, TARGET_SPEED=3.0)
    h.run(0.2)
    h.inputs.ENGAGE_REQUEST = 1
    h.run(0.1)
    assert bridge.state == DbwState.ENGAGED
    now = h.t
    good = [h.frame(name) for name in DB_RX]
    step_every = 40
    on_raw = bridge.on_raw
    for i in range(1_000_000):
        now += 0.00025
        r = rng.random()
        if r < 0.002:
            bridge.on_frame(can.Message(is_error_frame=True, arbitration_id=0x20000080, is_extended_id=True), now)
        elif r < 0.05:
            frame = good[i % len(good)]  # replayed valid frames: stale counters
            on_raw(frame.arbitration_id, frame.data, now)
        else:
            on_raw(ids[int(r * 1000) % len(ids)], rng.randbytes(rng.choice((0, 1, 7, 8, 8, 8, 12))), now)
        if i % step_every == 0:
            frames = bridge.step(now)
            if bridge.state != DbwState.ENGAGED:
                for f in frames:
                    if f.arbitration_id == 0x200:
                        assert f.data[0] == 0 and f.data[1] == 0
    assert bridge.stats.frames >= 1_000_000
    assert bridge.stats.internal_errors == 0
    assert bridge.state in (DbwState.SAFE_STOP, DbwState.FAULT, DbwState.OFF)
