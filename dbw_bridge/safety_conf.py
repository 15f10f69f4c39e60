"""Tunables of the safety supervisor and the output envelope (the ``safety:`` config section)."""

from __future__ import annotations

from dataclasses import dataclass

from dbw_bridge.params import check_ranges, param


@dataclass(frozen=True, slots=True)
class SafetyConf:
    """Supervisor thresholds, the safe-stop reaction and the final output envelope.

    Defaults are for the reference vehicle (a mid-size car with by-wire pedals
    in % and a 10 ms command cycle).
    """

    # driver override
    driver_brake_override_pct: float = param(
        5.0, "[%]", "driver's brake pedal above this is an override", minimum=0.0, maximum=100.0
    )
    driver_throttle_override_pct: float = param(
        10.0, "[%]", "driver's throttle pedal above this is an override", minimum=0.0, maximum=100.0
    )
    # input plausibility
    max_speed_jump_accel: float = param(
        15.0, "[m/s^2]", "speed change between two reports faster than this is implausible", minimum=0.1
    )
    direction_check: bool = param(True, "[-]", "a reported DIRECTION against the gear is implausible")
    standstill_speed: float = param(
        0.5,
        "[m/s]",
        "at or below it, DIRECTION against the gear (a rollback as the brake releases) is tolerated, and so is, "
        "while ENGAGED, a gear that does not match the target direction (the controller holds the brake until "
        "the driver shifts)",
        minimum=0.0,
    )
    # end-to-end
    e2e_error_limit: int = param(
        3, "[frames]", "consecutive rejected frames of one required input message before SAFE_STOP", minimum=1
    )
    # safe stop
    safe_stop_brake_pct: float = param(
        40.0, "[%]", "brake level that SAFE_STOP ramps to and holds", minimum=0.0, maximum=100.0
    )
    safe_stop_brake_rate: float = param(100.0, "[%/s]", "brake ramp rate in SAFE_STOP", minimum=1.0)
    # envelope (after the controller, independent of it)
    max_throttle_pct: float = param(80.0, "[%]", "throttle command ceiling", minimum=0.0, maximum=100.0)
    max_brake_pct: float = param(100.0, "[%]", "brake command ceiling", minimum=0.0, maximum=100.0)
    throttle_rate_limit: float = param(200.0, "[%/s]", "throttle rise rate limit (falls are immediate)", minimum=1.0)
    brake_rate_limit: float = param(
        400.0, "[%/s]", "brake change rate limit while ENGAGED (both directions)", minimum=1.0
    )
    # timeouts
    target_timeout_periods: float = param(
        5.0, "[periods]", "default target timeout, in periods of its message", minimum=1.0
    )
    input_timeout_periods: float = param(
        5.0, "[periods]", "default input timeout, in periods of its message", minimum=1.0
    )

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.safe_stop_brake_pct > self.max_brake_pct:
            raise ValueError(
                f"safe_stop_brake_pct: {self.safe_stop_brake_pct} must not exceed max_brake_pct {self.max_brake_pct}"
            )
