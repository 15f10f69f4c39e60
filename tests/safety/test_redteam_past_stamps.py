"""Red team: a frame received with a time from the past opens the rate check and the counter check.

The rate check of speed and pitch (``RateJudge``) and the E2E counter's advance (``CounterClock``)
date their reference at the receive time of the last accepted sample. A sample received with an
older time than that one (frames reordered by the shell, a log with unsorted stamps, a receive
timestamp from another clock for one frame) moved the reference back, so the next sample was judged
against all the time in between: a minute-old stamp let a speed jump from 100 km/h to 0 through, and
a bridge without LONG_ACCEL (the cross-check is optional) drove its 80 % throttle at 100 km/h on it.
A sample from the past now says less about the value at the reference's time (its interval grows
by the rate limit over the difference) and never moves the reference back.
"""

from __future__ import annotations

from reference_car import engaged, load_reference_config, reference_document

from dbw_bridge.bridge import Bridge
from dbw_bridge.config import config_from_mapping
from dbw_bridge.safety import DbwState, Fault
from dbw_bridge.safety.counter_time import CounterClock
from dbw_bridge.safety.plausibility import RateJudge


def test_a_minute_old_speed_report_does_not_launder_a_jump_to_standstill():
    doc = reference_document()
    del doc["inputs"]["long_accel"]  # optional: without it the speed cross-check is off
    h = engaged(Bridge(config_from_mapping(doc, "no_accel.yaml")), 100.0)
    bridge = h.bridge
    bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), h.t - 60.0)  # the same speed, a minute-old stamp
    h.inputs.VEH_SPEED = 0.0
    bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), h.t + 0.005)  # ...then the sensor jumps to 0
    assert not bridge.supervisor.samples.ok["speed"]
    cycles = h.run(1.0)
    assert all(c.command.throttle_pct == 0.0 for c in cycles)
    assert cycles[0].state == DbwState.SAFE_STOP
    assert bridge.last_cycle.faults & Fault.IMPLAUSIBLE


def test_a_sample_from_the_past_keeps_the_reference_time():
    rate, width = 10.0, 0.5
    judge = RateJudge(-100.0, 100.0, rate, width)
    assert judge(20.0, 10.0)
    assert judge(20.3, 8.0)  # 2 s older, within the widths (no allowance for its age: test_safety_plausibility)
    assert judge._t == 10.0
    # judged from 10.0 (the interval [19.8, 20.5] grown by 0.5), not from 8.0 (grown by 20.5)
    assert not judge(22.1, 10.05)
    assert judge(20.9, 10.05)


def test_a_frame_from_the_past_does_not_make_the_time_explain_a_late_replay():
    judge = CounterClock(16, 0.1, 3)
    assert judge.judge(5, 1.0)
    assert judge.judge(6, -59.0)  # the next frame, stamped a minute in the past
    assert not judge.judge(9, 1.001)  # three ahead 1 ms after the reference: a 13-periods-late replay


def test_after_a_frame_from_the_future_the_rate_check_follows_the_car_again():
    # a speed report stamped 30 s ahead is a clock fault and never fresh; the rate check's reference it
    # set must not stay in the future (a sample from the past no longer moves it back): the car, which
    # goes on accelerating at 2 m/s^2, is plausible again and the bridge READY after fault_hold
    h = engaged(Bridge(load_reference_config()), 36.0)
    bridge = h.bridge
    bridge.on_frame(h.frame("VEHICLE_SPEED_RPT"), h.t + 30.0)
    h.inputs.ENGAGE_REQUEST = 0
    states = []
    for _ in range(300):
        h.inputs.VEH_SPEED += 2.0 * 3.6 * 0.01
        h.inputs.LONG_ACCEL = 2.0
        states.append(h.run(0.01)[0].state)
    assert states[0] == DbwState.SAFE_STOP
    h.inputs.BRAKE_PRESSED = 1  # only the driver ends a safe stop
    h.run(0.04)
    h.inputs.BRAKE_PRESSED = 0
    for _ in range(150):
        h.inputs.VEH_SPEED += 2.0 * 3.6 * 0.01
        h.run(0.01)
    assert bridge.supervisor.samples.ok["speed"]
    assert bridge.state == DbwState.READY
