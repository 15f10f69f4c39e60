"""``LonControllerConf``: every tunable of the longitudinal controller, one source of truth.

Field names follow Apollo's ``lon_based_pid_controller`` where Apollo has the
parameter, and Autoware's ``pid_longitudinal_controller`` for the limits
(``max_acc``/``min_acc``, ``max_jerk``/``min_jerk``). Each field carries its
default, unit and description; :func:`parameter_table_markdown` renders them
for ``docs/control.md`` and :meth:`LonControllerConf.from_mapping` builds the
``control:`` section of the YAML config.

The PID and limit defaults are the ``lon_controller_conf`` values of Apollo's
older ``modules/control/conf/control_conf.pb.txt`` (the newest
``lon_based_pid_controller/conf/controller_conf.pb.txt`` ships a different,
vehicle-specific tuning). They are a starting point for a passenger car with
throttle and brake pedals at 100 Hz, not a tuning for the reference vehicle.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from dbw_bridge.control.pid import PidConf  # noqa: F401  (nested confs)
from dbw_bridge.params import check_ranges, from_mapping, markdown_table, param

_INF = math.inf


@dataclass(frozen=True, slots=True)
class LonControllerConf:
    """Configuration of :class:`dbw_bridge.control.longitudinal.LonController`."""

    # sampling and preview
    ts: float = param(
        0.01, "[s]",
        "nominal control period; sets the preview time and the pitch filter design", minimum=1e-4, maximum=1.0)
    preview_window: float = param(
        20.0, "[samples]",
        "preview horizon in control periods (preview time = preview_window * ts)", minimum=0.0)
    enable_speed_station_preview: bool = param(
        False, "[-]",
        "feed the PIDs the preview station and speed errors instead of the current ones")

    # station loop
    station_pid_conf: PidConf = param(
        PidConf(kp=0.2, ki=0.0, kd=0.0, integrator_enable=False, integrator_saturation_level=0.3), "[-]",
        "station PID (in: station error [m], out: speed offset [m/s])")
    station_error_limit: float = param(
        2.0, "[m]",
        "station error clamp before the station PID", minimum=0.0)
    station_reference_leash: float = param(
        0.5, "[m]",
        "the station reference is kept within this distance of the car, as a planner's replan "
        "would, so a lag is not paid back with an overshoot; .inf: Apollo", minimum=0.0)

    # speed loop and gain scheduling
    low_speed_pid_conf: PidConf = param(
        PidConf(kp=2.0, ki=0.3, kd=0.0, integrator_saturation_level=0.3), "[-]",
        "speed PID at or below switch_speed (in: speed error [m/s], out: acceleration [m/s^2])")
    high_speed_pid_conf: PidConf = param(
        PidConf(kp=1.0, ki=0.3, kd=0.0, integrator_saturation_level=0.3), "[-]",
        "speed PID above switch_speed (in: speed error [m/s], out: acceleration [m/s^2])")
    switch_speed: float = param(
        3.0, "[m/s]",
        "low/high speed PID switch speed", minimum=0.0)
    reverse_station_pid_conf: PidConf = param(
        PidConf(kp=0.4, ki=0.1, kd=0.0, integrator_saturation_level=0.5), "[-]",
        "station PID in reverse (in: station error [m], out: speed offset [m/s])")
    reverse_speed_pid_conf: PidConf = param(
        PidConf(kp=0.8, ki=0.3, kd=0.0, integrator_saturation_level=0.5), "[-]",
        "speed PID in reverse (in: speed error [m/s], out: acceleration [m/s^2])")
    speed_controller_input_limit: float = param(
        1.5, "[m/s]",
        "clamp of speed offset + speed error fed to the speed PID", minimum=0.0)

    # delay compensation (opt-in)
    feedforward_lead_time: float = param(
        0.0, "[s]",
        "the feed-forward (the target acceleration) leads by this time: plus this time its rate of change, "
        "low-passed over feedforward_lead_filter_time, for actuators that lag more than the planner's own lead "
        "covers (launches included); it never makes a target acceleration <= 0 ask for more than 0. "
        "0: off (Apollo)", minimum=0.0, maximum=2.0)
    feedforward_lead_filter_time: float = param(
        0.1, "[s]",
        "time constant of the first-order low-pass on the target acceleration's rate of change for "
        "feedforward_lead_time (the rate of a stepped or quantised target is spikes without it)",
        minimum=1e-3, maximum=2.0)

    # slope compensation
    enable_slope_offset: bool = param(
        True, "[-]",
        "add g*sin(filtered pitch) so the flat-road calibration table holds speed on hills "
        "(Apollo's default is false)")
    pitch_filter_cutoff_hz: float = param(
        5.0, "[Hz]",
        "cutoff of the 2nd-order Butterworth pitch filter (Apollo's "
        "pitch_angle_filter_conf.cutoff_freq)", minimum=1e-3)

    # stopping
    max_path_remain_when_stopped: float = param(
        0.3, "[m]",
        "full stop when the stop point is closer than this and the target speed is near zero", minimum=0.0)
    full_stop_path_remain_gain: float = param(
        0.3, "[m]",
        "added to max_path_remain_when_stopped while in a full stop (hysteresis)", minimum=0.0)
    max_abs_speed_when_stopped: float = param(
        0.2, "[m/s]",
        "a target speed at or below this counts as stopped", minimum=0.0)
    standstill_acceleration: float = param(
        -0.3, "[m/s^2]",
        "at a full stop the acceleration command is at most this; the command reported during "
        "standstill", maximum=0.0)

    # standstill hold and launch
    standstill_brake_pct: float = param(
        30.0, "[%]",
        "brake held while the target is stopped and the car stands still; must hold the car on "
        "the steepest slope", minimum=0.0, maximum=100.0)
    standstill_speed: float = param(
        0.1, "[m/s]",
        "the car counts as standing still at or below this speed", minimum=0.0)
    standstill_release_rate: float = param(
        150.0, "[%/s]",
        "rate at which the standstill brake is released on launch while the command still asks "
        "for brake or coasting", minimum=1e-3)

    # calibration lookup
    use_preview_speed_for_table: bool = param(
        False, "[-]",
        "look the table up at the preview speed instead of the current speed")
    throttle_deadzone: float = param(
        0.0, "[%]",
        "minimum throttle while throttling (Apollo's throttle deadzone / minimum action)", minimum=0.0, maximum=100.0)
    brake_deadzone: float = param(
        0.0, "[%]",
        "minimum brake while braking (Apollo's brake deadzone / minimum action)", minimum=0.0, maximum=100.0)

    # pedal switching
    enable_pedal_switch_band: bool = param(
        True, "[-]",
        "switch pedals around the coasting acceleration with a band, hysteresis and dwell; false:"
        " Apollo's sign rule")
    pedal_switch_band: float = param(
        0.15, "[m/s^2]",
        "half-width of the coasting band around the table's coasting acceleration", minimum=0.0)
    pedal_switch_hysteresis: float = param(
        0.05, "[m/s^2]",
        "a pedal stays engaged until the command is this far back inside the band", minimum=0.0)
    pedal_min_dwell_time: float = param(
        0.5, "[s]",
        "minimum time in a pedal mode (throttle, coast, brake) before changing", minimum=0.0)
    pedal_dwell_bypass_margin: float = param(
        0.5, "[m/s^2]",
        "braking needs this far below the band skip the dwell time", minimum=0.0)

    # acceleration and jerk limits
    max_acc: float = param(
        3.0, "[m/s^2]",
        "maximum acceleration command", minimum=0.0)
    min_acc: float = param(
        -5.0, "[m/s^2]",
        "minimum acceleration command (strongest braking)", maximum=0.0)
    max_jerk: float = param(
        2.0, "[m/s^3]",
        "maximum rate of increase of the acceleration command", minimum=1e-3)
    min_jerk: float = param(
        -5.0, "[m/s^3]",
        "maximum rate of decrease of the acceleration command (negative)", maximum=-1e-3)
    enable_pedal_saturation_hold: bool = param(
        True, "[-]",
        "hold the PID integrators while the command is clipped (acceleration or jerk limit, the "
        "table's range, the speed input clamp), in the direction that would wind up")

    # faults and vehicle
    safe_brake_pct: float = param(
        30.0, "[%]",
        "brake commanded on a non-finite input or an unusable gear", minimum=0.0, maximum=100.0)
    safe_acceleration: float = param(
        -2.0, "[m/s^2]",
        "acceleration reported with the safe command", maximum=0.0)
    vehicle_max_speed: float = param(
        40.0, "[m/s]",
        "highest speed the car will be driven at; a calibration table stopping short of it is "
        "warned about", minimum=0.0)

    def __post_init__(self) -> None:
        check_ranges(self)
        for name in ("standstill_acceleration", "safe_acceleration"):
            if getattr(self, name) < self.min_acc:
                raise ValueError(f"{name}: {getattr(self, name)} is below min_acc {self.min_acc}")
        if self.pedal_switch_hysteresis > self.pedal_switch_band:
            raise ValueError(
                f"pedal_switch_hysteresis: {self.pedal_switch_hysteresis} must not exceed "
                f"pedal_switch_band {self.pedal_switch_band}")

    @property
    def preview_time(self) -> float:
        """``preview_window * ts`` [s]."""
        return self.preview_window * self.ts

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any], where: str = "control") -> LonControllerConf:
        """Build from the ``control:`` section of the YAML config.

        Missing keys keep their defaults; a nested PID mapping overrides the
        default PID key by key (``low_speed_pid_conf: {kp: 1.5}`` keeps ``ki``).

        :raises ConfigError: an unknown key (with a suggestion), a wrong type or
            an out-of-range value; the message names the key path, e.g.
            ``control.low_speed_pid_conf.kpp: unknown key (did you mean 'kp'?)``.
        """
        return from_mapping(cls, mapping, where, base=cls())


def parameter_table_markdown() -> str:
    """The Markdown table of every controller parameter: name, default, unit, description."""
    return markdown_table(LonControllerConf)
