"""The safety supervisor: DBW state machine, fault flags and the output envelope.

Pure code. :func:`next_state` is the whole state machine as one function of
named conditions, so each transition is tested on its own; :class:`Envelope`
is the last word on the pedal commands, independent of the controller.

State machine (``DBW_STATUS.DBW_STATE``)::

    OFF       -> READY      inputs fresh and plausible, gear matches the target
                            direction, driver not braking, no fault
    READY     -> OFF        any of those conditions lost
    READY     -> ENGAGED    rising edge of ENGAGE_REQUEST
    ENGAGED   -> OFF        driver override, or the planner drops ENGAGE_REQUEST
    ENGAGED   -> SAFE_STOP  a required input times out or turns implausible,
                            E2E errors persist, the target times out, the gear
                            stops matching, or the bus fails
    ENGAGED   -> FAULT      internal error (the controller raised)
    SAFE_STOP -> OFF        driver override only (brake, throttle, disengage button)
    FAULT     -> OFF        driver override only

SAFE_STOP and FAULT react the same way: throttle 0 in the same cycle, brake
ramping to the configured level and held through standstill.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from dbw_bridge.safety_conf import SafetyConf


class DbwState(enum.IntEnum):
    """The bridge's state, as DBW_STATUS.DBW_STATE carries it."""

    OFF = 0
    READY = 1
    ENGAGED = 2
    SAFE_STOP = 3
    FAULT = 4


class Fault(enum.IntFlag):
    """DBW_STATUS.FAULT_FLAGS bits."""

    SPEED_TIMEOUT = 1 << 0
    GEAR_TIMEOUT = 1 << 1
    IMU_TIMEOUT = 1 << 2
    DRIVER_TIMEOUT = 1 << 3
    TARGET_TIMEOUT = 1 << 4
    E2E = 1 << 5
    DRIVER_OVERRIDE = 1 << 6
    GEAR_MISMATCH = 1 << 7
    CAN_BUS = 1 << 8
    IMPLAUSIBLE = 1 << 9
    INTERNAL = 1 << 10


#: Which timeout flag a role's staleness raises.
ROLE_TIMEOUT_FLAG: dict[str, Fault] = {
    "speed": Fault.SPEED_TIMEOUT,
    "speed_valid": Fault.SPEED_TIMEOUT,
    "direction": Fault.SPEED_TIMEOUT,
    "gear": Fault.GEAR_TIMEOUT,
    "pitch": Fault.IMU_TIMEOUT,
    "long_accel": Fault.IMU_TIMEOUT,
    "imu_valid": Fault.IMU_TIMEOUT,
    "driver_brake_pedal": Fault.DRIVER_TIMEOUT,
    "driver_throttle_pedal": Fault.DRIVER_TIMEOUT,
    "brake_pressed": Fault.DRIVER_TIMEOUT,
    "disengage_button": Fault.DRIVER_TIMEOUT,
    "target_speed": Fault.TARGET_TIMEOUT,
    "target_accel": Fault.TARGET_TIMEOUT,
    "stop_distance": Fault.TARGET_TIMEOUT,
    "engage_request": Fault.TARGET_TIMEOUT,
    "target_direction": Fault.TARGET_TIMEOUT,
}

#: Faults that stop an engaged bridge (SAFE_STOP); the driver override is handled apart.
SAFE_STOP_FAULTS = (
    Fault.SPEED_TIMEOUT
    | Fault.GEAR_TIMEOUT
    | Fault.IMU_TIMEOUT
    | Fault.DRIVER_TIMEOUT
    | Fault.TARGET_TIMEOUT
    | Fault.E2E
    | Fault.GEAR_MISMATCH
    | Fault.IMPLAUSIBLE
)


@dataclass(frozen=True, slots=True)
class Conditions:
    """The named conditions of one cycle that the state machine decides on."""

    faults: Fault  # every active fault flag (override included)
    bus_failed: bool  # the shell reported a bus failure (send, bus-off, interface down)
    driver_braking: bool  # driver on the brake (blocks READY)
    driver_override: bool  # brake, throttle or disengage button: the driver takes the car
    engage_request: bool  # planner's request, from a fresh target
    engage_edge: bool  # rising edge of the request this cycle
    internal_error: bool  # the controller raised this cycle


def next_state(state: DbwState, c: Conditions) -> DbwState:
    """The state after this cycle, given its conditions."""
    stop_fault = bool(c.faults & SAFE_STOP_FAULTS) or c.bus_failed
    if state in (DbwState.SAFE_STOP, DbwState.FAULT):
        return DbwState.OFF if c.driver_override else state
    if state == DbwState.ENGAGED:
        if c.driver_override or not c.engage_request and not (c.faults & Fault.TARGET_TIMEOUT):
            return DbwState.OFF
        if c.internal_error:
            return DbwState.FAULT
        if stop_fault:
            return DbwState.SAFE_STOP
        return state
    ready = not stop_fault and not c.driver_braking and not c.driver_override and not (c.faults & Fault.CAN_BUS)
    if state == DbwState.OFF:
        return DbwState.READY if ready else state
    # READY
    if not ready:
        return DbwState.OFF
    if c.engage_edge:
        return DbwState.ENGAGED
    return state


@dataclass(slots=True)
class PedalCommand:
    """What the bridge sends in one cycle (after the envelope)."""

    throttle_pct: float = 0.0
    brake_pct: float = 0.0
    enable: bool = False
    accel_cmd: float = 0.0


class Envelope:
    """Final limits on the pedal commands, independent of the controller.

    Throttle and brake are clamped to their maxima; throttle rises at most at
    ``throttle_rate_limit`` and falls at once; brake moves at most at
    ``brake_rate_limit`` while engaged; never both pedals above 0 (throttle
    yields); throttle is 0 unless ENGAGED; ENABLE and both pedals are 0 outside
    ENGAGED, SAFE_STOP and FAULT.
    """

    def __init__(self, conf: SafetyConf, cycle_time: float) -> None:
        self._conf = conf
        self._throttle_step = conf.throttle_rate_limit * cycle_time
        self._brake_step = conf.brake_rate_limit * cycle_time
        self._throttle = 0.0
        self._brake = 0.0

    def reset(self) -> None:
        """Forget the previous command (rate limits start from 0)."""
        self._throttle = 0.0
        self._brake = 0.0

    def apply(self, state: DbwState, throttle: float, brake: float, accel_cmd: float) -> PedalCommand:
        """Limit one cycle's request; NaN counts as 0 throttle and keeps the brake."""
        conf = self._conf
        if state not in (DbwState.ENGAGED, DbwState.SAFE_STOP, DbwState.FAULT):
            self._throttle = self._brake = 0.0
            return PedalCommand(0.0, 0.0, False, 0.0)
        if not throttle == throttle:  # NaN
            throttle = 0.0
        if not brake == brake:
            brake = self._brake
        throttle = min(max(throttle, 0.0), conf.max_throttle_pct)
        brake = min(max(brake, 0.0), conf.max_brake_pct)
        if state != DbwState.ENGAGED:
            throttle = 0.0
        else:
            throttle = min(throttle, self._throttle + self._throttle_step)
            brake = min(max(brake, self._brake - self._brake_step), self._brake + self._brake_step)
        if brake > 0.0:
            throttle = 0.0
        self._throttle = throttle
        self._brake = brake
        if not -1e6 < accel_cmd < 1e6:  # NaN or infinite: report no request
            accel_cmd = 0.0
        return PedalCommand(throttle, brake, True, accel_cmd)
