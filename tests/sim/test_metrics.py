"""Bench metrics on hand-made traces with hand-computed results."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbw_bridge.sim.metrics import (TOLERANCE_BAND_MPS, FaultReaction, TraceRecorder, fault_reactions, jerk_rms,
                                    overlap_cycles, pair_cycles, pedal_switches, pedal_switches_per_minute,
                                    real_time_factor, speed_tracking_error, stop_position_errors, summarize,
                                    tolerance_band_violations)
from dbw_bridge.sim.network import SimNetwork
from dbw_bridge.sim.planner import SimPlanner
from dbw_bridge.sim.profile import SpeedProfile
from dbw_bridge.sim.vehicle import SimVehicle


def test_speed_tracking_error_by_hand():
    # Target 10 m/s held from t=0; actual errors +1, -1, +2, 0 -> RMSE sqrt(6/4), max 2.
    rmse, max_err = speed_tracking_error([0.0], [10.0], [0.1, 0.2, 0.3, 0.4], [11, 9, 12, 10])
    assert rmse == pytest.approx(math.sqrt(1.5)) and max_err == 2.0
    # Zero-order hold: the target changes to 20 at t=0.25; samples before the first target are skipped.
    rmse, max_err = speed_tracking_error([0.0, 0.25], [10.0, 20.0], [-0.1, 0.2, 0.3], [0, 10, 19])
    assert rmse == pytest.approx(math.sqrt(0.5)) and max_err == 1.0
    # A window.
    rmse, _ = speed_tracking_error([0.0], [10.0], [0.1, 0.2, 0.3], [13, 11, 11], t_start=0.15)
    assert rmse == 1.0
    assert math.isnan(speed_tracking_error([], [], [1.0], [1.0])[0])


def test_tolerance_band_uses_the_extremes_within_one_second():
    # Target ramps 0 -> 10 m/s over 10 s (1 m/s^2), sampled at 10 Hz.
    tt = np.arange(0, 10.01, 0.1)
    tv = tt.copy()
    # At t=5 the band is [4 - 0.894, 6 + 0.894]: 6.8 is inside (the +1 s target is 6), 3.0 is not.
    at = np.array([5.0, 5.1, 5.2, 5.3, 6.0, 7.0])
    av = np.array([6.8, 3.0, 3.0, 5.3, 10.0, 7.0])
    result = tolerance_band_violations(tt, tv, at, av)
    # At 6.0 the band is [5 - 0.894, 7 + 0.894]: 10.0 is out. Runs: [5.1, 5.2] and [6.0] -> 2
    # excursions; seconds: each sample's interval to the next, 0.1 + 0.1 + 1.0 (6.0 -> 7.0).
    assert result.count == 2
    assert result.seconds == pytest.approx(1.2)
    assert TOLERANCE_BAND_MPS == pytest.approx(0.89408)


def test_tolerance_band_edge_and_no_violation():
    tt = [0.0, 1.0, 2.0]
    tv = [5.0, 5.0, 5.0]
    inside = tolerance_band_violations(tt, tv, [0.5, 1.5], [5.89, 4.11])
    assert inside == (0, 0.0)
    assert tolerance_band_violations(tt, tv, [1.0], [5.9]).count == 1


def test_pair_cycles_and_overlap():
    t = [0.0, 0.01, 0.02, 0.03]
    thr = [10.0, 5.0, 0.0, 0.0]
    brk_t = [0.0, 0.01, 0.02, 0.04]  # the 0.03 brake frame is missing, an extra one at 0.04
    brk = [0.0, 3.0, 20.0, 0.0]
    ct, cthr, cbrk = pair_cycles(t, thr, brk_t, brk)
    assert ct.tolist() == [0.0, 0.01, 0.02]
    assert overlap_cycles(cthr, cbrk) == 1  # only the 0.01 cycle has both above 0


def test_pedal_switches_ignore_coasting_gaps():
    # T T - - B B - T : throttle->brake, brake->throttle = 2 switches; coasting does not count.
    thr = [5, 5, 0, 0, 0, 0, 0, 5]
    brk = [0, 0, 0, 0, 9, 9, 0, 0]
    assert pedal_switches(thr, brk) == 2
    assert pedal_switches([0, 5, 0, 5], [0, 0, 0, 0]) == 0
    assert pedal_switches([], []) == 0
    # 2 switches over 30 s -> 4 per minute.
    assert pedal_switches_per_minute(np.linspace(0, 30, 8), thr, brk) == pytest.approx(4.0)
    # A threshold turns tiny commands into coasting.
    assert pedal_switches([5, 0, 5], [0, 0.2, 0], threshold_pct=0.5) == 0


def test_jerk_rms_by_hand():
    t = np.arange(0, 5, 0.01)
    # v = t^2 / 2: acceleration t, jerk 1 everywhere; central differences are exact for it.
    assert jerk_rms(t, t ** 2 / 2) == pytest.approx(1.0)
    # v = t^3 / 6: jerk = t (the central differences add a constant h^2/6 to the acceleration,
    # which the next difference removes), evaluated on t = 0.1 .. 4.89 -> RMS of t over that range.
    inner = t[10:-10]
    assert jerk_rms(t, t ** 3 / 6) == pytest.approx(math.sqrt(np.mean(inner ** 2)))
    assert jerk_rms(t, 2 * t + 1) == pytest.approx(0.0, abs=1e-9)
    assert math.isnan(jerk_rms([0, 1], [0, 1]))
    with pytest.raises(ValueError):
        jerk_rms(t, t, k=0)


def test_stop_position_error_by_hand():
    # Target: 0 until 1 s, 10 m/s from 1 s to 3 s, 0 after: a box of 2 s (trapezoids on a 0.5 s grid):
    tt = np.arange(0, 6.01, 0.5)
    tv = np.where((tt >= 1.5) & (tt <= 2.5), 10.0, 0.0)
    # Target distance over [1.0, 3.0]: trapezoids 2.5 + 10 + 10 + 2.5... -> (0+10)/2*0.5 + 10*0.5*2 + (10+0)/2*0.5
    target = 2.5 + 10.0 + 2.5
    # The car follows the same shape but keeps 10 m/s 0.5 s longer: 5 m more before it stops.
    av = np.where((tt >= 1.5) & (tt <= 3.0), 10.0, 0.0)
    errors = stop_position_errors(tt, tv, tt, av)
    assert len(errors) == 1
    assert errors[0] == pytest.approx((2.5 + 15.0 + 2.5) - target)
    # A car that never stops before the data ends is measured to the end.
    never = stop_position_errors(tt, tv, tt, np.where(tt >= 1.5, 10.0, 0.0))
    assert never[0] == pytest.approx(2.5 + 10.0 * 4.5 - target)


def test_a_run_out_of_the_previous_leg_is_not_the_next_legs_stop():
    """A target stop of one sample (3.5 s) that the car, one sample behind, rolls through: at the next leg's
    start it still runs out the previous one and stands still at 4 s, 2.5 m into the leg. That standstill is
    not where it stopped for the next leg (20 m of target); it stops at 6.5 s (the UDDS's 2188.9 m
    "error" of a tuned twin in session 5 was such a run-out taken as the stop)."""
    tt = np.arange(0, 10.01, 0.5)
    tv = np.zeros_like(tt)
    tv[(tt >= 1.0) & (tt <= 3.0)] = 10.0
    tv[(tt >= 4.0) & (tt <= 5.5)] = 10.0
    av = np.concatenate(([0.0], tv[:-1]))  # the car: the target one sample (0.5 s) later
    # leg 1 [0.5, 3.5]: target 2.5 + 20 + 2.5 = 25 m; the car has not stopped at the next go: 2.5 + 20 m
    # leg 2 [3.5, 6.0]: target 2.5 + 15 + 2.5 = 20 m; the car from 3.5 s to its stop at 6.5 s: 2.5 + 2.5 + 15 + 2.5
    assert stop_position_errors(tt, tv, tt, av) == [pytest.approx(-2.5), pytest.approx(2.5)]
    # a car that falls short and stays there is measured where it stays (to the next leg or the data's end)
    short = av.copy()
    short[tt >= 5.0] = 0.0
    assert stop_position_errors(tt, tv, tt, short)[1] == pytest.approx(2.5 + 2.5 + 2.5 - 20.0)


def test_stop_errors_restart_at_every_leg():
    tt = np.arange(0, 10.01, 1.0)
    tv = np.array([0, 5, 5, 0, 0, 0, 5, 5, 0, 0, 0], dtype=float)
    errors = stop_position_errors(tt, tv, tt, tv)
    assert errors == [pytest.approx(0.0), pytest.approx(0.0)]


def test_fault_reactions_by_hand():
    thr_t = np.arange(0, 3.001, 0.01)
    thr = np.where(thr_t < 1.23, 30.0, 0.0)
    st_t = np.arange(0, 3.001, 0.02)
    state = np.where(st_t < 1.5, 2, 3)
    reactions = fault_reactions([1.0, 2.5], thr_t, thr, st_t, state)
    assert reactions[0] == FaultReaction(1.0, pytest.approx(0.23), pytest.approx(0.5))
    assert reactions[1] == FaultReaction(2.5, 0.0, 0.0)
    never = fault_reactions([1.0], thr_t, np.full(len(thr_t), 5.0), st_t, np.full(len(st_t), 2))
    assert never == [FaultReaction(1.0, None, None)]


def test_real_time_factor():
    assert real_time_factor(1369.0, 4.0) == pytest.approx(342.25)
    assert real_time_factor(1.0, 0.0) == math.inf


def test_recorder_on_the_network_and_summary():
    profile = SpeedProfile([0, 1, 6, 10, 14, 16], [0, 0, 5, 5, 0, 0])
    recorder = TraceRecorder()
    net = SimNetwork({"vehicle": SimVehicle(gear_changes=[(0, "N")]), "planner": SimPlanner(profile)},
                     taps=[recorder])
    net.run(16.0)
    trace = recorder.trace()
    assert len(trace.target_t) == 801 and len(trace.speed_t) == 1601
    assert trace.target_speed.max() == pytest.approx(5.0)
    assert np.all(trace.speed == 0.0)  # neutral, no bridge: the car stays put
    summary = summarize(trace, fault_times=[3.0], wall_seconds=0.5)
    assert summary["speed_max_error_mps"] == pytest.approx(5.0)
    assert summary["band_violations"] == 1
    assert summary["overlap_cycles"] == 0 and summary["pedal_switches_per_min"] == 0.0
    assert summary["fault_reactions"] == [{"fault_time": 3.0, "to_throttle_zero": None, "to_safe_state": None}]
    assert summary["real_time_factor"] == pytest.approx(32.0)
    assert summary["stop_errors_m"] == [pytest.approx(-profile.position(16), abs=0.1)]


def test_recorder_decodes_like_the_codec():
    from dbw_bridge.codec import DbcCodec

    from paths import REFERENCE_CONFIG, REFERENCE_DBC

    from dbw_bridge.config import load_config

    codec = DbcCodec.from_file(REFERENCE_DBC)
    recorder = TraceRecorder(load_config(REFERENCE_CONFIG))
    rows = [(1.5, -2.25, 12.34, 1, 1), (0.0, 0.0, 655.35, 0, 0), (33.3, -32.768, 0.01, 1, 0)]
    for k, (speed, accel, stop, engage, direction) in enumerate(rows):
        data = codec.encode("LON_TARGET", {"TARGET_SPEED": speed, "TARGET_ACCEL": accel, "STOP_DISTANCE": stop,
                                           "ENGAGE_REQUEST": engage, "TARGET_DIRECTION": direction,
                                           "COUNTER": k, "CHECKSUM": 0})
        recorder.feed(0x300, data, k * 0.02)
    recorder.feed(0x300, b"\x00", 1.0)  # too short: ignored
    recorder.feed(0x555, bytes(8), 1.0)  # not a source
    trace = recorder.trace()
    assert trace.target_t.tolist() == [0.0, 0.02, 0.04]
    assert trace.target_speed.tolist() == pytest.approx([-1.5, 0.0, 33.3])
    assert trace.target_accel.tolist() == pytest.approx([-2.25, 0.0, -32.768])
    assert trace.stop_distance.tolist() == pytest.approx([12.34, 655.35, 0.01])
    assert trace.engage_request.tolist() == [1, 0, 1]
    assert len(trace.speed_t) == 0 and len(trace.speed) == 0
