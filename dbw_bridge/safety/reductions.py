"""What a config may switch off only knowingly: unprotected or optional safety inputs.

A config that leaves a safety input without end-to-end protection (or with a
checksum and no counter, which cannot tell a new frame from a repeated one),
or makes one optional, or drives the pedals without any input telling the
bridge that the driver brakes, or switches a plausibility check off, reduces
what the supervisor can detect. That is allowed
(a real car's DBC may offer no checksum) but only with an acknowledgement in
the config, naming each reduction::

    acknowledge:
      e2e_none: [WHEEL_SPEEDS, GEAR_PACKET]    # messages carrying safety inputs, e2e: none
      e2e_checksum_only: [SPEED]               # ... with a scheme without a counter (e2e: toyota)
      optional_inputs: [pitch]                 # safety inputs with required: false (or absent)
      checks_off: [direction_check]            # safety.direction_check: false

and every start logs each acknowledged reduction as a warning.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from typing import Any

from dbw_bridge.e2e import make_scheme

#: Inputs whose loss or corruption is a hazard: the car's motion, the planner's request, the driver.
SAFETY_INPUTS = (
    "speed", "gear", "target_speed", "engage_request",
    "brake_pressed", "driver_brake_pedal", "driver_throttle_pedal", "disengage_button",
)
#: At least one of these tells the bridge that the driver brakes (the override that matters most).
DRIVER_BRAKE_INPUTS = ("brake_pressed", "driver_brake_pedal")
#: The acknowledgement keys.
KEYS = ("e2e_none", "e2e_checksum_only", "optional_inputs", "checks_off")


@dataclass(frozen=True, slots=True)
class Reduction:
    """One reduction of the supervisor's coverage that needs an acknowledgement."""

    key: str  # one of KEYS
    name: str  # the message or the role to list under ``acknowledge.<key>``
    where: str  # the config key that makes it, e.g. "messages.WHEEL_SPEEDS.e2e"
    detail: str  # what is lost, for the error and the warning


def find_reductions(inputs: Mapping[str, Any], messages: Mapping[str, Any], drives: bool,
                    direction_check: bool = True) -> list[Reduction]:
    """Every reduction of a resolved config (``inputs``/``messages`` as in ``BridgeConfig``).

    ``drives``: the config has pedal outputs (it can put throttle on a car); ``direction_check``: the
    safety config's switch of the direction-against-gear check.
    """
    found: list[Reduction] = []
    for name, message in messages.items():
        carried = sorted(role for role, cfg in inputs.items()
                         if cfg.message == name and (cfg.required or role in SAFETY_INPUTS))
        if not carried:
            continue
        if message.e2e == "none":
            found.append(Reduction("e2e_none", name, f"messages.{name}.e2e",
                                   f"{name} carries {', '.join(carried)} without end-to-end protection "
                                   "(a corrupted or replayed frame is taken as it is)"))
        elif make_scheme(message.e2e, message.length, **message.e2e_options).counter_modulus is None:
            found.append(Reduction("e2e_checksum_only", name, f"messages.{name}.e2e",
                                   f"{name} carries {', '.join(carried)} with a checksum and no counter "
                                   f"(e2e: {message.e2e}; a sender stuck repeating its last frame keeps them "
                                   "fresh, a replayed frame is taken as new)"))
    for role in SAFETY_INPUTS:
        cfg = inputs.get(role)
        if cfg is not None and not cfg.required:
            found.append(Reduction("optional_inputs", role, f"inputs.{role}.required",
                                   f"{role} is optional: when it stops, the bridge drives on without it"))
    if drives and not any(role in inputs for role in DRIVER_BRAKE_INPUTS):
        found.append(Reduction("optional_inputs", "brake_pressed", "inputs",
                               "no driver brake input (brake_pressed or driver_brake_pedal): the bridge cannot "
                               "see the driver braking"))
    if not direction_check and "direction" in inputs:
        found.append(Reduction("checks_off", "direction_check", "safety.direction_check",
                               "DIRECTION is not checked against the gear (a car rolling against its gear, or a "
                               "wrong DIRECTION report, is not seen)"))
    return found


def unacknowledged(reductions: Iterable[Reduction], acknowledged: Mapping[str, Iterable[str]]) -> list[Reduction]:
    """The reductions not listed under their ``acknowledge`` key."""
    return [r for r in reductions if r.name not in set(acknowledged.get(r.key, ()))]
