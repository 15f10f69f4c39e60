"""Longitudinal vehicle dynamics for the simulator (pure physics, no CAN).

One point mass on a road with a grade, pushed by a powertrain and held back
by brakes, aerodynamic drag and rolling resistance. Both pedals reach their
actuator through a dead time and a first-order lag (each step holds the
lag's exact response at the step's end; a dead time need not be a whole
number of steps: a command falling due inside a step switches there). Speed is signed
(negative in reverse); brakes and rolling resistance act as friction, so
they can hold the car at standstill on a hill (no rollback) but never push
it backwards.

Sign conventions: position and speed are positive forwards; ``grade`` is
rise over run, positive uphill in the forward direction (FASTSim's
``cycGrade``); pitch is nose-up positive, so an uphill grade gives a positive
pitch.

The model is stepped with :meth:`VehicleModel.step` every few milliseconds,
so the step is written for speed: plain floats, no numpy, no allocation.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import Literal

from dbw_bridge.params import check_ranges, param
from dbw_bridge.physics import GRAVITY

__all__ = ["Gear", "VehicleModel", "VehicleParams", "VehicleState", "steady_state_accel"]


class Gear(IntEnum):
    """Gear selector positions, with the values of GEAR_RPT.GEAR_STATE."""

    PARK = 0
    REVERSE = 1
    NEUTRAL = 2
    DRIVE = 3

    @classmethod
    def parse(cls, value: Gear | int | str) -> Gear:
        """Gear from an enum, its value, or its name (case-insensitive, e.g. ``"drive"``, ``"D"``).

        :raises ValueError: not a gear.
        """
        if isinstance(value, str):
            key = value.strip().upper()
            short = {"P": "PARK", "R": "REVERSE", "N": "NEUTRAL", "D": "DRIVE"}
            try:
                return cls[short.get(key, key)]
            except KeyError:
                raise ValueError(f"unknown gear {value!r}; expected one of {', '.join(cls.__members__)}") from None
        try:
            return cls(value)
        except ValueError:
            raise ValueError(f"unknown gear {value!r}; expected one of {', '.join(cls.__members__)}") from None


@dataclass(frozen=True)
class VehicleParams:
    """Physical parameters; the defaults describe a mid-size petrol car with an automatic gearbox.

    With the defaults the top speed on the flat is about 60 m/s (power
    limited), coasting from 20 m/s decelerates at about 0.2 m/s^2, full brake
    gives about 6.3 m/s^2 and idle creep settles at about 1.6 m/s.

    Every field carries its unit, description and range (``dbw_bridge.params``),
    so a vehicle file (``--vehicle``, :mod:`dbw_bridge.sim.twin`) is checked key by key.
    """

    mass_kg: float = param(1600.0, "[kg]", "vehicle plus load", minimum=50.0, maximum=100_000.0)
    drag_area_m2: float = param(0.69, "[m^2]", "drag coefficient times frontal area, Cd*A", minimum=0.0, maximum=50.0)
    air_density_kg_m3: float = param(1.2, "[kg/m^3]", "air density", minimum=0.0, maximum=2.0)
    rolling_coeff: float = param(0.010, "[-]", "rolling resistance coefficient", minimum=0.0, maximum=0.5)
    gravity_mps2: float = param(GRAVITY, "[m/s^2]", "gravitational acceleration (default: standard gravity)",
                                minimum=1.0, maximum=30.0)
    max_drive_force_n: float = param(5500.0, "[N]", "traction limit at low speed (full throttle)",
                                     minimum=1.0, maximum=1e6)
    max_power_w: float = param(100_000.0, "[W]", "wheel power at full throttle", minimum=1.0, maximum=1e8)
    throttle_deadzone_pct: float = param(4.0, "[%]", "throttle pedal travel with no effect", minimum=0.0,
                                         maximum=99.0)
    brake_deadzone_pct: float = param(0.0, "[%]", "brake pedal travel with no effect", minimum=0.0, maximum=99.0)
    creep_force_n: float = param(450.0, "[N]", "idle creep force at standstill in DRIVE/REVERSE", minimum=0.0,
                                 maximum=1e5)
    creep_fade_speed_mps: float = param(2.5, "[m/s]", "speed at which the idle creep force reaches 0",
                                        minimum=0.01, maximum=50.0)
    brake_gain_n_per_pct: float = param(100.0, "[N/%]", "brake force per % of brake pedal", minimum=0.0,
                                        maximum=1e5)
    throttle_tau_s: float = param(0.25, "[s]", "throttle actuator first-order time constant", minimum=0.0,
                                  maximum=10.0)
    throttle_dead_time_s: float = param(0.08, "[s]", "throttle actuator dead time", minimum=0.0, maximum=5.0)
    brake_tau_s: float = param(0.12, "[s]", "brake actuator first-order time constant", minimum=0.0, maximum=10.0)
    brake_dead_time_s: float = param(0.05, "[s]", "brake actuator dead time", minimum=0.0, maximum=5.0)

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def drag_coeff(self) -> float:
        """Drag force per speed squared, 0.5*rho*Cd*A [N/(m/s)^2]."""
        return 0.5 * self.air_density_kg_m3 * self.drag_area_m2


@dataclass(frozen=True, slots=True)
class VehicleState:
    """A snapshot of the model (see :attr:`VehicleModel.state`)."""

    time: float  #: model time [s]
    position: float  #: distance along the road, forwards positive [m]
    speed: float  #: signed speed, negative in reverse [m/s]
    accel: float  #: acceleration over the last step [m/s^2]
    throttle_pct: float  #: throttle actuator position after dead time and lag [%]
    brake_pct: float  #: brake actuator position after dead time and lag [%]
    gear: Gear
    grade: float  #: road grade at the current position (rise/run)


GradeSource = float | Callable[[float], float]


def _drive_force(p: VehicleParams, speed: float, throttle_pct: float, gear: Gear) -> float:
    """Signed powertrain force [N]: throttle (after the deadzone) or idle creep, whichever is larger."""
    if gear == Gear.DRIVE:
        direction = 1.0
    elif gear == Gear.REVERSE:
        direction = -1.0
    else:
        return 0.0
    along = speed * direction
    creep = p.creep_force_n * min(max(1.0 - along / p.creep_fade_speed_mps, 0.0), 1.0)
    dz = p.throttle_deadzone_pct
    u = (throttle_pct - dz) / (100.0 - dz)
    force = creep
    if u > 0.0:
        abs_v = abs(speed)
        available = p.max_drive_force_n
        if abs_v * available > p.max_power_w:
            available = p.max_power_w / abs_v
        force = max(creep, min(u, 1.0) * available)
    return direction * force


class _Actuator:
    """One pedal's actuator: a command reaches it after ``dead_time`` [s], then through a first-order lag
    (time constant ``tau`` [s]); :attr:`position` [%] is the lag's output.

    Each step holds the lag's exact response at the step's end. A command falling due inside a step (a dead
    time off the step grid) switches there, so a fractional dead time is simulated as it is;
    with every command due on a step boundary the step is the plain update.
    """

    __slots__ = ("_alpha", "_alpha_dt", "dead_time", "held", "position", "queue", "tau")

    def __init__(self, dead_time: float, tau: float, position: float = 0.0) -> None:
        self.dead_time = dead_time
        self.tau = tau
        self.position = position
        self.held = position  #: the command applied now, after the dead time [%]
        self.queue: deque[tuple[float, float]] = deque()  #: (due time, command), in time order
        self._alpha_dt = -1.0
        self._alpha = 1.0

    def advance(self, t0: float, dt: float, command: float) -> float:
        """The position at ``t0 + dt`` with ``command`` issued at ``t0`` (due ``dead_time`` later)."""
        queue = self.queue
        queue.append((t0 + self.dead_time, command))
        due = t0 + 1e-9
        while queue and queue[0][0] <= due:
            self.held = queue.popleft()[1]
        t1 = t0 + dt
        end = t1 - 1e-9
        if not (queue and queue[0][0] < end):  # the usual step: the held command all through it
            if abs(dt - self._alpha_dt) > 1e-12:
                self._alpha_dt = dt
                self._alpha = 1.0 - math.exp(-dt / self.tau) if self.tau > 0 else 1.0
            self.position += (self.held - self.position) * self._alpha
            return self.position
        # a command due inside the step: the exact response to each piece of the held command
        tau, position, held, t = self.tau, self.position, self.held, t0
        while queue and queue[0][0] < end:
            due, command = queue.popleft()
            position = held + (position - held) * math.exp(-(due - t) / tau) if tau > 0 else held
            held, t = command, due
        self.position = position = held + (position - held) * math.exp(-(t1 - t) / tau) if tau > 0 else held
        self.held = held
        return position


def steady_state_accel(params: VehicleParams, speed: float, command_pct: float, grade: float = 0.0,
                       gear: Gear = Gear.DRIVE) -> float:
    """The model's acceleration [m/s^2] at ``speed`` once the actuators have settled on a command.

    :param speed: signed speed [m/s]; 0 is taken as just moving in the gear's
        direction (the kinetic value a calibration table wants, not the
        standstill hold, where brakes cancel any net force).
    :param command_pct: pedal command [%]: positive is throttle, negative is brake.
    :param grade: road grade (rise/run).
    """
    throttle = max(command_pct, 0.0)
    brake = max(-command_pct, 0.0)
    theta = math.atan(grade)
    p = params
    m = p.mass_kg
    direction = speed if speed != 0.0 else (-1.0 if gear == Gear.REVERSE else 1.0)
    sign = 1.0 if direction > 0 else -1.0
    active = (_drive_force(p, speed, throttle, gear) - m * p.gravity_mps2 * math.sin(theta)
              - sign * p.drag_coeff * speed * speed)
    friction = (p.brake_gain_n_per_pct * max(brake - p.brake_deadzone_pct, 0.0)
                + p.rolling_coeff * m * p.gravity_mps2 * math.cos(theta))
    return (active - sign * friction) / m


class VehicleModel:
    """Point-mass longitudinal dynamics with lagged pedals, gears and standstill holding.

    :param params: physical parameters.
    :param grade: road grade (rise/run): a constant or a function of position
        [m] or time [s] (see ``grade_input``).
    :param grade_input: whether ``grade`` is called with the position or the time.
    :param speed: initial signed speed [m/s].
    :param position: initial position [m].
    :param gear: initial gear.
    :param brake_pct: initial brake actuator position [%], as if held there already
        (e.g. a car standing on a hill with the brake on).
    """

    def __init__(self, params: VehicleParams | None = None, grade: GradeSource = 0.0,
                 grade_input: Literal["position", "time"] = "position", speed: float = 0.0,
                 position: float = 0.0, gear: Gear | int | str = Gear.DRIVE, brake_pct: float = 0.0) -> None:
        if grade_input not in ("position", "time"):
            raise ValueError(f"grade_input must be 'position' or 'time', got {grade_input!r}")
        self.params = params or VehicleParams()
        self._grade_fn: Callable[[float], float] | None = None if not callable(grade) else grade
        self._grade_const = 0.0 if callable(grade) else float(grade)
        self._grade_by_time = grade_input == "time"
        self.time = 0.0
        self.position = float(position)
        self.speed = float(speed)
        self.accel = 0.0
        self.gear = Gear.parse(gear)
        p = self.params
        self._throttle = _Actuator(p.throttle_dead_time_s, p.throttle_tau_s)
        self._brake = _Actuator(p.brake_dead_time_s, p.brake_tau_s, float(brake_pct))
        self._m = p.mass_kg
        self._mg = p.mass_kg * p.gravity_mps2
        self._k_drag = p.drag_coeff
        self._crr_mg = p.rolling_coeff * self._mg
        self._brake_gain = p.brake_gain_n_per_pct
        self._brake_deadzone = p.brake_deadzone_pct
        self._grade_cache = (math.nan, 0.0, 0.0)  # grade, sin, cos
        self._pitch_cache = (math.nan, 0.0)  # grade, pitch [deg]

    @property
    def throttle_pct(self) -> float:
        """Throttle actuator position [%], after dead time and lag."""
        return self._throttle.position

    @property
    def brake_pct(self) -> float:
        """Brake actuator position [%], after dead time and lag."""
        return self._brake.position

    # -- grade --------------------------------------------------------------

    def grade(self) -> float:
        """Road grade (rise/run) at the current position or time."""
        fn = self._grade_fn
        if fn is None:
            return self._grade_const
        return float(fn(self.time if self._grade_by_time else self.position))

    def pitch_deg(self) -> float:
        """Body pitch [deg] from the grade, nose up positive (no suspension model)."""
        grade = self.grade()
        cached = self._pitch_cache
        if grade != cached[0]:
            cached = self._pitch_cache = (grade, math.degrees(math.atan(grade)))
        return cached[1]

    def steady_state_accel(self, speed: float, command_pct: float, grade: float = 0.0) -> float:
        """See :func:`steady_state_accel`, with this model's parameters and DRIVE."""
        return steady_state_accel(self.params, speed, command_pct, grade)

    # -- state --------------------------------------------------------------

    @property
    def state(self) -> VehicleState:
        """A frozen snapshot of the current state."""
        return VehicleState(self.time, self.position, self.speed, self.accel, self.throttle_pct,
                            self.brake_pct, self.gear, self.grade())

    # -- stepping -----------------------------------------------------------

    def step(self, dt: float, throttle_pct: float, brake_pct: float, gear: Gear | int | None = None) -> None:
        """Advance by ``dt`` [s] with pedal commands [%] (clipped to 0..100) held over the step.

        A command reaches its actuator after the dead time, then through the
        first-order lag (the exact response over the step, also when the
        dead time ends inside it). ``gear`` (None: keep) takes effect at once; PARK locks
        the wheels at once (the pawl, assumed engaged only at standstill).

        :raises ValueError: ``dt`` not positive.
        """
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        if gear is not None and gear != self.gear:
            self.gear = gear if isinstance(gear, Gear) else Gear.parse(gear)
        p = self.params
        t0 = self.time
        throttle_pct = 0.0 if throttle_pct < 0.0 else (100.0 if throttle_pct > 100.0 else throttle_pct)
        brake_pct = 0.0 if brake_pct < 0.0 else (100.0 if brake_pct > 100.0 else brake_pct)

        # Dead time then lag, each pedal exactly over the step (_Actuator)
        throttle = self._throttle.advance(t0, dt, throttle_pct)
        brake = self._brake.advance(t0, dt, brake_pct) - self._brake_deadzone

        v0 = self.speed
        self.time = t0 + dt
        if self.gear == Gear.PARK:
            self.speed = 0.0
            self.accel = -v0 / dt if v0 else 0.0
            return

        grade = self.grade()
        cache = self._grade_cache
        if grade != cache[0]:
            theta = math.atan(grade)
            cache = self._grade_cache = (grade, math.sin(theta), math.cos(theta))
        _, sin_t, cos_t = cache
        m = self._m
        active = _drive_force(p, v0, throttle, self.gear) - self._mg * sin_t
        friction = (self._brake_gain * brake if brake > 0.0 else 0.0) + self._crr_mg * cos_t
        if v0 == 0.0:
            if -friction <= active <= friction:
                self.accel = 0.0  # held by static friction: no rollback
                return
            a = (active - friction) / m if active > 0 else (active + friction) / m
            v1 = a * dt
        else:
            if v0 > 0:
                a = (active - self._k_drag * v0 * v0 - friction) / m
            else:
                a = (active + self._k_drag * v0 * v0 + friction) / m
            v1 = v0 + a * dt
            if (v1 < 0.0) != (v0 < 0.0) and v1 != 0.0:
                # Friction stops the car; it cannot reverse it. The next step
                # decides from standstill whether it moves off the other way.
                v1 = 0.0
        self.speed = v1
        self.accel = (v1 - v0) / dt
        self.position += 0.5 * (v0 + v1) * dt
