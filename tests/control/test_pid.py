"""PID, PIDBC and PIDIC against hand-computed steps."""

from __future__ import annotations

import math

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbw_bridge.control.pid import PID, PIDBC, PIDIC, PidConf


def test_pid_proportional_integral_derivative_by_hand() -> None:
    pid = PID(PidConf(kp=1.0, ki=0.5, kd=0.1, integrator_saturation_level=1.0))
    # first call: no derivative; integral = 0.5 * 2 * 0.1 = 0.1; 2 + 0.1 = 2.1
    assert pid.control(2.0, 0.1) == pytest.approx(2.1)
    # derivative (1 - 2) / 0.1 = -10 -> -1.0; integral 0.1 + 0.05 = 0.15
    assert pid.control(1.0, 0.1) == pytest.approx(1.0 + 0.15 - 1.0)
    assert (pid.p, pid.i, pid.d) == pytest.approx((1.0, 0.15, -1.0))


def test_pid_non_positive_dt_returns_previous_output_and_changes_nothing() -> None:
    pid = PID(PidConf(kp=1.0, ki=0.5, kd=0.1, integrator_saturation_level=1.0))
    pid.control(2.0, 0.1)
    previous = pid.control(1.0, 0.1)
    assert pid.control(100.0, 0.0) == previous
    assert pid.control(100.0, -1.0) == previous
    # state unchanged: derivative against error 1.0, integral 0.15 + 0.05
    assert pid.control(1.0, 0.1) == pytest.approx(1.0 + 0.2 + 0.0)


def test_pid_integrator_clamps_with_status() -> None:
    pid = PID(PidConf(kp=0.0, ki=10.0, integrator_saturation_level=1.0))
    assert pid.control(2.0, 0.1) == pytest.approx(1.0)  # 10 * 2 * 0.1 = 2 -> clamped to 1
    assert pid.integrator_saturation_status == 1
    assert pid.control(-5.0, 0.1) == pytest.approx(-1.0)  # 1 - 5 = -4 -> -1
    assert pid.integrator_saturation_status == -1
    assert pid.control(0.5, 0.1) == pytest.approx(-0.5)
    assert pid.integrator_saturation_status == 0


def test_pid_output_is_not_clamped() -> None:
    pid = PID(PidConf(kp=10.0, output_saturation_level=1.0))
    assert pid.control(5.0, 0.01) == pytest.approx(50.0)


def test_pid_hold_freezes_the_integral() -> None:
    pid = PID(PidConf(kp=0.0, ki=1.0))
    pid.control(1.0, 0.5)
    pid.set_integrator_hold(True)
    assert pid.control(1.0, 0.5) == pytest.approx(0.5)
    pid.set_integrator_hold(False)
    assert pid.control(1.0, 0.5) == pytest.approx(1.0)


def test_pid_disabled_integrator_stays_zero() -> None:
    pid = PID(PidConf(kp=1.0, ki=1.0, integrator_enable=False))
    pid.control(3.0, 1.0)
    assert pid.control(3.0, 1.0) == pytest.approx(3.0)
    assert pid.i == 0.0


def test_pid_reset_and_reset_integral() -> None:
    pid = PID(PidConf(kp=1.0, ki=1.0, kd=1.0))
    pid.control(1.0, 1.0)
    pid.reset_integral()
    # integral restarts at 0 (+1), derivative still against the previous error 1.0
    assert pid.control(1.0, 1.0) == pytest.approx(1.0 + 1.0 + 0.0)
    pid.reset()
    # after reset: no derivative on the first call even though the error jumped
    assert pid.control(5.0, 1.0) == pytest.approx(5.0 + 5.0)


def test_set_conf_keeps_the_integral_so_a_gain_change_does_not_jump() -> None:
    pid = PID(PidConf(kp=1.0, ki=1.0))
    pid.control(1.0, 1.0)  # integral 1
    pid.set_conf(PidConf(kp=1.0, ki=5.0))
    assert pid.control(0.0, 1.0) == pytest.approx(1.0)


def test_pidbc_back_calculation_by_hand() -> None:
    pid = PIDBC(PidConf(kp=1.0, ki=1.0, kaw=0.5, output_saturation_level=2.0))
    # u = 1 + 0 + 0.1 = 1.1 inside the limits: integral 0.1, output 1.1
    assert pid.control(1.0, 0.1) == pytest.approx(1.1)
    assert pid.output_saturation_status == 0
    # u = 3 + 0.1 + 0.3 = 3.4 -> aw = 2 - 3.4 = -1.4; integral 0.1 + 0.3 - 0.7 = -0.3
    assert pid.control(3.0, 0.1) == pytest.approx(2.0)
    assert pid.output_saturation_status == 1
    assert pid.i == pytest.approx(-0.3)
    # u = 3 - 0.3 + 0.3 = 3.0 -> aw = -1.0; integral -0.3 + 0.3 - 0.5 = -0.5
    pid.control(3.0, 0.1)
    assert pid.i == pytest.approx(-0.5)
    # the unwound integral lets the output leave saturation at once: 1 - 0.5 + 0.1
    assert pid.control(1.0, 0.1) == pytest.approx(0.6)


def test_pidbc_negative_saturation_and_dt() -> None:
    pid = PIDBC(PidConf(kp=1.0, ki=0.0, kaw=1.0, output_saturation_level=2.0))
    assert pid.control(-5.0, 0.1) == pytest.approx(-2.0)
    assert pid.output_saturation_status == -1
    assert pid.i == pytest.approx(3.0)  # aw = -2 - (-5) = 3
    assert pid.control(1.0, 0.0) == pytest.approx(-2.0)


def test_pidic_conditional_integration_by_hand() -> None:
    pid = PIDIC(PidConf(kp=1.0, ki=1.0, output_saturation_level=2.0))
    assert pid.control(1.0, 0.1) == pytest.approx(1.1)  # integrates: 0.1
    # u = 3 + 0.1 + 0.3 = 3.4 > 2 with e*u > 0: integral frozen at 0.1; raw 3.1
    assert pid.control(3.0, 0.1) == pytest.approx(2.0)
    assert pid.i == pytest.approx(0.1)
    assert pid.output_saturation_status == 1
    # back inside: integrates again, 0.1 - 0.05
    assert pid.control(-0.5, 0.1) == pytest.approx(-0.5 + 0.05)
    assert pid.output_saturation_status == 0


def test_pidic_integrates_when_the_error_unwinds_a_saturated_output() -> None:
    pid = PIDIC(PidConf(kp=0.0, ki=10.0, output_saturation_level=5.0))
    pid.control(1.0, 0.1)
    pid.control(0.9, 0.1)  # integral 1.9
    pid.set_conf(PidConf(kp=0.0, ki=10.0, output_saturation_level=1.0))
    # u = 1.9 + 0.5 > 1, error pushes further: frozen
    assert pid.control(0.05, 0.1) == pytest.approx(1.0)
    assert pid.i == pytest.approx(1.9)
    # u = 1.9 - 0.05 > 1 but the error pulls back: integrates
    pid.control(-0.05, 0.1)
    assert pid.i == pytest.approx(1.85)


def test_pid_conf_rejects_negative_gains_and_nan() -> None:
    with pytest.raises(ValueError, match="kp"):
        PidConf(kp=-1.0)
    with pytest.raises(ValueError, match="integrator_saturation_level"):
        PidConf(kp=1.0, integrator_saturation_level=math.nan)
    with pytest.raises(ValueError, match="integrator_enable"):
        PidConf(kp=1.0, integrator_enable=1)  # type: ignore[arg-type]


@given(st.lists(st.tuples(st.floats(-100, 100), st.floats(1e-4, 1.0)), min_size=1, max_size=50),
       st.sampled_from([PIDBC, PIDIC]))
def test_clamped_controllers_stay_within_the_output_limit(steps, cls) -> None:
    pid = cls(PidConf(kp=1.0, ki=2.0, kd=0.01, kaw=0.3, output_saturation_level=1.5))
    for error, dt in steps:
        assert abs(pid.control(error, dt)) <= 1.5 + 1e-12


@given(st.lists(st.tuples(st.floats(-100, 100), st.floats(1e-4, 1.0)), min_size=1, max_size=50))
def test_pid_integral_stays_within_its_saturation(steps) -> None:
    pid = PID(PidConf(kp=1.0, ki=5.0, integrator_saturation_level=0.3))
    for error, dt in steps:
        pid.control(error, dt)
        assert abs(pid.i) <= 0.3 + 1e-12
