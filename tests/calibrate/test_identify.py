"""Identification on synthetic responses of vehicles with known parameters, and the twin built from it.

The responses come from the simulator's own model (``synthetic_drive``: the
:class:`VehicleModel` stepped every 10 ms, open loop, no CAN), so the truth is
the model's :class:`VehicleParams`; the identification's dead times are the
continuous-time ones the simulator shows (``measured_dead_time``: the parameter less half
its 10 ms step).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from synthetic_drive import DT, PROGRAMME, synthetic_drive

from dbw_bridge.calibrate.conf import IdentifyConf
from dbw_bridge.calibrate.errors import CalibrationDataError
from dbw_bridge.calibrate.extract import Extracted
from dbw_bridge.calibrate.fit import lowpass_zero_phase
from dbw_bridge.calibrate.identify import (
    NAMES,
    ZeroPhaseLowpass,
    _closed_loop,
    actuator_response,
    identify,
    twin_vehicle,
)
from dbw_bridge.sim.twin import measured_dead_time
from dbw_bridge.sim.vehicle_model import VehicleModel, VehicleParams

REFERENCE = VehicleParams()
#: A vehicle unlike the reference in every identified respect.
OTHER = VehicleParams(mass_kg=1950.0, drag_area_m2=0.85, rolling_coeff=0.013, max_drive_force_n=6200.0,
                      max_power_w=120_000.0, throttle_deadzone_pct=7.0, brake_deadzone_pct=2.5, creep_force_n=600.0,
                      creep_fade_speed_mps=3.0, brake_gain_n_per_pct=115.0, throttle_tau_s=0.32,
                      throttle_dead_time_s=0.14, brake_tau_s=0.18, brake_dead_time_s=0.10)


def truth(p: VehicleParams) -> dict[str, float]:
    """What the identification should find for ``p``: the model's quantities per unit mass."""
    return {
        "throttle_dead_time_s": measured_dead_time(p.throttle_dead_time_s), "throttle_tau_s": p.throttle_tau_s,
        "brake_dead_time_s": measured_dead_time(p.brake_dead_time_s), "brake_tau_s": p.brake_tau_s,
        "throttle_deadzone_pct": p.throttle_deadzone_pct, "max_drive_accel_mps2": p.max_drive_force_n / p.mass_kg,
        "power_per_mass_w_kg": p.max_power_w / p.mass_kg, "creep_accel_mps2": p.creep_force_n / p.mass_kg,
        "creep_fade_speed_mps": p.creep_fade_speed_mps, "brake_gain_mps2_per_pct": p.brake_gain_n_per_pct / p.mass_kg,
        "brake_deadzone_pct": p.brake_deadzone_pct, "coast_c0_mps2": p.rolling_coeff * p.gravity_mps2,
        "coast_c2_per_m": 0.5 * p.air_density_kg_m3 * p.drag_area_m2 / p.mass_kg,
    }


@pytest.fixture(scope="module")
def clean():
    return identify(synthetic_drive(REFERENCE))


@pytest.fixture(scope="module")
def noisy():
    """Speed noise 0.05 m/s, 0.01 km/h quantisation, 10 % of the frames lost, a 30 ms report delay."""
    data = synthetic_drive(OTHER, noise_mps=0.05, drop=0.1, report_delay_s=0.03, seed=4)
    return identify(data, IdentifyConf(report_delay_s=0.03))


# --- the building blocks -------------------------------------------------------------


def test_actuator_response_is_a_dead_time_then_the_exact_first_order_step_response():
    command = np.zeros(400)
    command[100:] = 50.0
    tau = 0.25
    whole = actuator_response(command, DT, 0.08, tau)  # 8 samples: the step acts from sample 108
    k = np.arange(400)
    expected = np.where(k >= 108, 50.0 * (1.0 - np.exp(-(k - 108) * DT / tau)), 0.0)
    assert np.max(np.abs(whole - expected)) < 1e-9
    half = actuator_response(command, DT, 0.085, tau)  # half a sample later: as a step at 108.5
    late = k >= 112
    shifted = 50.0 * (1.0 - np.exp(-(k - 108.5) * DT / tau))
    assert np.max(np.abs(half[late] - shifted[late])) < 0.01
    assert np.all(actuator_response(np.full(50, 30.0), DT, 0.1, 0.2) == 30.0)  # starts settled


def test_zero_phase_lowpass_is_the_calibration_filter():
    rng = np.random.default_rng(1)
    x = np.cumsum(rng.normal(size=3000))
    ours = ZeroPhaseLowpass(DT, 1.0)(x)
    theirs = lowpass_zero_phase(x, DT, 1.0)
    inner = slice(400, -400)
    assert np.max(np.abs(ours[inner] - theirs[inner])) < 1e-6 * np.ptp(x)
    rows = ZeroPhaseLowpass(DT, 1.0)(np.vstack((x, 2 * x)))
    assert np.allclose(rows[1], 2 * ours)


def test_closed_loop_marks_commands_that_change_again_within_a_second():
    held = np.repeat([0.0, 20.0, 20.0, -30.0], 150)  # steps held 1.5 s
    jitter = 10.0 + np.sin(np.arange(300))  # a speed controller's corrections, every sample
    command = np.concatenate((jitter, held))
    marked = _closed_loop(command, DT)
    assert marked[1:300].all() and not marked[301:].any()


# --- identification --------------------------------------------------------------------


def test_a_noise_free_drive_gives_the_model_parameters(clean):
    for name, true in truth(REFERENCE).items():
        e = clean.estimates[name]
        assert e.identified, name
        tolerance = 0.01 if "dead_time" in name or "deadzone" in name else 0.005 * abs(true)
        assert e.value == pytest.approx(true, abs=tolerance), name
    assert clean.quality["all"].r2 > 0.99999


def test_noise_quantisation_lost_frames_and_a_report_delay(noisy):
    true = truth(OTHER)
    for name in ("throttle_dead_time_s", "throttle_tau_s", "brake_dead_time_s", "brake_tau_s"):
        e = noisy.estimates[name]
        assert abs(e.value - true[name]) <= 0.10 * true[name], name  # the goal: within 10 %
        assert abs(e.value - true[name]) <= 4.0 * e.se, name  # and within its own uncertainty
    for name in ("coast_c0_mps2", "coast_c2_per_m"):
        e = noisy.estimates[name]
        assert abs(e.value - true[name]) <= 0.15 * true[name], name  # goal: within 15 %
        assert abs(e.value - true[name]) <= 4.0 * e.se, name
    for name in ("throttle_deadzone_pct", "brake_deadzone_pct", "brake_gain_mps2_per_pct", "max_drive_accel_mps2",
                 "creep_accel_mps2"):
        assert noisy.value(name) == pytest.approx(true[name], rel=0.05, abs=0.3), name
    q = noisy.quality["all"]
    assert 0.99 < q.r2 < 1.0 and 0.01 < q.rms_mps2 < 0.05  # the noise floor of a 0.05 m/s speed noise


#: Steps only: enough for the dead times and lags.
STEPS = PROGRAMME[:2] + PROGRAMME[4:6]


def test_the_report_delay_is_taken_off_the_dead_times():
    data = synthetic_drive(REFERENCE, STEPS, report_delay_s=0.05)
    late = identify(data)
    told = identify(data, IdentifyConf(report_delay_s=0.05))
    for name in ("throttle_dead_time_s", "brake_dead_time_s"):
        assert late.value(name) == pytest.approx(truth(REFERENCE)[name] + 0.05, abs=0.002)
        assert told.value(name) == pytest.approx(truth(REFERENCE)[name], abs=0.002)
        assert "less report_delay_s 0.05 s" in told.estimates[name].note


def test_a_grade_shown_by_the_pitch_changes_nothing():
    """Up a 4 % grade (the pitch reports it): the same car, its grade force in the model, not in the parameters."""
    uphill = identify(synthetic_drive(REFERENCE, STEPS, grade=0.04))
    for name in ("throttle_dead_time_s", "throttle_tau_s", "brake_dead_time_s", "brake_tau_s",
                 "brake_gain_mps2_per_pct", "coast_c0_mps2", "max_drive_accel_mps2"):
        assert uphill.value(name) == pytest.approx(truth(REFERENCE)[name], rel=0.01, abs=0.001), name


def test_what_the_drive_does_not_show_is_assumed_from_the_reference_vehicle():
    # no full throttle above the power-limit speed, no coasting below the creep speed
    programme = [e for e in PROGRAMME if e[0] not in (26.0, 3.2)]
    result = identify(synthetic_drive(OTHER, programme))
    assumed = set(result.assumed)
    assert {"power_per_mass_w_kg", "creep_accel_mps2", "creep_fade_speed_mps"} <= assumed
    assert "throttle_tau_s" not in assumed and "coast_c2_per_m" not in assumed
    e = result.estimates["power_per_mass_w_kg"]
    assert e.value == REFERENCE.max_power_w / REFERENCE.mass_kg and math.isnan(e.se)
    assert "the reference vehicle's value" in e.note
    assert result.value("throttle_tau_s") == pytest.approx(OTHER.throttle_tau_s, rel=0.01)


def test_closed_loop_stretches_are_not_fitted():
    """A driver correcting every sample (here: the speed's noise fed back) is left out; steps still count."""
    data = synthetic_drive(REFERENCE, STEPS, noise_mps=0.05, seed=2)
    segment = data.segments[0]
    rng = np.random.default_rng(0)
    jitter = slice(0, 200)  # the first 2 s: a command that changes every 10 ms
    segment.throttle[jitter] = 5.0 + rng.normal(0, 1, 200).clip(-4, 4)
    segment.command[jitter] = segment.throttle[jitter]
    result = identify(data)
    assert not result.series[0].fitted[:300].any()  # the jitter and the filter's second after it
    n = len(segment.t)
    throttle = 10.0 + rng.normal(0, 1, n)
    brake = np.where(np.arange(n) % 7 == 0, 5.0, 0.0)
    only_jitter = dataclasses.replace(segment, throttle=throttle, brake=brake, command=throttle - brake)
    with pytest.raises(CalibrationDataError, match="closed-loop speed control.*open_loop_only: false"):
        identify(Extracted([only_jitter], "commands", "speed"))


def test_too_little_data_is_an_error_naming_what_to_drive():
    with pytest.raises(CalibrationDataError, match="too little data"):
        identify(synthetic_drive(REFERENCE, [(5.0, ((0.0, 1.0),))]))
    throttle_only = [(9.0, ((0.0, 2.5), (40.0, 3.0), (0.0, 3.0)))]
    with pytest.raises(CalibrationDataError, match="no brake in the held .open-loop. driven data"):
        identify(synthetic_drive(REFERENCE, throttle_only))


# --- the twin ------------------------------------------------------------------------


def test_the_twin_holds_the_vehicles_parameters(clean):
    twin = twin_vehicle(clean)
    p = twin.params
    for key in ("throttle_dead_time_s", "brake_dead_time_s"):
        # the simulator's convention (the continuous-time value plus half its 10 ms step), unrounded
        assert getattr(p, key) == pytest.approx(getattr(REFERENCE, key), abs=0.001)
    for key in ("throttle_tau_s", "brake_tau_s", "max_drive_force_n", "max_power_w", "creep_force_n",
                "brake_gain_n_per_pct", "rolling_coeff", "drag_area_m2", "creep_fade_speed_mps"):
        assert getattr(p, key) == pytest.approx(getattr(REFERENCE, key), rel=0.005), key
    assert p.throttle_deadzone_pct == pytest.approx(4.0, abs=0.01) and p.brake_deadzone_pct < 0.01
    assert set(twin.assumed) == {"mass_kg", "air_density_kg_m3", "gravity_mps2"}
    assert set(twin.identified) == set(twin.uncertainty) and len(twin.identified) == 13
    heavy = twin_vehicle(dataclasses.replace(clean, conf=IdentifyConf(mass_kg=3200.0)))
    assert heavy.params.mass_kg == 3200.0 and "mass_kg" not in heavy.assumed
    assert heavy.params.max_drive_force_n == pytest.approx(2 * p.max_drive_force_n)
    assert heavy.params.drag_area_m2 == pytest.approx(2 * p.drag_area_m2)


def _drive(params: VehicleParams, commands: np.ndarray, speed: float) -> tuple[np.ndarray, np.ndarray]:
    model = VehicleModel(params, speed=speed)
    speeds, accels = np.empty(len(commands)), np.empty(len(commands))
    for i, c in enumerate(commands):
        model.step(DT, max(c, 0.0), max(-c, 0.0))
        speeds[i], accels[i] = model.speed, model.accel
    return speeds, accels


def test_the_twin_drives_like_the_vehicle_it_was_identified_from(noisy):
    """Commands the identification never saw: speed within 0.1 m/s RMS over 50 s, acceleration within 0.05 m/s^2."""
    twin = twin_vehicle(noisy).params
    rng = np.random.default_rng(7)
    levels = rng.choice([-40.0, -15.0, -5.0, 0.0, 5.0, 10.0, 25.0, 50.0, 80.0], size=25)
    commands = np.repeat(levels, 200)  # 2 s each, 50 s
    for start in (4.0, 15.0):
        true_v, true_a = _drive(OTHER, commands, start)
        twin_v, twin_a = _drive(twin, commands, start)
        assert np.sqrt(np.mean((true_v - twin_v) ** 2)) < 0.1
        assert np.sqrt(np.mean((true_a - twin_a) ** 2)) < 0.05
    reference_v, reference_a = _drive(REFERENCE, commands, 15.0)
    # the check can fail: the reference car, which the twin started from, drives differently
    assert np.sqrt(np.mean((true_v - reference_v) ** 2)) > 0.3
    assert np.sqrt(np.mean((true_a - reference_a) ** 2)) > 0.1


def test_every_parameter_has_a_unit_and_a_description(clean):
    assert tuple(clean.estimates) == NAMES
    for e in clean.estimates.values():
        assert e.unit.startswith("[") and e.doc
