"""Tunables of the safety supervisor and the output envelope (the ``safety:`` config section)."""

from __future__ import annotations

from dataclasses import dataclass

from dbw_bridge.params import param


@dataclass(frozen=True, slots=True)
class SafetyConf:
    """Supervisor thresholds, the safe-stop reaction and the final output envelope.

    Defaults are for the reference vehicle (a mid-size car with a brake-by-wire
    pedal in % and a 10 ms command cycle).
    """

    # driver override
    driver_brake_override_pct: float = param(5.0, "[%]", "driver's brake pedal above this is an override")
    driver_throttle_override_pct: float = param(10.0, "[%]", "driver's throttle pedal above this is an override")
    # input plausibility
    max_speed_jump_accel: float = param(
        15.0, "[m/s^2]", "speed change between two reports faster than this is implausible"
    )
    direction_check: bool = param(True, "", "reject a reported DIRECTION inconsistent with the gear")
    # end-to-end
    e2e_error_limit: int = param(3, "[frames]", "consecutive rejected frames of one input message before SAFE_STOP")
    # safe stop
    safe_stop_brake_pct: float = param(40.0, "[%]", "brake level that SAFE_STOP ramps to and holds")
    safe_stop_brake_rate: float = param(100.0, "[%/s]", "brake ramp rate in SAFE_STOP")
    # envelope (after the controller, independent of it)
    max_throttle_pct: float = param(80.0, "[%]", "throttle command ceiling")
    max_brake_pct: float = param(100.0, "[%]", "brake command ceiling")
    throttle_rate_limit: float = param(200.0, "[%/s]", "throttle rise rate limit (falls are immediate)")
    brake_rate_limit: float = param(400.0, "[%/s]", "brake change rate limit while ENGAGED (both directions)")
    # engagement
    target_timeout_periods: float = param(5.0, "[periods]", "target timeout in periods of its message")
    input_timeout_periods: float = param(5.0, "[periods]", "default input timeout in periods of its message")

    def __post_init__(self) -> None:
        for name in (
            "driver_brake_override_pct",
            "driver_throttle_override_pct",
            "safe_stop_brake_pct",
            "max_throttle_pct",
            "max_brake_pct",
        ):
            value = getattr(self, name)
            if not 0.0 <= value <= 100.0:
                raise ValueError(f"{name} must be within 0..100 %, got {value}")
        for name in (
            "max_speed_jump_accel",
            "safe_stop_brake_rate",
            "throttle_rate_limit",
            "brake_rate_limit",
            "target_timeout_periods",
            "input_timeout_periods",
        ):
            if getattr(self, name) <= 0.0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if self.e2e_error_limit < 1:
            raise ValueError(f"e2e_error_limit must be >= 1, got {self.e2e_error_limit}")
        if self.safe_stop_brake_pct > self.max_brake_pct:
            raise ValueError(
                f"safe_stop_brake_pct ({self.safe_stop_brake_pct}) must not exceed max_brake_pct ({self.max_brake_pct})"
            )
