"""The longitudinal controller: target and chassis state -> acceleration -> throttle and brake.

Pure code (no I/O, no clock): the daemon, the replay tool and the simulator run
it identically. Entry point: ``LonController(conf, table).compute(state, target, dt)``.

The names below are imported from their modules on first use (PEP 562): a process that needs
only the config's parts (``replay --decode-only`` loads a config: ``conf`` and ``calibration``)
does not pay for the controller's (about 10 ms of start-up, ``python -X importtime``).
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from dbw_bridge.control.calibration import CalibrationError, CalibrationTable
    from dbw_bridge.control.conf import LonControllerConf, parameter_table_markdown
    from dbw_bridge.control.longitudinal import LonController, LonMode, PedalMode
    from dbw_bridge.control.pid import PID, PIDBC, PIDIC, PidConf
    from dbw_bridge.control.types import (Direction, Gear, LonCommand, LonDebug, LonState,
                                          LonTarget, ProfileTarget, TargetProfile)

#: name -> the module of this package that defines it
_WHERE = {
    "CalibrationError": "calibration", "CalibrationTable": "calibration",
    "LonControllerConf": "conf", "parameter_table_markdown": "conf",
    "LonController": "longitudinal", "LonMode": "longitudinal", "PedalMode": "longitudinal",
    "PID": "pid", "PIDBC": "pid", "PIDIC": "pid", "PidConf": "pid",
    "Direction": "types", "Gear": "types", "LonCommand": "types", "LonDebug": "types", "LonState": "types",
    "LonTarget": "types", "ProfileTarget": "types", "TargetProfile": "types",
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    module = _WHERE.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))
