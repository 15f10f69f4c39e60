"""CounterClock (safety/counter_time.py) at the edges of its rule: an advance ``d`` of the E2E counter is
explained when ``d <= 1 + JITTER`` or ``elapsed >= (d - 1 - JITTER) * period``, within ``max_counter_delta``.

The exact boundary of the time rule, times earlier than the reference, ``max_counter_delta`` 1 (the
config's default), and a clock that goes back before any frame or after a rejected one.
"""

from __future__ import annotations

from hypothesis import given, settings
from hypothesis import strategies as st
from reference_car import Harness, load_reference_config, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import Fault
from dbw_bridge.safety.counter_time import JITTER, CounterClock

PERIOD = 0.01  # VEHICLE_SPEED_RPT
times = st.floats(allow_nan=True, allow_infinity=True)


def test_an_advance_is_explained_from_exactly_the_time_its_lost_frames_took():
    # binary-exact times: three ahead (two lost) needs (3 - 1 - JITTER) periods, and that many is enough
    period = 0.25
    assert JITTER == 1.0
    judge = CounterClock(16, period, 3)
    assert judge.judge(0, 0.0)
    assert judge.judge(3, 0.25)
    late = CounterClock(16, period, 3)
    assert late.judge(0, 0.0)
    assert not late.judge(3, 0.2499)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 15), st.sampled_from([1, 2]), st.integers(2, 15), st.floats(1e-3, 1.0),
       st.floats(-1e3, 1e3), times)
def test_one_or_two_ahead_is_always_explained_whatever_the_time(counter, advance, max_delta, period, at, now):
    # the next frame, or the one after a lost frame arriving early; a time earlier than the reference (a
    # frame stamped a little in the future before it) or one that cannot be judged is no evidence against it
    judge = CounterClock(16, period, max_delta)
    assert judge.judge(counter, at)
    assert judge.judge((counter + advance) % 16, now)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 15), st.integers(1, 14), st.floats(1e-3, 1.0), st.floats(-1e3, 1e3), times)
def test_beyond_max_counter_delta_nothing_is_accepted_from_the_reference_alone(counter, max_delta, period, at,
                                                                                now):
    # however much time passed: an advance the receiver does not accept is only a candidate
    judge = CounterClock(16, period, max_delta)
    assert judge.judge(counter, at)
    for advance in range(max_delta + 1, 16):
        fresh = CounterClock(16, period, max_delta)
        assert fresh.judge(counter, at)
        assert not fresh.judge((counter + advance) % 16, now), advance


def test_with_max_counter_delta_1_a_lost_frame_costs_the_next_one_and_the_stream_is_taken_again():
    # max_counter_delta defaults to 1 (AUTOSAR's MaxDeltaCounter 1: no frame may be lost)
    doc = reference_document()
    doc["messages"]["VEHICLE_SPEED_RPT"] = {"e2e": "crc8_j1850"}
    config = config_from_mapping(doc, "strict.yaml")
    assert config.messages["VEHICLE_SPEED_RPT"].max_counter_delta == 1
    h = Harness(Bridge(config))
    h.inputs.VEH_SPEED = 36.0
    for k in range(5):
        h.bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), k * PERIOD)
    stats = h.bridge.stats
    assert stats.accepted["VEHICLE_SPEED_RPT"] == 5
    h.frame("VEHICLE_SPEED_RPT")  # sent, never received
    h.inputs.VEH_SPEED = 40.0
    h.bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), 6 * PERIOD)  # two ahead: rejected
    assert stats.accepted["VEHICLE_SPEED_RPT"] == 5
    assert sum(n for (name, _), n in stats.rejected.items() if name == "VEHICLE_SPEED_RPT") == 1
    assert h.bridge.last_values["speed"] == 36.0 / 3.6
    h.bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), 7 * PERIOD)  # in sequence with it: taken
    assert stats.accepted["VEHICLE_SPEED_RPT"] == 6
    assert abs(h.bridge.last_values["speed"] - 40.0 / 3.6) < 0.05


def test_a_clock_going_back_before_any_counted_frame_is_a_clock_fault_and_nothing_else():
    config = load_reference_config()
    bridge = Bridge(config)
    bridge.step(1.0)
    bridge.step(0.5)  # no counted message has been received yet
    faults = bridge.last_cycle.faults
    assert faults & Fault.CLOCK
    assert not faults & Fault.INTERNAL
    # and the first frames after it are taken
    h = Harness(bridge)
    for k in range(3):
        bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), 0.5 + k * PERIOD)
    assert bridge.stats.accepted["VEHICLE_SPEED_RPT"] == 3


def test_a_fresh_clock_can_be_rebased():
    judge = CounterClock(16, PERIOD, 3)
    judge.rebase(-5.0)
    assert judge.judge(9, -4.0)
    assert judge.judge(10, -3.99)


def test_a_stream_that_jumped_is_taken_from_its_second_frame_across_a_clock_step_back():
    judge = CounterClock(16, 0.1, 3)
    assert judge.judge(0, 1.0)
    assert not judge.judge(8, 1.1)  # seven ahead: a candidate
    judge.rebase(0.5)  # the clock went back: the candidate is dated 0.5
    assert judge.judge(9, 0.6)  # in sequence with the candidate, a period after its new date


def test_a_stream_that_jumped_across_a_clock_step_back_in_the_bridge_is_taken_again():
    config = load_reference_config()
    h = Harness(Bridge(config))
    bridge = h.bridge
    for k in range(5):
        bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), 1.0 + k * PERIOD)
    bridge.step(1.045)
    h.counters["VEHICLE_SPEED_RPT"] = (h.counters["VEHICLE_SPEED_RPT"] + 6) % 16  # the sender restarted
    bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), 1.05)  # seven ahead: rejected (a candidate)
    stats = bridge.stats
    assert stats.accepted["VEHICLE_SPEED_RPT"] == 5
    bridge.step(0.5)  # the clock goes back
    assert bridge.last_cycle.faults & Fault.CLOCK
    bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), 0.51)  # its second frame: taken
    bridge.step(0.52)
    assert stats.accepted["VEHICLE_SPEED_RPT"] == 6
    assert not bridge.last_cycle.faults & Fault.INTERNAL
