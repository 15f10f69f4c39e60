"""The safety supervisor: every fault of a cycle, the state, and the outputs in every state.

Pure: no I/O, no clock; time is the ``now`` of each call. One
:class:`Supervisor` per bridge. Per cycle the bridge calls:

1. :meth:`Supervisor.assess` with the cycle's ``now``: reads the snapshot of
   the inputs (:class:`~dbw_bridge.safety.samples.InputSamples`, the E2E and bus
   counters, the transmit-ID monitor) and derives every fault bit: timeouts
   (fresh means ``-clock_tolerance <= age <= timeout``; a frame received
   in the future, whatever it is, is a clock fault and every sample later
   than ``now`` is forgotten), plausibility and its latch,
   cross-checks, driver override, gear and direction, E2E, bus, clock,
   conflict, tracking. It returns the usable input values (fresh, plausible,
   consistent; the target speed limited to ``vehicle_max_speed``);
2. :meth:`Supervisor.decide`: the state through :func:`next_state` (the
   rising edge of ENGAGE_REQUEST included);
3. the bridge runs the controller only when the state is ENGAGED; when it
   raises, :meth:`Supervisor.controller_failed` gives FAULT (through
   :func:`next_state`);
4. :meth:`Supervisor.outputs`: the pedals of the state: the envelope while
   ENGAGED, the brake ramp in SAFE_STOP and FAULT, disabled otherwise.

A cycle whose own processing raised gets :meth:`Supervisor.failed_cycle`
instead: FAULT (or OFF when it was not active), throttle 0, the brake ramp
continuing from the last brake actually sent.

Rates use the time since the last output, bounded to two control cycles: a
long gap cannot make a big step and a clock that went back makes none.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

from dbw_bridge.safety.conflict import EXTENDED, TxConflictMonitor
from dbw_bridge.physics import GRAVITY
from dbw_bridge.safety.counter_time import CounterClock
from dbw_bridge.safety.crosscheck import MotionCheck
from dbw_bridge.safety.envelope import DISABLED, Envelope, PedalCommand
from dbw_bridge.safety.faults import ROLE_TIMEOUT_FLAG, Fault, fault_names
from dbw_bridge.safety.safe_stop import REGAIN, SafeStopRamp
from dbw_bridge.safety.samples import InputSamples
from dbw_bridge.safety.state_machine import Conditions, DbwState, next_state
from dbw_bridge.safety.timeguard import ClockGuard
from dbw_bridge.safety.tracking import TrackingMonitor

if TYPE_CHECKING:
    from dbw_bridge.config import BridgeConfig

_NEVER = -math.inf
_INF = math.inf
#: Roles whose fresh sample can take the car back: the driver's, and the car's own cruise control taking over.
_DRIVER_ROLES = frozenset({"brake_pressed", "driver_brake_pedal", "driver_throttle_pedal", "disengage_button",
                           "cruise_active"})
#: A gap between cycles longer than this [s] is a clock fault (the shell stalled or its clock jumped
#: forward: the vehicle fell back to its driver long ago, the bridge must not take over silently) and
#: restarts the cross-checks and the tracking monitor. It is the input timeouts' ceiling; a bridge whose
#: control cycle is slower than 6 Hz gets three of its cycles instead (else every cycle would be a gap).
_CHECK_GAP = 0.5
_CHECK_GAP_CYCLES = 3.0
#: A step less than this [s] after the last output is "the same time again" (dt 0: the controller repeats
#: its command, no ramp moves) and the elapsed time keeps adding up from the last output. No shell steps a
#: thousand times per millisecond; a smaller dt near a clock's zero (0 then 5e-324 s) overflows the
#: controller's derivative into inf - inf = NaN.
MIN_DT = 1e-6
#: DIRECTION = standstill while the speed report is above this [m/s] is implausible (one of the two is
#: wrong). Wheel-speed sensors tell the direction from a few pulses (under 1 km/h); some cars report it
#: only above walking pace, and an automatic's idle creep is about 2 m/s. A car at 7 km/h is moving.
DIRECTION_STANDSTILL_SPEED = 2.0
_OFF, _READY, _ENGAGED, _SAFE_STOP, _FAULT = DbwState
_STOPPING = (_SAFE_STOP, _FAULT)
# fault bits as plain ints: IntFlag arithmetic is slow on the per-cycle path
_IMPLAUSIBLE = int(Fault.IMPLAUSIBLE)
_E2E = int(Fault.E2E)
_DRIVER_OVERRIDE = int(Fault.DRIVER_OVERRIDE)
_GEAR_MISMATCH = int(Fault.GEAR_MISMATCH)
_CAN_BUS = int(Fault.CAN_BUS)
_INTERNAL = int(Fault.INTERNAL)
_TX_CONFLICT = int(Fault.TX_CONFLICT)
_CLOCK = int(Fault.CLOCK)
_TRACKING = int(Fault.TRACKING)

#: Event reporter: ``report(now, kind, detail)``; kinds are "transition", "fault", "internal_error".
Report = Callable[[float, str, str], None]


@dataclasses.dataclass(slots=True)
class Assessment:
    """What :meth:`Supervisor.assess` found in one cycle."""

    now: float
    dt: float  # elapsed time for rates and the controller [s], bounded
    faults: int
    usable: dict[str, Any]  # role -> value, fresh, plausible and consistent this cycle
    driver_braking: bool
    driver_override: bool
    engage: bool
    edge: bool
    over_speed: bool
    gear: str
    direction: str
    bus_failed: bool = False  # the bus was down, or failed since the last cycle
    conditions: Conditions | None = None


class Supervisor:
    """See the module docstring. ``report`` receives the events, ``timeouts`` counts timeout onsets per role."""

    def __init__(self, config: BridgeConfig, report: Report, timeouts: Any) -> None:
        conf = config.safety
        self.conf = conf
        self._report = report
        self._timeouts = timeouts
        self._cycle = config.cycle_time
        self._max_dt = 2.0 * config.cycle_time
        self._check_gap = max(_CHECK_GAP, _CHECK_GAP_CYCLES * config.cycle_time)
        self._hold = conf.fault_hold
        self.samples = InputSamples(config)
        self.clock = ClockGuard(conf.clock_tolerance, conf.fault_hold)
        tx_keys = [o.frame_id | (EXTENDED if config.messages[o.message].is_extended_id else 0)
                   for o in config.outputs.values()]
        self.conflict = TxConflictMonitor(tx_keys, conf.fault_hold)
        accel_cfg = config.inputs.get("long_accel")
        self._specific_force = accel_cfg is not None and accel_cfg.kind == "specific_force"
        self.motion = MotionCheck(self._specific_force, conf.pitch_check_tolerance, conf.pitch_check_time,
                                  conf.speed_check_tolerance, conf.speed_check_time)
        self.tracking = TrackingMonitor(conf.tracking_margin, conf.tracking_time, conf.tracking_lag,
                                        conf.standstill_speed, conf.coast_margin, conf.coast_check_speed,
                                        conf.max_pitch)
        self._slope_used = config.control.enable_slope_offset
        self.envelope = Envelope(conf)
        self.ramp = SafeStopRamp(conf)
        self._vmax = config.control.vehicle_max_speed
        # per role, in config order: (role, timeout, timeout bit, required, a driver override input)
        self._roles = tuple(
            (role, cfg.timeout, int(ROLE_TIMEOUT_FLAG.get(role, Fault.IMPLAUSIBLE)), cfg.required,
             role in _DRIVER_ROLES)
            for role, cfg in config.inputs.items()
        )
        self._driver: dict[str, Any] = {}
        self._timeout = {role: cfg.timeout for role, cfg in config.inputs.items()}
        self._has_direction = "direction" in config.inputs
        #: consecutive E2E rejects per frame id of the received messages (the bridge counts them)
        self.rejects: dict[int, int] = {}
        self._counter_clocks: list[CounterClock] = []
        self._guarded: tuple[int, ...] = ()
        required_messages = {cfg.message for cfg in config.inputs.values() if cfg.required}
        self._guarded_names = required_messages
        self._bus_error_at = _NEVER
        self.bus_failed = False  # the shell's bus is down (set and cleared by the bridge)
        self._bus_failure_seen = False  # it failed since the last cycle (even if back already)
        # decision state
        self.state = DbwState.OFF
        self.latched = 0  # faults held while SAFE_STOP / FAULT
        self.brake = 0.0  # the brake of the last output
        self._stop_low = math.inf  # the lowest speed of the current stop [m/s]
        self._stop_full = False  # the stopping car gained speed: full brake
        self._out_at: float | None = None  # time of the last output
        self._assessed_at: float | None = None  # time of the last assessment
        self._cross_bad_at = _NEVER
        self._engage_prev: bool | None = None
        self._timed_out: set[str] = set()
        self._usable: dict[str, Any] = {}

    def guard_messages(self, frame_ids: dict[str, int]) -> None:
        """Name -> frame id of the received messages; those carrying a required role are E2E-guarded."""
        self.rejects = {fid: 0 for fid in frame_ids.values()}
        self._guarded = tuple(fid for name, fid in frame_ids.items() if name in self._guarded_names)

    def counter_clock(self, modulus: int | None, period: float | None, max_delta: int) -> CounterClock | None:
        """The counter-against-time judge of one received message (None without a counter or a period)."""
        if modulus is None or period is None or not period > 0.0:
            return None
        judge = CounterClock(modulus, period, max_delta)
        self._counter_clocks.append(judge)
        return judge

    # ------------------------------------------------------------------ events from the shell

    def bus_error(self, now: float) -> None:
        """An error frame at ``now`` (CAN_BUS for ``fault_hold``: no READY)."""
        if -math.inf < now < math.inf:
            self._bus_error_at = now

    def bus_failure(self, now: float) -> None:
        """The shell's bus failed (send raised, bus-off, interface down): a stop fault in the next cycle
        even if the bus is back before it, and for as long as it stays down."""
        self.bus_error(now)
        self.bus_failed = True
        self._bus_failure_seen = True

    # ------------------------------------------------------------------ 1. assess

    def _dt(self, now: float) -> float:
        last = self._out_at
        if last is None:
            return self._cycle
        dt = now - last
        if not dt >= MIN_DT:  # the same time again (or almost), a clock that went back, NaN
            return 0.0
        return dt if dt < self._max_dt else self._max_dt

    def _rebase(self, now: float) -> None:
        """The clock went back: every time marker later than ``now`` is dated ``now`` (or forgotten)."""
        self.samples.rebase(now)
        self.conflict.rebase(now)
        for judge in self._counter_clocks:
            judge.rebase(now)
        if self._bus_error_at > now:
            self._bus_error_at = now
        if self._cross_bad_at > now:
            self._cross_bad_at = now
        self._out_at = now
        self._assessed_at = now
        self.motion.reset()
        self.tracking.reset()

    def assess(self, now: float) -> Assessment:
        """Every fault of the cycle at ``now`` and the usable inputs (see the module docstring)."""
        conf = self.conf
        clock = self.clock
        last = self._assessed_at
        if clock.observe(now):
            self._rebase(now)
        if clock.judge_stamps(now):  # a frame since the last cycle was received in the future: its
            self.samples.forget_after(now)  # sample is never fresh; the markers it set only hold longer
            for judge in self._counter_clocks:  # and it explains no counter advance
                judge.rebase(now)
        dt = self._dt(now)
        if not -_INF < now < _INF:  # NaN or infinite: nothing can be fresh, and only the clock is at fault
            self.motion.reset()  # (every comparison with such a time would raise every flag, which
            self.tracking.reset()  # the status and the logs would then report as faults of their own)
            self._usable.clear()
            return Assessment(now, 0.0, _CLOCK, self._usable, False, False, False, False, False, "invalid",
                              "forward", self.bus_failed)
        # the checks integrate over the true elapsed time (a late cycle is not a faster car); a gap
        # longer than a timeout ends them (the inputs are stale by then anyway)
        elapsed = now - last if last is not None and now > last else 0.0
        self._assessed_at = now  # finite here
        if not elapsed <= self._check_gap:  # the shell stalled, or its clock jumped forward
            elapsed = 0.0
            self.motion.reset()
            self.tracking.reset()
            clock.stamp_anomaly(now)
        samples = self.samples
        stamps = samples.stamp
        values = samples.value
        ok = samples.ok
        bad_at = samples.bad_at
        hold = self._hold
        usable = self._usable
        usable.clear()
        driver = self._driver
        driver.clear()
        faults = 0
        # no role latched when the latest implausible sample of any is past the hold (the usual cycle:
        # skips a lookup and a comparison per role)
        any_latched = not now - samples.last_bad >= hold
        for role, timeout, timeout_bit, required, is_driver in self._roles:
            stamp = stamps[role]
            # no stamp is later than now + clock_tolerance here (judge_stamps forgot those): an age
            # >= -clock_tolerance counts as received now; False for NaN and for a sample never seen
            fresh = now - stamp <= timeout
            if (any_latched and not now - bad_at[role] >= hold) or (fresh and not ok[role]):  # latched
                faults |= _IMPLAUSIBLE
            elif fresh:
                usable[role] = values[role]
            if is_driver and fresh:  # the override reads the sample itself, whatever its verdict and latch:
                driver[role] = values[role]  # a pedal beyond its DBC range is pressed (NaN passes no threshold)
            if required:
                if not fresh:
                    faults |= timeout_bit
                    if role not in self._timed_out and stamp != _NEVER:  # never seen: not an event
                        self._timed_out.add(role)
                        self._timeouts[role] += 1
                        self._report(now, "fault", f"{role} timed out")
                elif role in self._timed_out:
                    self._timed_out.discard(role)
        if clock.faulted(now):
            faults |= _CLOCK

        # driver override: on the fresh sample itself (neither a latch nor its verdict may cost the driver the car);
        # the car's own cruise control taking over is one too, but it ends no stop (it is not the driver's foot)
        if driver:
            brake = driver.get("driver_brake_pedal")
            throttle = driver.get("driver_throttle_pedal")
            driver_braking = (driver.get("brake_pressed") is True
                              or (brake is not None and brake > conf.driver_brake_override_pct))
            override = (driver_braking or (throttle is not None and throttle > conf.driver_throttle_override_pct)
                        or driver.get("disengage_button") is True
                        or (driver.get("cruise_active") is True and self.state not in _STOPPING))
        else:
            driver_braking = override = False
        if override:
            faults |= _DRIVER_OVERRIDE

        # gear and direction
        speed = usable.get("speed")
        gear = usable.get("gear", "invalid")
        direction = usable.get("direction")
        # a signed speed (docs/control.md) is negative rolling against the gear: moving is its magnitude
        magnitude = None if speed is None else abs(speed)
        moving = magnitude is None or magnitude > conf.standstill_speed  # unknown speed counts as moving
        if (conf.direction_check and moving and direction is not None
                and ((direction == "forward" and gear == "reverse") or (direction == "reverse" and gear == "drive")
                     or (direction == "standstill" and magnitude is not None
                         and magnitude > DIRECTION_STANDSTILL_SPEED))):
            self._cross_bad_at = now
        target_direction = usable.get("target_direction", "forward")
        if "target_speed" in usable and "gear" in usable:
            wanted = "reverse" if target_direction == "reverse" else "drive"
            if gear != wanted and (moving or self.state != _ENGAGED):
                faults |= _GEAR_MISMATCH

        # cross-checks and tracking
        accel = usable.get("long_accel")
        pitch = usable.get("pitch")
        signed = None
        slope = None  # g*sin(pitch) in the direction of travel [m/s^2]
        if speed is not None:
            reverse = direction == "reverse" if self._has_direction else gear == "reverse"
            # DIRECTION gives the sign of travel to the magnitude; without it the gear does, to the speed
            # as it is (a signed one is negative rolling against the gear)
            travel = abs(speed) if self._has_direction else speed
            signed = -travel if reverse else travel
            if pitch is not None:
                slope = GRAVITY * math.sin(pitch)
                if reverse:
                    slope = -slope
        if self.motion.update(elapsed, signed, accel, pitch):
            self._cross_bad_at = now
        if not now - self._cross_bad_at >= hold:
            faults |= _IMPLAUSIBLE
            for role in ("speed", "pitch", "long_accel"):
                usable.pop(role, None)
            speed = slope = None
        if self.tracking.update(elapsed, speed, slope):
            faults |= _TRACKING

        # links: E2E, bus, transmit-ID conflict
        rejects = self.rejects
        limit = conf.e2e_error_limit
        for fid in self._guarded:
            if rejects[fid] >= limit:
                faults |= _E2E
        bus_failed = self.bus_failed or self._bus_failure_seen
        self._bus_failure_seen = False
        if bus_failed or not now - self._bus_error_at >= hold:
            faults |= _CAN_BUS
        if self.conflict.faulted(now):
            faults |= _TX_CONFLICT

        # the planner: request and its rising edge, target limited to the controller's range
        engage = False
        edge = False
        if "engage_request" in usable and "target_speed" in usable:
            engage = bool(usable["engage_request"])
            edge = engage and self._engage_prev is False
            self._engage_prev = engage
        target = usable.get("target_speed")
        if target is not None and target > self._vmax:
            usable["target_speed"] = self._vmax
        over_speed = speed is not None and speed > self._vmax
        return Assessment(now, dt, faults, usable, driver_braking, override, engage, edge, over_speed,
                          gear, target_direction, bus_failed)

    def _fresh_ok(self, now: float, role: str, judged: bool = True) -> Any:
        """The role's last value if fresh and plausible as a sample (latch ignored; with ``judged`` False
        whatever its verdict, as the override reads it), else None."""
        samples = self.samples
        stamp = samples.stamp.get(role)
        if stamp is None or (judged and not samples.ok[role]):
            return None
        fresh = stamp <= now + self.clock.tolerance and now - stamp <= self._timeout[role]  # as in assess
        return samples.value[role] if fresh else None

    def usable_value(self, now: float, role: str) -> Any:
        """The role's last value if fresh, plausible and not latched at ``now``, else None."""
        value = self._fresh_ok(now, role)
        if value is None or not now - self.samples.bad_at[role] >= self._hold:
            return None
        return value

    # ------------------------------------------------------------------ 2. decide

    def decide(self, a: Assessment) -> DbwState:
        """The cycle's state through :func:`next_state`."""
        c = Conditions(a.faults, a.bus_failed, a.driver_braking, a.driver_override, a.engage, a.edge, False,
                       a.over_speed)
        a.conditions = c
        return next_state(self.state, c)

    def controller_failed(self, a: Assessment, state: DbwState) -> DbwState:
        """The controller raised (or returned a non-finite command) in a cycle decided as ``state``."""
        a.faults |= _INTERNAL
        c = dataclasses.replace(a.conditions, faults=a.faults, internal_error=True)  # type: ignore[arg-type]
        return next_state(state, c)

    # ------------------------------------------------------------------ 4. outputs

    def outputs(self, a: Assessment, state: DbwState, command: Any | None) -> tuple[int, PedalCommand]:
        """Commit the cycle: the pedals of ``state`` and the faults to report (latched ones included).

        ``command`` is the controller's :class:`~dbw_bridge.control.types.LonCommand` (None when it did
        not run).
        """
        previous = self.state
        faults = a.faults
        if state == _ENGAGED and command is not None:
            if previous != _ENGAGED:
                self.envelope.reset()
                self.tracking.reset()
            pedals = self.envelope.apply(command.throttle_pct, command.brake_pct, command.acceleration_cmd, a.dt)
            slope = command.debug.slope_offset_compensation if self._slope_used else 0.0
            self.tracking.command(command.acceleration_cmd - slope,
                                  command.acceleration_cmd if pedals.throttle_pct > 0.0 else None)
        elif state == _SAFE_STOP or state == _FAULT:
            if previous != _SAFE_STOP and previous != _FAULT:
                self.latched = faults & ~_DRIVER_OVERRIDE
                self._stop_low = math.inf
                self._stop_full = False
            self.tracking.reset()
            # the regain is judged on the sample itself (fresh, plausible on arrival) and its magnitude: a
            # car rolling back against its gear fails the direction check and the cross-checks, which void
            # its speed for control, not for the stop; a signed speed falls below 0 rolling back
            speed = a.usable.get("speed")
            if speed is None:
                speed = self._fresh_ok(a.now, "speed")
            if speed is not None:
                if speed < 0.0:
                    speed = -speed
                if speed < self._stop_low:
                    self._stop_low = speed
                elif speed > self._stop_low + REGAIN:
                    self._stop_full = True
            pedals = self.ramp.next(self.brake, a.dt, self._stop_full)
            faults |= self.latched
        else:
            self.tracking.reset()
            self.latched = 0
            pedals = DISABLED
        self._commit(a.now, state, pedals, faults)
        return faults, pedals

    def _commit(self, now: float, state: DbwState, pedals: PedalCommand, faults: int) -> None:
        previous = self.state
        if state != previous:
            self._report(now, "transition", f"{previous.name} -> {state.name} (faults: {fault_names(faults)})")
        self.state = state
        self.brake = pedals.brake_pct
        last = self._out_at
        # a step within MIN_DT of the last output is not one (the time adds up); a clock that went back is
        if -math.inf < now < math.inf and (last is None or not 0.0 <= now - last < MIN_DT):
            self._out_at = now

    # ------------------------------------------------------------------ the error path

    def failed_cycle(self, now: float) -> tuple[DbwState, int, PedalCommand]:
        """A cycle whose processing raised: FAULT if the bridge was active (else OFF), the brake ramp going on.

        The driver override is still honoured if the driver's inputs can be read at all.
        """
        try:
            self.clock.observe(now)
        except Exception:  # noqa: BLE001  (the error path must not raise)
            pass
        try:
            driver = self._fresh_ok  # the fresh sample whatever its verdict, as in assess
            override = bool(driver(now, "brake_pressed", False) is True
                            or driver(now, "disengage_button", False) is True
                            or (self.state not in _STOPPING and driver(now, "cruise_active", False) is True)
                            or _above(driver(now, "driver_brake_pedal", False), self.conf.driver_brake_override_pct)
                            or _above(driver(now, "driver_throttle_pedal", False),
                                      self.conf.driver_throttle_override_pct))
        except Exception:  # noqa: BLE001
            override = False
        faults = _INTERNAL | (_DRIVER_OVERRIDE if override else 0)
        state = next_state(self.state, Conditions(faults, internal_error=True, driver_override=override))
        if state == _SAFE_STOP or state == _FAULT:
            if self.state != _SAFE_STOP and self.state != _FAULT:
                self.latched = faults & ~_DRIVER_OVERRIDE
                self._stop_low = math.inf
                self._stop_full = False
            pedals = self.ramp.next(self.brake, self._dt(now), self._stop_full)
            faults |= self.latched
        else:
            self.latched = 0
            pedals = DISABLED
        self.tracking.reset()
        self._commit(now, state, pedals, faults)
        return state, faults, pedals

    def shutdown(self, now: float) -> None:
        """The shell closes the bus: OFF, nothing held."""
        self.envelope.reset()
        self.tracking.reset()
        if self.state != _OFF:
            self._report(now, "transition", f"{self.state.name} -> OFF (shutdown)")
        self.state = DbwState.OFF
        self.brake = 0.0


def _above(value: Any, threshold: float) -> bool:
    """A pedal value above its override threshold (None or NaN is not)."""
    return value is not None and value > threshold


__all__ = ["Assessment", "Supervisor", "fault_names", "GRAVITY"]
