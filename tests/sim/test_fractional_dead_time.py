"""A dead time off the simulator's step grid: the actuator against the closed-form first-order response.

Each step holds the actuator's exact response at the step's end to the
command delayed by the dead time (a command held over its step, as the
bridge sends it). For a step command ``U`` from rest at t = 0, dead time
``D`` and lag ``tau``, the position after the step ending at ``t`` is
``U (1 - exp(-(t - D) / tau))`` for ``t > D`` and 0 before, whatever ``D``
is; a command that changes later adds its own such term (superposition).
"""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbw_bridge.sim.vehicle_model import VehicleModel, VehicleParams

DT = 0.01


def step_response(t: float, dead: float, tau: float) -> float:
    """The closed form: a unit step at 0 through dead time ``dead`` and lag ``tau``, at ``t``."""
    return 0.0 if t <= dead else 1.0 - math.exp(-(t - dead) / tau)


def positions(params: VehicleParams, commands: list[tuple[float, float]], steps: int) -> list[tuple[float, float]]:
    """(throttle, brake) after each step; ``commands[i]`` held over step i (the last one after the list)."""
    model = VehicleModel(params, speed=10.0)
    out = []
    for i in range(steps):
        throttle, brake = commands[min(i, len(commands) - 1)]
        model.step(DT, throttle, brake)
        out.append((model.throttle_pct, model.brake_pct))
    return out


@pytest.mark.parametrize("dead, tau", [(0.1237, 0.3), (0.0931, 0.16), (0.004, 0.25), (0.0555, 0.12)])
def test_a_step_through_a_fractional_dead_time_is_the_closed_form(dead: float, tau: float) -> None:
    params = VehicleParams(throttle_dead_time_s=dead, throttle_tau_s=tau, brake_dead_time_s=dead, brake_tau_s=tau)
    for i, (throttle, _) in enumerate(positions(params, [(40.0, 0.0)], 120)):
        assert throttle == pytest.approx(40.0 * step_response((i + 1) * DT, dead, tau), abs=1e-9)
    for i, (_, brake) in enumerate(positions(params, [(0.0, 25.0)], 120)):
        assert brake == pytest.approx(25.0 * step_response((i + 1) * DT, dead, tau), abs=1e-9)


def test_a_pulse_is_the_difference_of_two_steps() -> None:
    dead, tau = 0.1263, 0.3
    params = VehicleParams(throttle_dead_time_s=dead, throttle_tau_s=tau)
    on = 17  # steps the command is held at 30 %, then 10 %
    got = positions(params, [(30.0, 0.0)] * on + [(10.0, 0.0)], 150)
    for i, (throttle, _) in enumerate(got):
        t = (i + 1) * DT
        expected = 30.0 * step_response(t, dead, tau) - 20.0 * step_response(t - on * DT, dead, tau)
        assert throttle == pytest.approx(expected, abs=1e-9)


def test_no_lag_switches_at_the_step_the_dead_time_ends_in() -> None:
    params = VehicleParams(throttle_dead_time_s=0.034, throttle_tau_s=0.0)
    got = [x for x, _ in positions(params, [(50.0, 0.0)], 6)]
    assert got == [0.0, 0.0, 0.0, 50.0, 50.0, 50.0]  # due at 0.034, inside the step [0.03, 0.04]


@pytest.mark.parametrize("steps", [0, 3, 12])
def test_a_dead_time_on_the_grid_is_the_plain_lag(steps: int) -> None:
    """On the grid the step's usual update: the command waits whole steps, then x += (u - x) alpha."""
    tau = 0.25
    params = VehicleParams(throttle_dead_time_s=steps * DT, throttle_tau_s=tau)
    alpha = 1.0 - math.exp(-DT / tau)
    x, expected = 0.0, []
    for i in range(40):
        x += ((60.0 if i >= steps else 0.0) - x) * alpha
        expected.append(x)
    assert [t for t, _ in positions(params, [(60.0, 0.0)], 40)] == expected


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 0.3), st.floats(0.01, 0.5), st.floats(1.0, 100.0))
def test_the_response_lies_between_the_grid_dead_times_either_side(dead: float, tau: float, command: float) -> None:
    """A longer dead time never responds sooner: the fractional one lies between its two neighbours on the grid."""
    low, high = math.floor(dead / DT + 1e-9) * DT, math.ceil(dead / DT - 1e-9) * DT

    def throttle(d: float) -> list[float]:
        params = VehicleParams(throttle_dead_time_s=round(d, 9), throttle_tau_s=tau)
        return [x for x, _ in positions(params, [(command, 0.0)], 60)]

    for a, x, b in zip(throttle(high), throttle(dead), throttle(low)):
        assert a - 1e-9 <= x <= b + 1e-9


def test_the_car_moves_between_the_grid_dead_times_either_side() -> None:
    """Speed after a throttle step: a dead time of 0.125 s drives between 0.12 s and 0.13 s."""
    def speed(dead: float) -> float:
        model = VehicleModel(VehicleParams(throttle_dead_time_s=dead), speed=5.0)
        for _ in range(30):
            model.step(DT, 30.0, 0.0)
        return model.speed

    assert speed(0.13) < speed(0.125) < speed(0.12)
