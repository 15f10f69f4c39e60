"""PID controllers with Apollo's semantics: plain, back-calculation and conditional integration.

All three take ``dt`` on every call (no clock), keep the last P, I and D terms
for logging (``p``, ``i``, ``d``) and share ``reset()``, ``reset_integral()``
and ``set_integrator_hold()``. ``set_conf()`` swaps gains and limits while
keeping the state, which is how the longitudinal controller schedules gains:
the integral is stored with ``ki`` already applied, so a gain change does not
make the output jump.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dbw_bridge.params import check_ranges, param


@dataclass(frozen=True, slots=True)
class PidConf:
    """Gains and limits of one PID controller (Apollo's ``PidConf`` field names)."""

    kp: float = param(0.0, "[out/in]", "proportional gain", minimum=0.0)
    ki: float = param(0.0, "[out/(in*s)]", "integral gain (applied before integrating)", minimum=0.0)
    kd: float = param(0.0, "[out*s/in]", "derivative gain", minimum=0.0)
    kaw: float = param(0.0, "[-]", "back-calculation anti-windup gain (PIDBC only)", minimum=0.0)
    integrator_enable: bool = param(True, "[-]", "integrate at all; false keeps the integral at 0")
    integrator_saturation_level: float = param(
        math.inf, "[out]", "integral clamped to +/- this (PID only)", minimum=0.0)
    output_saturation_level: float = param(
        math.inf, "[out]", "output clamped to +/- this (PIDBC and PIDIC only)", minimum=0.0)

    def __post_init__(self) -> None:
        check_ranges(self)


class PID:
    """Apollo's ``PIDController``: integrator clamp and hold, output not clamped.

    ``control(error, dt)``:

    - ``dt <= 0``: return the previous output, change nothing.
    - derivative ``(error - previous_error) / dt``; 0 on the first call after
      construction or :meth:`reset`.
    - integrator enabled and not held: ``integral += ki * error * dt``, then
      clamped to +/- ``integrator_saturation_level`` with
      ``integrator_saturation_status`` +1 / -1 / 0. Held: unchanged.
      Disabled: 0.
    - output ``kp * error + integral + kd * derivative``.
    """

    __slots__ = ("kp", "ki", "kd", "kaw", "integrator_enable", "integrator_limit",
                 "output_limit", "integral", "previous_error", "previous_output",
                 "first_hit", "integrator_hold", "integrator_saturation_status",
                 "output_saturation_status", "p", "i", "d")

    def __init__(self, conf: PidConf) -> None:
        self.set_conf(conf)
        self.integrator_hold = False
        self.reset()

    def set_conf(self, conf: PidConf) -> None:
        """Take gains and limits from ``conf``, keeping integral and history."""
        self.kp = conf.kp
        self.ki = conf.ki
        self.kd = conf.kd
        self.kaw = conf.kaw
        self.integrator_enable = conf.integrator_enable
        self.integrator_limit = conf.integrator_saturation_level
        self.output_limit = conf.output_saturation_level

    def reset(self) -> None:
        """Forget everything: integral, previous error and output, saturation status."""
        self.integral = 0.0
        self.previous_error = 0.0
        self.previous_output = 0.0
        self.first_hit = True
        self.integrator_saturation_status = 0
        self.output_saturation_status = 0
        self.p = self.i = self.d = 0.0

    def reset_integral(self) -> None:
        """Zero the integral only (e.g. at a full stop), keeping the derivative history."""
        self.integral = 0.0
        self.integrator_saturation_status = 0

    def set_integrator_hold(self, hold: bool) -> None:
        """Freeze (``True``) or release the integral at its current value."""
        self.integrator_hold = hold

    def _derivative(self, error: float, dt: float) -> float:
        if self.first_hit:
            self.first_hit = False
            return 0.0
        return (error - self.previous_error) / dt

    def control(self, error: float, dt: float) -> float:
        """One step: the control value for ``error`` after ``dt`` seconds."""
        if dt <= 0.0:
            return self.previous_output
        diff = self._derivative(error, dt)
        if not self.integrator_enable:
            self.integral = 0.0
        elif not self.integrator_hold:
            integral = self.integral + self.ki * error * dt
            limit = self.integrator_limit
            if integral > limit:
                integral = limit
                self.integrator_saturation_status = 1
            elif integral < -limit:
                integral = -limit
                self.integrator_saturation_status = -1
            else:
                self.integrator_saturation_status = 0
            self.integral = integral
        self.previous_error = error
        self.p = self.kp * error
        self.i = self.integral
        self.d = self.kd * diff
        output = self.p + self.i + self.d
        self.previous_output = output
        return output


class PIDBC(PID):
    """PID with back-calculation anti-windup; output clamped to +/- ``output_saturation_level``.

    ``control(error, dt)``, as Apollo's ``PIDBCController`` except for ``ki``:

    - ``dt <= 0``: previous output, nothing changes. Derivative as :class:`PID`.
    - integrator enabled and not held: the candidate output
      ``u = kp*e + integral + ki*e*dt + kd*derivative`` is clamped to the output
      limits; ``aw = clamp(u) - u`` (0 unless saturated) and
      ``integral += ki*e*dt + kaw*aw``. ``output_saturation_status`` is +1 when
      ``u`` is above the upper limit (``aw < -1e-6``), -1 below the lower one,
      else 0. The integral is not clamped to ``integrator_saturation_level``:
      back-calculation is the anti-windup.
    - output ``clamp(kp*e + integral + kd*derivative)``.

    Apollo adds ``error * dt`` (without ``ki``) to the integral while computing
    ``u`` with ``ki``; here ``ki`` is applied in both places so the integral
    holds the same quantity as in :class:`PID`.
    """

    __slots__ = ()

    def control(self, error: float, dt: float) -> float:
        """One step with back-calculation anti-windup."""
        if dt <= 0.0:
            return self.previous_output
        diff = self._derivative(error, dt)
        limit = self.output_limit
        if not self.integrator_enable:
            self.integral = 0.0
        elif not self.integrator_hold:
            increment = self.ki * error * dt
            u = self.kp * error + self.integral + increment + self.kd * diff
            aw = min(max(u, -limit), limit) - u
            if aw > 1e-6:
                self.output_saturation_status = -1
            elif aw < -1e-6:
                self.output_saturation_status = 1
            else:
                self.output_saturation_status = 0
            self.integral += increment + self.kaw * aw
        self.previous_error = error
        self.p = self.kp * error
        self.i = self.integral
        self.d = self.kd * diff
        output = min(max(self.p + self.i + self.d, -limit), limit)
        self.previous_output = output
        return output


class PIDIC(PID):
    """PID with conditional integration; output clamped to +/- ``output_saturation_level``.

    ``control(error, dt)``, as Apollo's ``PIDICController``:

    - ``dt <= 0``: previous output, nothing changes. Derivative as :class:`PID`.
    - integrator enabled and not held: with the candidate output
      ``u = kp*e + integral + ki*e*dt + kd*derivative``, the integral is frozen
      when ``u`` is beyond a limit (strictly) and the error pushes the same way
      (``e * u > 0``); otherwise ``integral += ki*e*dt``. Not clamped to
      ``integrator_saturation_level``.
    - ``output_saturation_status`` is +1 when the unclamped output is at or
      above the upper limit, -1 at or below the lower one, else 0.
    - output ``clamp(kp*e + integral + kd*derivative)``.
    """

    __slots__ = ()

    def control(self, error: float, dt: float) -> float:
        """One step with conditional integration."""
        if dt <= 0.0:
            return self.previous_output
        diff = self._derivative(error, dt)
        limit = self.output_limit
        if not self.integrator_enable:
            self.integral = 0.0
        elif not self.integrator_hold:
            increment = self.ki * error * dt
            u = self.kp * error + self.integral + increment + self.kd * diff
            if not (error * u > 0.0 and (u > limit or u < -limit)):
                self.integral += increment
        self.previous_error = error
        self.p = self.kp * error
        self.i = self.integral
        self.d = self.kd * diff
        raw = self.p + self.i + self.d
        if raw >= limit:
            self.output_saturation_status = 1
        elif raw <= -limit:
            self.output_saturation_status = -1
        else:
            self.output_saturation_status = 0
        output = min(max(raw, -limit), limit)
        self.previous_output = output
        return output
