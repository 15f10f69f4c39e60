"""Inputs and outputs of the longitudinal controller.

Sign conventions (the ones that trip people up):

- Speeds are along the direction of travel. ``LonState.speed_mps`` is measured
  along the direction the engaged gear drives (forward in DRIVE, backward in
  REVERSE): positive when the car moves that way, negative when it rolls
  against the gear (rollback), for cars that can tell. Cars with unsigned wheel
  speed pass the magnitude. ``LonTarget.speed_mps`` is a magnitude (>= 0) along
  ``LonTarget.direction``.
- Accelerations are along the direction of travel too: positive speeds the car
  up in that direction (throttle), negative slows it (brake), in both gears.
- Pitch is nose up positive [rad]: pointing uphill in DRIVE is positive.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import IntEnum
from typing import Protocol


class Gear(IntEnum):
    """Gear lever position as the controller needs it; the bridge maps DBC values to it."""

    PARK = 0
    REVERSE = 1
    NEUTRAL = 2
    DRIVE = 3
    INVALID = 4


class Direction(IntEnum):
    """Direction of travel the target asks for."""

    FORWARD = 1
    REVERSE = -1


@dataclass(frozen=True, slots=True)
class LonState:
    """Chassis state for one control step.

    ``accel_mps2`` is the measured longitudinal acceleration along the direction
    of travel (optional): it seeds the jerk limiter at engagement so the first
    command starts where the car already is.
    """

    speed_mps: float
    gear: Gear = Gear.DRIVE
    pitch_rad: float = 0.0
    accel_mps2: float | None = None


@dataclass(frozen=True, slots=True)
class LonTarget:
    """What the planner wants now.

    ``stop_distance_m`` is the distance to the next stop point along the path;
    ``math.inf`` means no stop ahead. Without a profile the controller previews
    this target by extrapolating it at constant acceleration.
    """

    speed_mps: float
    accel_mps2: float = 0.0
    stop_distance_m: float = math.inf
    direction: Direction = Direction.FORWARD


class TargetProfile(Protocol):
    """A target that knows its future: ``at(t)`` is the target at time ``t`` [s]."""

    def at(self, t: float) -> LonTarget:
        """The target at time ``t`` in the profile's own time base."""
        ...


@dataclass(frozen=True, slots=True)
class ProfileTarget:
    """A profile and the current time ``t`` on its time base.

    The controller reads ``profile.at(t)`` as the current target and
    ``profile.at(t + preview_time)`` as the preview point, instead of
    extrapolating.
    """

    profile: TargetProfile
    t: float


@dataclass(slots=True)
class LonDebug:
    """Every intermediate quantity of one ``compute`` call, for logs and plots.

    Units: [m] for stations and distances, [m/s] for speeds, [m/s^2] for
    accelerations, [%] for pedals, [rad] for pitch. ``preview_acceleration_reference`` is the
    feed-forward as used, with the lead of ``feedforward_lead_time`` when that is on.
    """

    station_reference: float = 0.0
    current_station: float = 0.0
    station_error: float = 0.0
    preview_station_error: float = 0.0
    station_error_limited: float = 0.0
    speed_reference: float = 0.0
    current_speed: float = 0.0
    speed_error: float = 0.0
    preview_speed_reference: float = 0.0
    preview_speed_error: float = 0.0
    preview_acceleration_reference: float = 0.0
    speed_offset: float = 0.0
    speed_controller_input_limited: float = 0.0
    speed_p: float = 0.0
    speed_i: float = 0.0
    speed_d: float = 0.0
    station_p: float = 0.0
    station_i: float = 0.0
    integrator_hold: bool = False
    acceleration_cmd_closeloop: float = 0.0
    pitch_filtered: float = 0.0
    slope_offset_compensation: float = 0.0
    acceleration_cmd_raw: float = 0.0
    acceleration_cmd_limited: float = 0.0
    acc_limit_active: bool = False
    jerk_limit_active: bool = False
    is_full_stop: bool = False
    is_standstill: bool = False
    is_launching: bool = False
    path_remain: float = math.inf
    speed_lookup: float = 0.0
    acceleration_lookup: float = 0.0
    coast_acceleration: float = 0.0
    pedal_mode: int = 0
    calibration_value: float = 0.0
    pedal_saturated: int = 0
    pid_scheduled: str = ""
    input_fault: str = ""


@dataclass(frozen=True, slots=True)
class LonCommand:
    """The controller's output: acceleration along the direction of travel and pedals.

    At most one of ``throttle_pct`` and ``brake_pct`` is above zero; both lie
    in 0..100.
    """

    acceleration_cmd: float
    throttle_pct: float
    brake_pct: float
    debug: LonDebug
