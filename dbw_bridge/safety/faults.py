"""DBW_STATUS.FAULT_FLAGS: the fault bits, which role raises which timeout, and which faults stop the car.

The bits are the reference vehicle's contract (``reference-vehicle-can.md``).
The supervisor works with plain ``int`` bit masks on the per-cycle path
(``IntFlag`` arithmetic runs in Python and costs microseconds per cycle);
:class:`Fault` names them for reports, logs and tests.
"""

from __future__ import annotations

import enum
from collections.abc import Callable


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
    TX_CONFLICT = 1 << 11
    CLOCK = 1 << 12
    TRACKING = 1 << 13


#: Which timeout bit a role's staleness raises (roles not listed raise IMPLAUSIBLE).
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
    "cruise_active": Fault.DRIVER_TIMEOUT,
    "target_speed": Fault.TARGET_TIMEOUT,
    "target_accel": Fault.TARGET_TIMEOUT,
    "stop_distance": Fault.TARGET_TIMEOUT,
    "engage_request": Fault.TARGET_TIMEOUT,
    "target_direction": Fault.TARGET_TIMEOUT,
}

TIMEOUTS = (
    Fault.SPEED_TIMEOUT | Fault.GEAR_TIMEOUT | Fault.IMU_TIMEOUT | Fault.DRIVER_TIMEOUT | Fault.TARGET_TIMEOUT
)

#: Faults that stop an engaged bridge (SAFE_STOP). The driver override is handled apart
#: (it hands the car back), and so are CAN_BUS error frames (they only block READY: a noisy
#: bus alone is no reason to brake) and INTERNAL (FAULT).
STOP_FAULTS = (
    TIMEOUTS | Fault.E2E | Fault.GEAR_MISMATCH | Fault.IMPLAUSIBLE | Fault.TX_CONFLICT | Fault.CLOCK | Fault.TRACKING
)

#: Faults that keep the bridge from becoming READY.
READY_BLOCKING = STOP_FAULTS | Fault.CAN_BUS | Fault.DRIVER_OVERRIDE | Fault.INTERNAL


def fault_names(faults: int, sep: str = ",", none: str = "none",
                name: Callable[[Fault], str] | None = None) -> str:
    """The one fault-name formatter: the set bits of ``faults`` by name, lowest bit first, joined by ``sep``.

    ``"SPEED_TIMEOUT,E2E"`` by default; ``none`` for 0; a bit with no :class:`Fault` member is
    ``"bit N"``. Each output keeps its own separator: ``","`` in events and logs, ``"|"`` in a CSV
    cell (replay's signals.csv), ``", "`` in the bench's summary; ``name`` renames the members
    (the daemon's status line: short lower-case names).
    """
    names = []
    for bit in range(max(int(faults), 0).bit_length()):
        if faults >> bit & 1:
            member = _BY_BIT.get(bit)
            names.append(f"bit {bit}" if member is None else name(member) if name is not None else str(member.name))
    return sep.join(names) if names else none


_BY_BIT = {int(f).bit_length() - 1: f for f in Fault}
