"""The tracking monitor: does the car do what it is told?

While ENGAGED, the measured acceleration (the derivative of the reported
speed, the plausibility-checked input) is judged against what the car was
told, in two ways, each averaged over ``tracking_time``; either is a tracking
fault (FAULT_FLAGS bit 13, SAFE_STOP):

- **against the command** (``tracking_margin``): the acceleration the
  controller commanded, slope compensation removed (``accel_cmd - g*sin(pitch)``:
  what the car should do along the road). Actuators lag, so the command it is
  compared with is the larger of the command and a first-order lag of it
  (``tracking_lag``): the car may still be doing what it was told a moment
  ago. At standstill the car cannot decelerate, so a braking command counts
  as 0. The margin is wide: it covers the calibration table's error (a heavy
  car, a headwind) as well as the lag.
- **with the throttle released** (``coast_margin``): a car whose throttle
  command is 0 is pushed by nothing but gravity; brake and drag only slow it.
  So its acceleration plus ``g*sin(pitch)`` (what the pedals produce, the
  specific force) cannot exceed what the throttle was last asked for, decaying
  with ``tracking_lag`` as the actuator releases. This does not depend on the
  calibration table, so the margin is narrow: a stuck throttle that the speed
  loop answers with throttle 0 and braking is seen in a fraction of a second,
  while the car still gains speed. Without a usable pitch the steepest
  downhill the supervisor accepts (``max_pitch``) is assumed. Below
  ``coast_check_speed`` an automatic gearbox's idle creep moves the car with
  released pedals, so the check starts above it.

Only the hazardous direction is watched: the car accelerating more (or
decelerating less) than commanded, i.e. a stuck or runaway throttle, a brake
that does not brake, or a slope compensation fed a wrong pitch. Decelerating
more than commanded (a climb, a heavy trailer, a curb) is not a hazard and
not flagged.

The averages are leaky integrators; their gain per cycle is bounded by 1 (a
cycle longer than the time constant takes the new value, it cannot overshoot).
"""

from __future__ import annotations

import math

from dbw_bridge.physics import GRAVITY


class TrackingMonitor:
    """Measured against commanded acceleration, one ENGAGED cycle at a time."""

    __slots__ = ("_coast_margin", "_coast_speed", "_commanded", "_downhill", "_drive", "_drive_lagged", "_lag_rate",
                 "_lagged", "_margin", "_rate", "_released", "_standstill", "_v", "coast_error", "error")

    def __init__(self, margin: float, time: float, lag: float, standstill_speed: float,
                 coast_margin: float = 0.5, coast_speed: float = 3.0, max_pitch_deg: float = 15.0) -> None:
        self._margin = margin
        self._rate = 1.0 / time
        self._lag_rate = 1.0 / lag
        self._standstill = standstill_speed
        self._coast_margin = coast_margin
        self._coast_speed = coast_speed
        #: the slope term assumed without a usable pitch: the steepest downhill the supervisor accepts
        self._downhill = -GRAVITY * math.sin(math.radians(max_pitch_deg))
        self.reset()

    def reset(self) -> None:
        """Not engaged: nothing commanded, nothing to compare."""
        self._commanded: float | None = None
        self._lagged = 0.0
        self._drive = 0.0
        self._drive_lagged = 0.0
        self._released = False
        self._v: float | None = None
        self.error = 0.0
        self.coast_error = 0.0

    def command(self, accel: float, drive: float | None = None) -> None:
        """What the car was told this cycle (judged from the next cycle on).

        ``accel``: the commanded acceleration along the road [m/s^2]; ``drive``: the acceleration the
        throttle was asked to produce, slope compensation included [m/s^2], None with the throttle
        command at 0 (released).
        """
        if not -1e3 < accel < 1e3:  # NaN or absurd: judge against "no acceleration"
            accel = 0.0
        released = drive is None
        if released or not 0.0 < drive < 1e3:  # type: ignore[operator]  (NaN, absurd or braking: no push)
            drive = 0.0
        if self._commanded is None:
            self._lagged = accel
            self._drive_lagged = drive  # type: ignore[assignment]
        self._commanded = accel
        self._drive = drive  # type: ignore[assignment]
        self._released = released

    def update(self, dt: float, speed: float | None, slope: float | None = None) -> bool:
        """One cycle; True on a tracking fault.

        ``speed``: the speed input as it comes [m/s]: the magnitude for an unsigned speed, along the gear
        for a signed one (negative rolling against it; docs/safety.md "Limits"); None: not usable.
        ``slope``: ``g*sin(pitch)`` in the direction of travel [m/s^2] (what gravity takes from the car;
        None: no usable pitch).
        """
        commanded = self._commanded
        if commanded is None or speed is None:
            self._v = None
            return False
        lag_gain = dt * self._lag_rate
        if lag_gain > 1.0:
            lag_gain = 1.0
        lagged = self._lagged + (commanded - self._lagged) * lag_gain
        self._lagged = lagged
        drive_lagged = self._drive_lagged + (self._drive - self._drive_lagged) * lag_gain
        self._drive_lagged = drive_lagged
        expected = commanded if commanded > lagged else lagged
        if expected < 0.0 and speed <= self._standstill:
            expected = 0.0
        last = self._v
        self._v = speed
        if last is None:
            return False
        # error' = (measured - expected - error) / tracking_time, one cycle of it (at most all of it)
        change = speed - last
        gain = dt * self._rate
        if gain > 1.0:
            gain = 1.0
            change /= dt  # the rate, per second
        else:
            change *= self._rate
        self.error += change - (expected + self.error) * gain
        tripped = self.error > self._margin
        if self._released and speed > self._coast_speed:
            if slope is None or not -GRAVITY <= slope <= GRAVITY:  # no usable pitch (or NaN)
                slope = self._downhill
            # what the pedals produce (acceleration + slope) beyond what the throttle was last asked for
            self.coast_error += change + (slope - drive_lagged - self.coast_error) * gain
            if self.coast_error > self._coast_margin:
                tripped = True
        else:
            self.coast_error = 0.0
        return tripped
