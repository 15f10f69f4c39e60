"""Logs -> time series: which samples count as driven, E2E, sources, missing signals."""

from __future__ import annotations

import numpy as np
import pytest
from paths import REFERENCE_CONFIG

from dbw_bridge.calibrate.conf import CalibrationConf
from dbw_bridge.calibrate.errors import CalibrationDataError
from dbw_bridge.calibrate.extract import extract
from dbw_bridge.canlog import CandumpWriter, Frame
from dbw_bridge.config import load_config
from dbw_bridge.sim._frames import TxMessage, load_codec


def _write_log(path, seconds=10.0, enable_from=3.0, park=(6.0, 7.0), driver_brake=(8.0, 8.5), corrupt_at=None):
    """A hand-made drive at 10 m/s: 20 % throttle enabled from ``enable_from``, PARK and a driver's brake in between."""
    codec = load_codec()
    tx = {name: TxMessage(codec, name) for name in
          ("VEHICLE_SPEED_RPT", "IMU_RPT", "GEAR_RPT", "DRIVER_RPT", "THROTTLE_CMD", "BRAKE_CMD")}
    tx["VEHICLE_SPEED_RPT"].values.update(VEH_SPEED=36.0, DIRECTION=1, SPEED_VALID=1)
    tx["IMU_RPT"].values.update(LONG_ACCEL=0.5, PITCH_ANGLE=0.0, IMU_VALID=1)
    with CandumpWriter(path) as writer:
        for k in range(int(seconds * 100)):
            t = k / 100
            tx["GEAR_RPT"].values["GEAR_STATE"] = 0 if park[0] <= t < park[1] else 3
            pressed = driver_brake[0] <= t < driver_brake[1]
            tx["DRIVER_RPT"].values.update(BRAKE_PEDAL_DRIVER=20.0 if pressed else 0.0, BRAKE_PRESSED=int(pressed))
            enabled = int(t >= enable_from)
            tx["THROTTLE_CMD"].values.update(THROTTLE_PEDAL_CMD=20.0, THROTTLE_ENABLE=enabled)
            tx["BRAKE_CMD"].values.update(BRAKE_PEDAL_CMD=0.0, BRAKE_ENABLE=enabled)
            for name, message in tx.items():
                if name in ("GEAR_RPT", "DRIVER_RPT") and k % 2:
                    continue
                msg = message.frame(t)
                data = bytearray(msg.data)
                if corrupt_at is not None and name == "IMU_RPT" and abs(t - corrupt_at) < 1e-9:
                    data[7] ^= 0xFF
                writer.write(Frame(t, "can0", msg.arbitration_id, bytes(data), False, False, False, False,
                                   False, False))
    return path


@pytest.fixture(scope="module")
def config():
    return load_config(REFERENCE_CONFIG)


def test_only_enabled_fresh_commands_in_drive_without_the_driver_count(tmp_path, config):
    data = extract([_write_log(tmp_path / "a.log")], config, CalibrationConf())
    assert data.command_source == "commands" and data.accel_source == "long_accel"
    [segment] = data.segments
    t = segment.t - segment.t[0]
    assert np.allclose(segment.speed, 10.0) and np.allclose(segment.accel, 0.5)
    driven = segment.driven
    assert not driven[t < 2.99].any() and driven[(t > 3.01) & (t < 5.9)].all()
    assert not driven[(t > 6.01) & (t < 6.99)].any()  # PARK
    assert not driven[(t > 8.01) & (t < 8.49)].any()  # the driver brakes
    assert driven[(t > 7.1) & (t < 7.9)].all() and np.allclose(segment.command[driven], 20.0)


def test_frames_failing_e2e_are_counted_and_skipped(tmp_path, config):
    data = extract([_write_log(tmp_path / "a.log", corrupt_at=4.0)], config, CalibrationConf())
    assert data.rejected == {"IMU_RPT:BAD_CHECKSUM": 1}
    assert len(data.segments) == 1  # one lost frame is no gap


def test_no_enabled_commands(tmp_path, config):
    log = _write_log(tmp_path / "a.log", enable_from=99.0)
    with pytest.raises(CalibrationDataError, match="THROTTLE_ENABLE / BRAKE_CMD.BRAKE_ENABLE = 1"):
        extract([log], config, CalibrationConf())


def test_a_gap_splits_segments(tmp_path, config):
    first = _write_log(tmp_path / "a.log")
    lines = first.read_text().splitlines()
    kept = [line for line in lines if not 4.0 <= float(line[1:line.index(")")]) < 5.0]
    first.write_text("\n".join(kept) + "\n")
    data = extract([first], config, CalibrationConf())
    assert len(data.segments) == 2
