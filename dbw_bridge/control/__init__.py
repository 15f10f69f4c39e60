"""The longitudinal controller: target and chassis state -> acceleration -> throttle and brake.

Pure code (no I/O, no clock): the daemon, the replay tool and the simulator run
it identically. Entry point: ``LonController(conf, table).compute(state, target, dt)``.
"""

from dbw_bridge.control.calibration import CalibrationError, CalibrationTable
from dbw_bridge.control.conf import LonControllerConf, parameter_table_markdown
from dbw_bridge.control.longitudinal import LonController, LonMode, PedalMode
from dbw_bridge.control.pid import PID, PIDBC, PIDIC, PidConf
from dbw_bridge.control.types import (Direction, Gear, LonCommand, LonDebug, LonState,
                                      LonTarget, ProfileTarget, TargetProfile)

__all__ = [
    "CalibrationError", "CalibrationTable", "Direction", "Gear", "LonCommand", "LonController",
    "LonControllerConf", "LonDebug", "LonMode", "LonState", "LonTarget", "PID", "PIDBC",
    "PIDIC", "PedalMode", "PidConf", "ProfileTarget", "TargetProfile", "parameter_table_markdown",
]
