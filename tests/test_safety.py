"""The supervisor's pure parts: next_state corner cases and the output envelope."""

from __future__ import annotations

import math

from hypothesis import given
from hypothesis import strategies as st

from dbw_bridge.safety import Conditions, DbwState, Envelope, Fault, next_state
from dbw_bridge.safety_conf import SafetyConf

QUIET = dict(
    faults=Fault(0), bus_failed=False, driver_braking=False, driver_override=False,
    engage_request=False, engage_edge=False, internal_error=False,
)


def c(**kw) -> Conditions:
    return Conditions(**{**QUIET, **kw})


def test_off_never_engages_directly():
    assert next_state(DbwState.OFF, c(engage_request=True, engage_edge=True)) == DbwState.READY


def test_can_bus_flag_blocks_ready_but_error_frames_do_not_stop_an_engaged_bridge():
    assert next_state(DbwState.OFF, c(faults=Fault.CAN_BUS)) == DbwState.OFF
    assert next_state(DbwState.ENGAGED, c(faults=Fault.CAN_BUS, engage_request=True)) == DbwState.ENGAGED


def test_target_timeout_is_a_safe_stop_not_a_disengage():
    assert next_state(DbwState.ENGAGED, c(faults=Fault.TARGET_TIMEOUT)) == DbwState.SAFE_STOP


def test_override_wins_over_faults_while_engaged():
    assert next_state(DbwState.ENGAGED, c(driver_override=True, faults=Fault.SPEED_TIMEOUT)) == DbwState.OFF


def test_internal_error_wins_over_other_faults():
    assert next_state(DbwState.ENGAGED, c(internal_error=True, faults=Fault.E2E, engage_request=True)) == DbwState.FAULT


def test_safe_stop_and_fault_hold_without_driver():
    for state in (DbwState.SAFE_STOP, DbwState.FAULT):
        assert next_state(state, c()) == state
        assert next_state(state, c(engage_request=True, engage_edge=True)) == state


CONF = SafetyConf()


def test_envelope_zero_and_disabled_outside_active_states():
    env = Envelope(CONF, 0.01)
    for state in (DbwState.OFF, DbwState.READY):
        cmd = env.apply(state, 50.0, 50.0, 1.0)
        assert (cmd.throttle_pct, cmd.brake_pct, cmd.enable) == (0.0, 0.0, False)


def test_envelope_throttle_rises_at_rate_and_falls_at_once():
    env = Envelope(CONF, 0.01)
    steps = [env.apply(DbwState.ENGAGED, 50.0, 0.0, 1.0).throttle_pct for _ in range(5)]
    assert steps == [2.0, 4.0, 6.0, 8.0, 10.0]  # 200 %/s x 10 ms
    assert env.apply(DbwState.ENGAGED, 0.0, 0.0, 0.0).throttle_pct == 0.0


def test_envelope_no_throttle_in_safe_stop():
    env = Envelope(CONF, 0.01)
    assert env.apply(DbwState.SAFE_STOP, 30.0, 20.0, -1.0).throttle_pct == 0.0


@given(
    st.sampled_from(list(DbwState)),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(allow_nan=True, allow_infinity=True),
)
def test_envelope_invariants(state, throttle, brake, accel):
    env = Envelope(CONF, 0.01)
    for _ in range(3):
        cmd = env.apply(state, throttle, brake, accel)
        assert all(math.isfinite(v) for v in (cmd.throttle_pct, cmd.brake_pct, cmd.accel_cmd))
        assert 0.0 <= cmd.throttle_pct <= CONF.max_throttle_pct
        assert 0.0 <= cmd.brake_pct <= CONF.max_brake_pct
        assert not (cmd.throttle_pct > 0 and cmd.brake_pct > 0)
        if state != DbwState.ENGAGED:
            assert cmd.throttle_pct == 0.0
