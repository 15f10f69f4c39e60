"""The longitudinal controller: target and chassis state -> acceleration -> throttle and brake.

The structure is Apollo's ``LonController``: a station PID feeding a speed
PID, plus the target's (preview) acceleration as feed-forward, plus slope
compensation, then a calibration-table lookup. On top of it, each switchable
in :class:`~dbw_bridge.control.conf.LonControllerConf`:

- a pedal switching band around the coasting acceleration, with hysteresis
  and a minimum dwell time, so small corrections coast instead of chattering
  between throttle and brake (Apollo issue 15247);
- acceleration and jerk limits before the lookup, seeded at engagement from
  the measured acceleration (bumpless start);
- integrators held while the command is clipped (a limit or the table's
  range), in the direction that would wind them up;
- a standstill brake hold without creeping, a smooth brake release on launch,
  and a hill start that begins from the hill-holding command (no rollback);
- a station reference kept within ``station_reference_leash`` of the car, as a
  planner's replan would, so a lag is not paid back with an overshoot later;
- opt-in delay compensation (``feedforward_lead_time``, off by default): the
  feed-forward leads by that time, extrapolated by its own low-passed rate of
  change, from past targets only.

The core is pure: no clock, no I/O. Time advances only through ``dt``.
Modes are decided by the pure functions :func:`lon_mode_transition`,
:func:`full_stop_transition` and :func:`pedal_transition`.

Non-finite inputs never raise: :meth:`LonController.compute` returns the safe
command (throttle 0, brake ``safe_brake_pct``, acceleration
``safe_acceleration``) with ``debug.input_fault`` naming the input, and
resets so that the next good step starts bumpless.
"""

from __future__ import annotations

import dataclasses
import math
from enum import IntEnum

from dbw_bridge.control.calibration import CalibrationTable
from dbw_bridge.control.conf import LonControllerConf
from dbw_bridge.control.filters import DigitalFilter, lpf_coefficients
from dbw_bridge.control.pid import PID
from dbw_bridge.physics import GRAVITY
from dbw_bridge.control.types import (Direction, Gear, LonCommand, LonDebug, LonState,
                                      LonTarget, ProfileTarget)

#: A :class:`LonDebug` without ``__init__``: :meth:`LonController.compute` sets each of its fields by name.
_new_debug = object.__new__


class LonMode(IntEnum):
    """What the controller is doing with the car."""

    DRIVE = 0
    """Closed-loop tracking (including a full stop approach)."""
    STANDSTILL = 1
    """Target stopped and car stopped: brake held at ``standstill_brake_pct``."""
    LAUNCH = 2
    """Leaving standstill: the hold brake is being released."""


class PedalMode(IntEnum):
    """Which pedal is in use."""

    BRAKE = -1
    COAST = 0
    THROTTLE = 1


# The enum members compute reads, as module globals: an enum member looked up on its class costs several times a
# global (tools/bench_tricks, "enum member"); compute makes some 25 lookups, and this saves a sixth of its time.
_DRIVE = LonMode.DRIVE
_STANDSTILL = LonMode.STANDSTILL
_LAUNCH = LonMode.LAUNCH
_BRAKE = PedalMode.BRAKE
_COAST = PedalMode.COAST
_THROTTLE = PedalMode.THROTTLE
_PARK = Gear.PARK
_INVALID = Gear.INVALID
_NEUTRAL = Gear.NEUTRAL
_GEAR_REVERSE = Gear.REVERSE
_DIRECTION_REVERSE = Direction.REVERSE


def lon_mode_transition(mode: LonMode, *, target_stopped: bool, vehicle_stopped: bool,
                        launch_done: bool) -> LonMode:
    """The next controller mode.

    - DRIVE -> STANDSTILL once the target is stopped and the car stands still.
    - STANDSTILL stays while the target is stopped, else -> LAUNCH.
    - LAUNCH -> DRIVE once the hold brake is released (``launch_done``);
      back to STANDSTILL (or DRIVE if rolling) when the target stops again.
    """
    if mode == _DRIVE:
        return _STANDSTILL if (target_stopped and vehicle_stopped) else _DRIVE
    if mode == _STANDSTILL:
        return _STANDSTILL if target_stopped else _LAUNCH
    if target_stopped:
        return _STANDSTILL if vehicle_stopped else _DRIVE
    return _DRIVE if launch_done else _LAUNCH


def full_stop_transition(previous_full_stop: bool, path_remain: float, target_speed: float,
                         conf: LonControllerConf) -> bool:
    """Apollo's full stop decision, with its hysteresis.

    A full stop when the stop point is closer than ``max_path_remain_when_stopped``
    (plus ``full_stop_path_remain_gain`` if already in a full stop) and the target
    speed is at most ``max_abs_speed_when_stopped``.
    """
    threshold = conf.max_path_remain_when_stopped
    if previous_full_stop:
        threshold += conf.full_stop_path_remain_gain
    return path_remain < threshold and target_speed <= conf.max_abs_speed_when_stopped


def pedal_transition(mode: PedalMode, accel: float, coast: float, time_in_mode: float,
                     conf: LonControllerConf) -> PedalMode:
    """The pedal to use for acceleration command ``accel`` given the coasting acceleration.

    With ``enable_pedal_switch_band``: throttle above ``coast + band``, brake
    below ``coast - band``, coast in between; an engaged pedal stays until the
    command is ``hysteresis`` back inside the band; a change waits until the
    current mode has lasted ``pedal_min_dwell_time``, except a switch to brake
    for a command more than ``pedal_dwell_bypass_margin`` below the band.
    Without it, Apollo's rule: throttle for ``accel >= 0``, else brake.
    """
    if not conf.enable_pedal_switch_band:
        return _THROTTLE if accel >= 0.0 else _BRAKE
    band = conf.pedal_switch_band
    upper = coast + band
    lower = coast - band
    if accel > upper:
        want = _THROTTLE
        if mode == _THROTTLE:
            return mode
    elif accel < lower:
        want = _BRAKE
        if mode == _BRAKE:
            return mode
    elif mode == _THROTTLE and accel >= upper - conf.pedal_switch_hysteresis:
        return mode
    elif mode == _BRAKE and accel <= lower + conf.pedal_switch_hysteresis:
        return mode
    else:
        want = _COAST
    if want == mode or time_in_mode >= conf.pedal_min_dwell_time:
        return want
    if accel < lower - conf.pedal_dwell_bypass_margin:
        return _BRAKE
    return mode


class LonController:
    """Longitudinal controller: ``compute(state, target, dt) -> LonCommand``.

    Call :meth:`engage` (or :meth:`reset`) when control is handed to it; the
    first step after that starts from the measured acceleration. ``dt`` is the
    time since the previous call [s].
    """

    def __init__(self, conf: LonControllerConf, table: CalibrationTable) -> None:
        self.conf = conf
        self.table = table
        table.check_coverage(conf.vehicle_max_speed)
        num, den = lpf_coefficients(conf.ts, conf.pitch_filter_cutoff_hz)
        self._pitch_filter = DigitalFilter(num, den)
        self._station_pid = PID(conf.station_pid_conf)
        self._speed_pid = PID(conf.low_speed_pid_conf)
        self._preview_time = conf.preview_time
        self._seed_accel: float | None = None
        self._last_command: LonCommand | None = None
        self.reset()

    # -- lifecycle ---------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget all state; the next :meth:`compute` starts afresh (bumpless)."""
        self._station_pid.reset()
        self._speed_pid.reset()
        self._schedule = ""
        self._engaged = False
        self._station_reference = 0.0
        self._station = 0.0
        self._previous_speed = 0.0
        self._previous_target_speed = 0.0
        self._previous_target_accel = 0.0
        self._previous_accel_cmd = 0.0
        self._full_stop = False
        self._mode = _DRIVE
        self._pedal = _COAST
        self._pedal_time = math.inf
        self._previous_brake = 0.0
        self._saturation = 0
        self._launch_done = False
        self._time = 0.0
        self._seed_accel = None
        self._lead_previous: float | None = None
        self._lead_rate = 0.0

    def engage(self, measured_accel_mps2: float | None = None) -> None:
        """Reset, and start the next command from ``measured_accel_mps2`` (else from the
        state's ``accel_mps2``, else from 0)."""
        self.reset()
        if measured_accel_mps2 is not None and math.isfinite(measured_accel_mps2):
            self._seed_accel = float(measured_accel_mps2)

    @property
    def mode(self) -> LonMode:
        """The current :class:`LonMode`."""
        return self._mode

    @property
    def time_since_engage(self) -> float:
        """Sum of the ``dt`` of the steps since engagement [s]."""
        return self._time

    # -- the step ----------------------------------------------------------------------------
    #
    # compute() runs the stages in order; each stage is a method that reads the controller's
    # state, updates only what it owns and returns its quantities. The floating-point
    # operations and their order are those of the one-method version, so the outputs are
    # byte for byte the same (tests/test_golden_outputs.py).

    def compute(self, state: LonState, target: LonTarget | ProfileTarget, dt: float) -> LonCommand:
        """One control step.

        :param state: chassis state (see :mod:`dbw_bridge.control.types` for signs).
        :param target: the target now, or a :class:`ProfileTarget` for a real preview.
        :param dt: time since the previous call [s]. Not positive: the previous
            command is repeated, nothing changes, ``debug.input_fault == "dt"``.
        :returns: the command; never NaN, throttle and brake in 0..100, never both > 0.
        """
        conf = self.conf
        if type(target) is ProfileTarget:
            cur = target.profile.at(target.t)
            profile_preview: LonTarget | None = target.profile.at(target.t + self._preview_time)
        else:
            cur, profile_preview = target, None  # type: ignore[assignment]
        refused = self._refusal(state, cur, profile_preview, dt)
        if refused is not None:
            return refused
        gear = state.gear
        reverse = cur.direction == _DIRECTION_REVERSE
        speed = state.speed_mps
        target_speed = cur.speed_mps if cur.speed_mps > 0.0 else 0.0
        target_accel = cur.accel_mps2
        direction_sign = -1.0 if reverse else 1.0

        (station_reference, station, station_error, preview_station_error, speed_error, preview_speed,
         preview_speed_error, preview_accel) = self._errors_and_preview(state, target_speed, target_accel,
                                                                        profile_preview, dt, direction_sign)
        if conf.feedforward_lead_time:
            preview_accel = self._lead(preview_accel, dt)
        schedule = self._schedule_gains(reverse, speed)
        saturation = self._saturation if conf.enable_pedal_saturation_hold else 0
        station_input, speed_offset = self._station_loop(station_error, preview_station_error, saturation, dt)
        speed_input, hold, closeloop = self._speed_loop(speed_error, preview_speed_error, speed_offset, saturation,
                                                        dt)
        if gear == _NEUTRAL:
            self._speed_pid.reset_integral()
            self._station_pid.reset_integral()
        pitch_filtered, slope, slope_used = self._slope(state.pitch_rad, direction_sign)
        accel_raw = closeloop + preview_accel + slope_used
        mode, full_stop, accel_stop = self._modes(cur, target_speed, target_accel, preview_speed, speed,
                                                  accel_raw)
        speed_lookup = preview_speed if conf.use_preview_speed_for_table else speed
        if mode == _STANDSTILL:
            station_reference = station
            accel_cmd, pedals = self._standstill(slope_used)
            acc_limit_active = jerk_limit_active = False
        else:
            accel_cmd, acc_limit_active, jerk_limit_active, saturation = self._limits(accel_stop, dt)
            pedals = self._pedals(accel_cmd, speed_lookup, mode, gear, saturation, dt)
        throttle, brake, coast, calibration_value, saturation = pedals
        self._commit(dt, saturation, mode, full_stop, brake, station, station_reference, speed, target_speed,
                     target_accel)

        speed_pid, station_pid = self._speed_pid, self._station_pid
        # Every field set by name on a bare instance: 2 us where keyword construction of the 38 fields costs 9 us
        # (tools/bench_tricks, "LonDebug"); tests/control/test_longitudinal.py checks that every field is set.
        debug = _new_debug(LonDebug)
        debug.station_reference = station_reference
        debug.current_station = station
        debug.station_error = station_error
        debug.preview_station_error = preview_station_error
        debug.station_error_limited = station_input
        debug.speed_reference = target_speed
        debug.current_speed = speed
        debug.speed_error = speed_error
        debug.preview_speed_reference = preview_speed
        debug.preview_speed_error = preview_speed_error
        debug.preview_acceleration_reference = preview_accel
        debug.speed_offset = speed_offset
        debug.speed_controller_input_limited = speed_input
        debug.speed_p = speed_pid.p
        debug.speed_i = speed_pid.i
        debug.speed_d = speed_pid.d
        debug.station_p = station_pid.p
        debug.station_i = station_pid.i
        debug.integrator_hold = hold
        debug.acceleration_cmd_closeloop = closeloop
        debug.pitch_filtered = pitch_filtered
        debug.slope_offset_compensation = slope
        debug.acceleration_cmd_raw = accel_raw
        debug.acceleration_cmd_limited = accel_cmd
        debug.acc_limit_active = acc_limit_active
        debug.jerk_limit_active = jerk_limit_active
        debug.is_full_stop = full_stop
        debug.is_standstill = mode == _STANDSTILL
        debug.is_launching = mode == _LAUNCH
        debug.path_remain = cur.stop_distance_m
        debug.speed_lookup = speed_lookup
        debug.acceleration_lookup = accel_cmd
        debug.coast_acceleration = coast
        debug.pedal_mode = int(self._pedal)
        debug.calibration_value = calibration_value
        debug.pedal_saturated = saturation
        debug.pid_scheduled = schedule
        debug.input_fault = ""
        command = LonCommand(accel_cmd, throttle, brake, debug)
        self._last_command = command
        return command

    def _refusal(self, state: LonState, cur: LonTarget, preview: LonTarget | None, dt: float) -> LonCommand | None:
        """The command for an input the controller must not act on (non-finite, bad ``dt``, park, an invalid or
        mismatched gear), or None when the step can go on."""
        conf = self.conf
        fault = _input_fault(state, cur, dt)
        if not fault and preview is not None:
            fault = _target_fault(preview, "preview")
        if fault:
            last = self._last_command
            if fault == "dt" and last is not None and dt <= 0.0:  # False for NaN
                return LonCommand(last.acceleration_cmd, last.throttle_pct, last.brake_pct,
                                  dataclasses.replace(last.debug, input_fault="dt"))
            return self._hold(fault, conf.safe_brake_pct, conf.safe_acceleration)
        gear = state.gear
        if gear == _PARK:
            return self._hold("gear_park", conf.standstill_brake_pct, conf.standstill_acceleration)
        if gear == _INVALID:
            return self._hold("gear_invalid", conf.safe_brake_pct, conf.safe_acceleration)
        reverse = cur.direction == _DIRECTION_REVERSE
        if gear != _NEUTRAL and reverse != (gear == _GEAR_REVERSE):
            return self._hold("gear_mismatch", conf.standstill_brake_pct, conf.standstill_acceleration)
        return None

    def _errors_and_preview(self, state: LonState, target_speed: float, target_accel: float,
                            profile_preview: LonTarget | None, dt: float,
                            direction_sign: float) -> tuple[float, float, float, float, float, float, float, float]:
        """Stage 1: stations (seeded at engagement), station and speed errors, and the preview point ->
        (station reference, station [m], station error, preview station error [m], speed error [m/s],
        preview speed, preview speed error [m/s], preview acceleration [m/s^2])."""
        conf = self.conf
        speed = state.speed_mps
        preview_time = self._preview_time
        if not self._engaged:
            self._engage_step(state, target_speed, target_accel, direction_sign)
            station_reference = station = 0.0
        else:
            self._time += dt
            station = self._station + 0.5 * (self._previous_speed + speed) * dt
            v0 = self._previous_target_speed
            advance = v0 * dt + 0.5 * self._previous_target_accel * dt * dt
            station_reference = self._station_reference + (advance if advance > 0.0 else 0.0)
        leash = conf.station_reference_leash
        if leash != math.inf:
            if station_reference > station + leash:
                station_reference = station + leash
            elif station_reference < station - leash:
                station_reference = station - leash
        station_error = station_reference - station
        speed_error = target_speed - speed

        if profile_preview is not None:
            preview_speed = profile_preview.speed_mps if profile_preview.speed_mps > 0.0 else 0.0
            preview_accel = profile_preview.accel_mps2
            preview_advance = 0.5 * (target_speed + preview_speed) * preview_time
        else:
            preview_speed = target_speed + target_accel * preview_time
            if preview_speed < 0.0:
                stop_time = -target_speed / target_accel
                preview_advance = 0.5 * target_speed * stop_time
                preview_speed = 0.0
                preview_accel = 0.0
            else:
                preview_advance = (target_speed + 0.5 * target_accel * preview_time) * preview_time
                preview_accel = target_accel
        return (station_reference, station, station_error, station_error + preview_advance, speed_error,
                preview_speed, preview_speed - speed, preview_accel)

    def _engage_step(self, state: LonState, target_speed: float, target_accel: float, direction_sign: float) -> None:
        """The first step after engagement: the pitch filter, the command to start from, the starting mode."""
        conf = self.conf
        pitch = state.pitch_rad
        self._engaged = True
        self._pitch_filter.reset(pitch)
        measured = self._seed_accel
        if measured is None and state.accel_mps2 is not None:
            measured = state.accel_mps2
        seed = measured if measured is not None else 0.0
        if conf.enable_slope_offset:
            seed += GRAVITY * math.sin(pitch) * direction_sign
        self._previous_accel_cmd = seed
        if abs(state.speed_mps) <= conf.standstill_speed:
            # engaged with the car standing: hold it, or release the brake smoothly
            if target_speed <= conf.max_abs_speed_when_stopped and target_accel <= 0.0:
                self._mode = _STANDSTILL
            else:
                self._mode = _LAUNCH

    def _lead(self, feedforward: float, dt: float) -> float:
        """Delay compensation: ``feedforward`` plus ``feedforward_lead_time`` times its rate of change, the rate
        low-passed over ``feedforward_lead_filter_time`` (first step after engagement: no rate yet, no lead).

        The lead is what a planner sending its acceleration that much earlier would have sent, as far as the
        past targets tell; at a launch (the target's acceleration stepping up from 0) it is the extra speed the
        actuators' delay cost. It never turns a feed-forward <= 0 (coasting, braking, the end of a stop) into
        one above 0: the controller does not ask for throttle the target does not.
        """
        conf = self.conf
        previous = self._lead_previous
        self._lead_previous = feedforward
        if previous is None:
            return feedforward
        self._lead_rate += dt / (conf.feedforward_lead_filter_time + dt) * ((feedforward - previous) / dt
                                                                            - self._lead_rate)
        led = feedforward + conf.feedforward_lead_time * self._lead_rate
        if feedforward <= 0.0 < led:
            return 0.0
        return led

    def _schedule_gains(self, reverse: bool, speed: float) -> str:
        """Gain scheduling: the PID gains of reverse, low or high speed (set when the schedule changes)."""
        conf = self.conf
        if reverse:
            schedule = "reverse"
        elif abs(speed) <= conf.switch_speed:
            schedule = "low_speed"
        else:
            schedule = "high_speed"
        if schedule != self._schedule:
            self._schedule = schedule
            if schedule == "reverse":
                self._station_pid.set_conf(conf.reverse_station_pid_conf)
                self._speed_pid.set_conf(conf.reverse_speed_pid_conf)
            else:
                self._station_pid.set_conf(conf.station_pid_conf)
                self._speed_pid.set_conf(conf.low_speed_pid_conf if schedule == "low_speed"
                                         else conf.high_speed_pid_conf)
        return schedule

    def _station_loop(self, station_error: float, preview_station_error: float, saturation: int,
                      dt: float) -> tuple[float, float]:
        """Stage 2: the station PID on the limited (preview) station error -> (its input, the speed offset)."""
        conf = self.conf
        limit = conf.station_error_limit
        station_input = preview_station_error if conf.enable_speed_station_preview else station_error
        station_input = -limit if station_input < -limit else (limit if station_input > limit else station_input)
        station_pid = self._station_pid
        station_pid.integrator_hold = saturation * station_input > 0.0
        return station_input, station_pid.control(station_input, dt)

    def _speed_loop(self, speed_error: float, preview_speed_error: float, speed_offset: float, saturation: int,
                    dt: float) -> tuple[float, bool, float]:
        """Stage 3: the speed PID on offset + (preview) speed error, its integrator held against a clipped command
        -> (its limited input, whether the integrator was held, the closed-loop acceleration)."""
        conf = self.conf
        limit = conf.speed_controller_input_limit
        speed_input = speed_offset + (preview_speed_error if conf.enable_speed_station_preview else speed_error)
        if speed_input > limit:
            speed_input = limit
            clipped = 1
        elif speed_input < -limit:
            speed_input = -limit
            clipped = -1
        else:
            clipped = saturation
        # a clamped input is a saturation too: integrating it only winds up the ramp
        hold = conf.enable_pedal_saturation_hold and clipped * speed_input > 0.0
        self._speed_pid.integrator_hold = hold
        return speed_input, hold, self._speed_pid.control(speed_input, dt)

    def _slope(self, pitch: float, direction_sign: float) -> tuple[float, float, float]:
        """Stage 4: slope compensation from the filtered pitch -> (filtered pitch, slope, the slope used)."""
        pitch_filtered = self._pitch_filter.filter(pitch)
        slope = GRAVITY * math.sin(pitch_filtered) * direction_sign
        return pitch_filtered, slope, slope if self.conf.enable_slope_offset else 0.0

    def _modes(self, cur: LonTarget, target_speed: float, target_accel: float, preview_speed: float, speed: float,
               accel_raw: float) -> tuple[LonMode, bool, float]:
        """Stage 5: full stop, standstill and launch -> (mode, full stop, the command a full stop allows)."""
        conf = self.conf
        target_stopped = (target_speed <= conf.max_abs_speed_when_stopped and target_accel <= 0.0
                          and preview_speed <= conf.max_abs_speed_when_stopped)
        vehicle_stopped = abs(speed) <= conf.standstill_speed
        mode = lon_mode_transition(self._mode, target_stopped=target_stopped,
                                   vehicle_stopped=vehicle_stopped, launch_done=self._launch_done)
        full_stop = full_stop_transition(self._full_stop, cur.stop_distance_m, target_speed, conf)
        accel_stop = accel_raw
        if full_stop:
            if accel_stop > conf.standstill_acceleration:
                accel_stop = conf.standstill_acceleration
            self._speed_pid.reset_integral()
            self._station_pid.reset_integral()
        return mode, full_stop, accel_stop

    def _standstill(self, slope_used: float) -> tuple[float, tuple[float, float, float, float, int]]:
        """The standstill hold: integrators reset, brake at ``standstill_brake_pct`` ->
        (acceleration, (throttle, brake, coast, calibration value, saturation))."""
        conf = self.conf
        self._speed_pid.reset_integral()
        self._station_pid.reset_integral()
        self._previous_accel_cmd = slope_used
        # the hold is not a pedal decision: leave the launch free of the dwell time
        self._pedal = _BRAKE
        self._pedal_time = math.inf
        self._launch_done = False
        return conf.standstill_acceleration, (0.0, conf.standstill_brake_pct, 0.0, 0.0, 0)

    def _limits(self, accel_stop: float, dt: float) -> tuple[float, bool, bool, int]:
        """Stage 6: jerk around the previous command, then the acceleration bounds ->
        (command, acceleration limit hit, jerk limit hit, saturation: +1 held down, -1 held up)."""
        conf = self.conf
        previous = self._previous_accel_cmd
        accel_cmd = accel_stop
        acc_limit_active = jerk_limit_active = False
        low = previous + conf.min_jerk * dt
        high = previous + conf.max_jerk * dt
        if accel_cmd > high:
            accel_cmd = high
            jerk_limit_active = True
        elif accel_cmd < low:
            accel_cmd = low
            jerk_limit_active = True
        if accel_cmd > conf.max_acc:
            accel_cmd = conf.max_acc
            acc_limit_active = True
        elif accel_cmd < conf.min_acc:
            accel_cmd = conf.min_acc
            acc_limit_active = True
        self._previous_accel_cmd = accel_cmd
        saturation = 0
        if accel_cmd < accel_stop - 1e-9:
            saturation = 1
        elif accel_cmd > accel_stop + 1e-9:
            saturation = -1
        return accel_cmd, acc_limit_active, jerk_limit_active, saturation

    def _pedals(self, accel_cmd: float, speed_lookup: float, mode: LonMode, gear: Gear, saturation: int,
                dt: float) -> tuple[float, float, float, float, int]:
        """Stage 7: the pedal (switching band, dwell, launch) and the calibration table ->
        (throttle, brake, coast acceleration, calibration value, saturation)."""
        conf = self.conf
        table = self.table
        coast, calibration_value, accel_low, accel_high = table.at_speed(speed_lookup, accel_cmd)
        pedal = pedal_transition(self._pedal, accel_cmd, coast, self._pedal_time, conf)
        launch = mode == _LAUNCH
        # the hold's brake as the launch releases it this step
        release = self._previous_brake - conf.standstill_release_rate * dt if launch else 0.0
        if release > 0.0 and pedal == _THROTTLE and self._pedal == _COAST:
            pedal = _COAST  # the hold's brake is still being released: throttle after it
        if pedal != self._pedal:
            self._pedal = pedal
            # releasing the standstill hold is no pedal decision either: the coasting it
            # passes through keeps the handover to the throttle free of the dwell time
            self._pedal_time = math.inf if launch and pedal == _COAST else 0.0
        if pedal == _THROTTLE:
            throttle = calibration_value if calibration_value > conf.throttle_deadzone else conf.throttle_deadzone
            if throttle > 100.0:
                throttle = 100.0
            brake = 0.0
        elif pedal == _BRAKE:
            brake = -calibration_value if -calibration_value > conf.brake_deadzone else conf.brake_deadzone
            if brake > 100.0:
                brake = 100.0
            throttle = 0.0
        else:
            throttle = brake = 0.0
        if gear == _NEUTRAL:
            throttle = 0.0
        if launch:
            if pedal == _THROTTLE:
                self._launch_done = True
            elif release > brake:
                brake = release
            else:
                self._launch_done = True
        else:
            self._launch_done = False
        if saturation == 0:
            if (pedal == _THROTTLE and (accel_cmd > accel_high or throttle >= 100.0)):
                saturation = 1
            elif pedal == _BRAKE and (accel_cmd < accel_low or brake >= 100.0):
                saturation = -1
        return throttle, brake, coast, calibration_value, saturation

    def _commit(self, dt: float, saturation: int, mode: LonMode, full_stop: bool, brake: float, station: float,
                station_reference: float, speed: float, target_speed: float, target_accel: float) -> None:
        """Keep what the next step starts from."""
        self._pedal_time += dt
        self._saturation = saturation
        self._mode = mode
        self._full_stop = full_stop
        self._previous_brake = brake
        self._station = station
        self._station_reference = station_reference
        self._previous_speed = speed
        self._previous_target_speed = target_speed
        self._previous_target_accel = target_accel

    def _hold(self, reason: str, brake_pct: float, accel: float) -> LonCommand:
        """Throttle 0 and ``brake_pct``; reset so that the next good step starts bumpless."""
        self.reset()
        self._previous_brake = brake_pct
        command = LonCommand(accel, 0.0, brake_pct, LonDebug(input_fault=reason))
        self._last_command = command
        return command


def _target_fault(target: LonTarget, prefix: str) -> str:
    if not math.isfinite(target.speed_mps):
        return f"{prefix}.speed_mps"
    if not math.isfinite(target.accel_mps2):
        return f"{prefix}.accel_mps2"
    stop = target.stop_distance_m
    if not (math.isfinite(stop) or stop == math.inf):
        return f"{prefix}.stop_distance_m"
    return ""


def _input_fault(state: LonState, target: LonTarget, dt: float) -> str:
    """The name of the first unusable input, or ``""``."""
    if not (math.isfinite(dt) and dt > 0.0):
        return "dt"
    if not math.isfinite(state.speed_mps):
        return "state.speed_mps"
    if not math.isfinite(state.pitch_rad):
        return "state.pitch_rad"
    if state.accel_mps2 is not None and not math.isfinite(state.accel_mps2):
        return "state.accel_mps2"
    return _target_fault(target, "target")
