"""The opt-in delay compensation: ``feedforward_lead_time`` on synthetic targets with known answers."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbw_bridge.control.calibration import CalibrationTable
from dbw_bridge.control.conf import LonControllerConf
from dbw_bridge.control.longitudinal import LonController, LonMode
from dbw_bridge.control.types import LonState, LonTarget
from dbw_bridge.errors import ConfigError

TABLE = CalibrationTable.from_points([
    (0.0, -2.0, -50.0), (0.0, 0.0, 0.0), (0.0, 3.0, 60.0),
    (30.0, -2.0, -60.0), (30.0, -0.5, 0.0), (30.0, 3.0, 100.0),
])
DT = 0.01
CONF = dataclasses.replace(LonControllerConf(), vehicle_max_speed=30.0)


def controller(**changes: object) -> LonController:
    return LonController(dataclasses.replace(CONF, **changes), TABLE)


def feedforwards(ctl: LonController, accels: list[float], speed: float = 10.0) -> list[float]:
    """The feed-forward the controller used at each step, for a target at ``speed`` with these accelerations."""
    return [ctl.compute(LonState(speed), LonTarget(speed, a), DT).debug.preview_acceleration_reference
            for a in accels]


def test_off_by_default_the_feedforward_is_the_target_acceleration() -> None:
    assert LonControllerConf().feedforward_lead_time == 0.0
    accels = [0.01 * k for k in range(100)]
    assert feedforwards(controller(), accels) == accels


@pytest.mark.parametrize("lead, rate", [(0.3, 1.0), (0.5, -0.8), (1.2, 0.25)])
def test_a_ramp_is_extrapolated_by_the_lead(lead: float, rate: float) -> None:
    """A target acceleration rising at a constant rate: once the rate filter has settled, the feed-forward is
    the target's acceleration ``lead`` seconds ahead, a(t) + lead * rate (the low-passed difference quotient of
    a ramp converges to its slope; the remainder decays as (tau / (tau + dt))^k)."""
    ctl = controller(feedforward_lead_time=lead, feedforward_lead_filter_time=0.1)
    accels = [0.5 + rate * DT * k for k in range(200)]
    used = feedforwards(ctl, accels)
    for k in range(150, 200):
        assert used[k] == pytest.approx(accels[k] + lead * rate, abs=1e-3)


def test_a_launch_step_gets_the_speed_the_delay_costs() -> None:
    """At a launch the target's acceleration steps up from 0 (standing car): the lead adds a pulse whose area
    is lead * step, the speed the actuators' delay would have cost, then fades with the filter."""
    lead, step, tau = 0.5, 1.2, 0.2
    ctl = controller(feedforward_lead_time=lead, feedforward_lead_filter_time=tau)
    for _ in range(50):  # standing, target stopped: the hold
        ctl.compute(LonState(0.0), LonTarget(0.0, 0.0, 0.0), DT)
    assert ctl.mode == LonMode.STANDSTILL
    used = [ctl.compute(LonState(0.0), LonTarget(0.0, step, math.inf), DT).debug.preview_acceleration_reference
            for _ in range(300)]
    assert ctl.mode in (LonMode.LAUNCH, LonMode.DRIVE)
    extra = [u - step for u in used]
    assert extra[0] == pytest.approx(lead * step / (tau + DT))  # the first step's rate: step / dt low-passed
    assert sum(extra) * DT == pytest.approx(lead * step, rel=1e-3)
    assert all(b <= a for a, b in zip(extra, extra[1:])) and extra[-1] < 1e-4


def test_the_lead_never_asks_for_acceleration_a_braking_target_does_not() -> None:
    """The end of a braking (the target's deceleration easing to 0) has a positive rate: the lead may bring the
    feed-forward to 0 early, never above it."""
    ctl = controller(feedforward_lead_time=1.0, feedforward_lead_filter_time=0.05)
    accels = [-2.0] * 20 + [-2.0 + 0.1 * k for k in range(21)] + [0.0] * 30
    used = feedforwards(ctl, accels)
    assert max(used) == 0.0
    assert used[30] == 0.0 and accels[30] < 0.0  # reached 0 before the target did


@settings(max_examples=200, deadline=None)
@given(lead=st.floats(0.0, 2.0), tau=st.floats(1e-3, 2.0),
       accels=st.lists(st.floats(-5.0, 3.0), min_size=1, max_size=60))
def test_property_a_target_acceleration_at_most_0_gets_a_feedforward_at_most_0(
        lead: float, tau: float, accels: list[float]) -> None:
    ctl = controller(feedforward_lead_time=lead, feedforward_lead_filter_time=tau)
    for a, used in zip(accels, feedforwards(ctl, accels, speed=20.0)):
        assert math.isfinite(used)
        if a <= 0.0:
            assert used <= 0.0


def test_no_lead_on_the_first_step_and_after_a_refused_input() -> None:
    """Engagement and a refused input (which resets the controller) start without a rate: bumpless."""
    ctl = controller(feedforward_lead_time=0.5)
    assert feedforwards(ctl, [2.0]) == [2.0]
    assert feedforwards(ctl, [2.5])[0] > 2.5
    assert ctl.compute(LonState(math.nan), LonTarget(10.0, 2.5), DT).debug.input_fault == "state.speed_mps"
    assert feedforwards(ctl, [1.0]) == [1.0]


def test_the_lead_is_in_the_raw_command() -> None:
    ctl = controller(feedforward_lead_time=0.4, enable_slope_offset=False)
    cmd = None
    for k in range(30):
        cmd = ctl.compute(LonState(10.0), LonTarget(10.0, 0.05 * k), DT)
    assert cmd is not None and cmd.debug.preview_acceleration_reference > 0.05 * 29
    assert cmd.debug.acceleration_cmd_raw == pytest.approx(cmd.debug.acceleration_cmd_closeloop
                                                           + cmd.debug.preview_acceleration_reference)


@pytest.mark.parametrize("mapping, message", [
    ({"feedforward_lead_time": -0.1}, "control.feedforward_lead_time"),
    ({"feedforward_lead_time": 2.5}, "control.feedforward_lead_time"),
    ({"feedforward_lead_filter_time": 0.0}, "control.feedforward_lead_filter_time"),
])
def test_out_of_range_is_refused_by_name(mapping: dict[str, float], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        LonControllerConf.from_mapping(mapping)
