"""Closed loop around a point-mass car, on simulated time (no sleeps).

The plant is deliberately not the controller's model: the throttle delivers
10 % less and the brake 10 % more than the calibration table says, the pedals
lag by a first-order actuator (0.15 s), and drag only acts while moving.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import pytest

from dbw_bridge.control.calibration import CalibrationTable
from dbw_bridge.control.conf import LonControllerConf
from dbw_bridge.control.longitudinal import GRAVITY, LonController, LonMode
from dbw_bridge.control.types import LonCommand, LonState, LonTarget, ProfileTarget

DT = 0.01
THROTTLE_ACCEL = 3.0  # [m/s^2] at 100 % throttle (nominal)
BRAKE_DECEL = 8.0  # [m/s^2] at 100 % brake (nominal)


def drag(speed: float) -> float:
    """Rolling resistance plus aerodynamic drag [m/s^2], a magnitude."""
    return 0.10 + 0.0003 * speed * speed


def nominal_table() -> CalibrationTable:
    """The table a calibration run on flat ground would give for the nominal car."""
    points = []
    for v in (0.0, 2.0, 5.0, 10.0, 15.0, 20.0, 30.0, 40.0):
        for c in range(-100, 101, 10):
            pedal = THROTTLE_ACCEL * c / 100 if c >= 0 else BRAKE_DECEL * c / 100
            points.append((v, pedal - drag(v), float(c)))
    return CalibrationTable.from_points(points)


@dataclass
class PointMass:
    """Longitudinal point mass on a constant grade (rise over run, uphill positive)."""

    grade: float = 0.0
    throttle_gain: float = 0.9
    brake_gain: float = 1.1
    lag: float = 0.15
    v: float = 0.0
    x: float = 0.0
    a: float = 0.0
    throttle: float = 0.0
    brake: float = 0.0

    @property
    def pitch(self) -> float:
        return math.atan(self.grade)

    def step(self, command: LonCommand, dt: float) -> None:
        k = 1.0 - math.exp(-dt / self.lag)
        self.throttle += (command.throttle_pct - self.throttle) * k
        self.brake += (command.brake_pct - self.brake) * k
        drive = THROTTLE_ACCEL * self.throttle / 100 * self.throttle_gain - GRAVITY * math.sin(self.pitch)
        resist = BRAKE_DECEL * self.brake / 100 * self.brake_gain + drag(abs(self.v))
        if self.v == 0.0:
            a = 0.0 if abs(drive) <= resist else drive - math.copysign(resist, drive)
        else:
            a = drive - math.copysign(resist, self.v)
        v = self.v + a * dt
        if self.v != 0.0 and v * self.v < 0.0:
            v = 0.0  # resistances stop the car, they do not reverse it
        self.x += 0.5 * (self.v + v) * dt
        self.a = a
        self.v = v

    def state(self) -> LonState:
        return LonState(self.v, pitch_rad=self.pitch, accel_mps2=self.a)


@dataclass
class StopProfile:
    """A planner's stop: constant deceleration from ``v0`` at ``t0``, stop point ``stop_x``."""

    t0: float
    v0: float
    decel: float
    stop_x: float
    car_x: float = 0.0

    def at(self, t: float) -> LonTarget:
        v = self.v0 - self.decel * (t - self.t0)
        if v <= 0.0:
            return LonTarget(0.0, 0.0, self.stop_x - self.car_x)
        return LonTarget(v, -self.decel, self.stop_x - self.car_x)


@dataclass
class Trace:
    t: list[float] = field(default_factory=list)
    v: list[float] = field(default_factory=list)
    x: list[float] = field(default_factory=list)
    commands: list[LonCommand] = field(default_factory=list)
    modes: list[LonMode] = field(default_factory=list)

    def window(self, t0: float, t1: float) -> range:
        return range(round(t0 / DT), round(t1 / DT))

    def throttle_brake_switches(self, t0: float, t1: float, within: float = 1.0) -> int:
        """Changes from one pedal to the other with less than ``within`` seconds of coasting."""
        count, last_pedal, last_time = 0, 0, -math.inf
        for i in self.window(t0, t1):
            c = self.commands[i]
            pedal = 1 if c.throttle_pct > 0 else (-1 if c.brake_pct > 0 else 0)
            if pedal:
                if last_pedal and pedal != last_pedal and self.t[i] - last_time < within:
                    count += 1
                last_pedal, last_time = pedal, self.t[i]
        return count


def run(ctl: LonController, car: PointMass, target_at, duration: float) -> Trace:
    trace = Trace()
    t = 0.0
    ctl.engage(car.a)
    for _ in range(round(duration / DT)):
        target = target_at(t, car)
        cmd = ctl.compute(car.state(), target, DT)
        assert cmd.throttle_pct == 0.0 or cmd.brake_pct == 0.0
        assert 0.0 <= cmd.throttle_pct <= 100.0 and 0.0 <= cmd.brake_pct <= 100.0
        trace.t.append(t)
        trace.v.append(car.v)
        trace.x.append(car.x)
        trace.commands.append(cmd)
        trace.modes.append(ctl.mode)
        car.step(cmd, DT)
        t += DT
    return trace


STEP_AT, STOP_AT, END = 2.0, 25.0, 40.0


def step_and_stop(grade: float = 0.0, **conf: object) -> tuple[Trace, StopProfile]:
    ctl = LonController(LonControllerConf(**conf), nominal_table())
    car = PointMass(grade=grade, brake=30.0)  # parked on the brake before engagement
    stop = StopProfile(STOP_AT, 10.0, 1.5, math.nan)

    def target_at(t: float, car: PointMass) -> LonTarget | ProfileTarget:
        if t < STEP_AT:
            return LonTarget(0.0)
        if t < STOP_AT:
            return LonTarget(10.0)
        if math.isnan(stop.stop_x):  # the planner fixes the stop point 10^2 / (2 * 1.5) m ahead
            stop.stop_x = car.x + 10.0**2 / (2 * 1.5)
        stop.car_x = car.x
        return ProfileTarget(stop, t)

    return run(ctl, car, target_at, END), stop


def step_metrics(trace: Trace) -> dict[str, float]:
    window = trace.window(STEP_AT, STOP_AT)
    outside = [trace.t[i] for i in window if abs(trace.v[i] - 10.0) > 0.3]
    late = trace.window(STOP_AT - 5.0, STOP_AT)
    return {
        "settling_time": (outside[-1] if outside else STEP_AT) - STEP_AT,
        "overshoot": max(trace.v[i] for i in window) - 10.0,
        "steady_state_error": sum(abs(trace.v[i] - 10.0) for i in late) / len(late),
    }


def test_step_to_10_mps_and_stop_at_the_stop_point() -> None:
    trace, stop = step_and_stop()
    m = step_metrics(trace)
    # Settling into +/-3 %: above 3 m/s the speed loop asks at most kp 1.0 * input limit 1.5 =
    # 1.5 m/s^2, so the ramp alone takes about 6.5 s; 9 s leaves room for the jerk-limited
    # start, the brake release and the lag, not for an oscillating loop.
    assert m["settling_time"] < 9.0
    # Apollo's high-speed PI (kp 1.0, ki 0.3: damping 0.9) integrates on the approach and the
    # station loop adds up to 0.2 * leash 0.5 = 0.1 m/s: a few per cent of overshoot, no more.
    assert m["overshoot"] < 0.4
    # in the 5 s before the stop the integrator has removed the 10 % throttle mismatch
    assert m["steady_state_error"] < 0.05
    # the stop: within 0.5 m of the planner's stop point (Apollo's max_path_remain is 0.3 m)
    assert trace.x[-1] == pytest.approx(stop.stop_x, abs=0.5)
    held = trace.window(END - 5.0, END)
    assert all(trace.v[i] == 0.0 for i in held)
    assert all(trace.modes[i] == LonMode.STANDSTILL for i in held)
    assert all(trace.commands[i].throttle_pct == 0.0 for i in held)  # no creeping
    assert all(trace.commands[i].brake_pct == 30.0 for i in held)
    # no pedal chatter while cruising (the launch itself goes from the hold brake to throttle)
    assert trace.throttle_brake_switches(STEP_AT + 1.0, STOP_AT) == 0


def test_hill_cruise_slope_compensation_and_no_rollback() -> None:
    grade = 0.08  # 8 %: g * sin(pitch) = 0.78 m/s^2, beyond the speed integrator's 0.3 clamp
    with_slope, _ = step_and_stop(grade=grade)
    without, _ = step_and_stop(grade=grade, enable_slope_offset=False)
    on = step_metrics(with_slope)
    off = step_metrics(without)
    assert on["steady_state_error"] < 0.05
    # without compensation the P term must carry what the integrator cannot: a lasting error
    assert off["steady_state_error"] > 0.2
    # standing on the hill, launching and stopping again: never rolls back
    assert min(with_slope.v) >= 0.0
    held = with_slope.window(END - 5.0, END)
    assert all(with_slope.v[i] == 0.0 for i in held)


def cruise_at_low_speed(band: bool) -> Trace:
    conf = LonControllerConf(enable_pedal_switch_band=band, throttle_deadzone=10.0, brake_deadzone=10.0)
    ctl = LonController(conf, nominal_table())
    car = PointMass(v=2.0, throttle_gain=1.0, brake_gain=1.0)
    return run(ctl, car, lambda t, car: LonTarget(2.0), 30.0)


def test_no_pedal_chatter_at_steady_speed_apollo_issue_15247() -> None:
    # Holding 2 m/s needs about 3 % throttle; with Apollo's 10 % minimum actions and its sign
    # rule the car alternates between throttle and brake. The band coasts instead.
    apollo = cruise_at_low_speed(band=False)
    ours = cruise_at_low_speed(band=True)
    assert apollo.throttle_brake_switches(5.0, 30.0) > 10
    assert ours.throttle_brake_switches(5.0, 30.0) == 0
    late = ours.window(10.0, 30.0)
    assert max(abs(ours.v[i] - 2.0) for i in late) < 0.25
