"""A calibration must not learn from the car's own cruise control (``inputs.cruise_active``).

While a car's cruise control / ACC / openpilot drives, the driver's pedal reports read 0 %: taken as
driven, those samples teach the table that 0 % brakes (the bridge would then under-brake). The drive of
``tests/cruise_drive.py`` holds two stretches where a cruise control brakes the car down from speed, pedals at
0 %. Without the role the table's brake side is wrong; with it those stretches (and
``calibration_fit.cruise_settle_s`` after each) are left out, counted and reported, and the table is the
one the by-hand part alone gives.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
import yaml
from cruise_drive import CRUISE_S, cruise_dbc, cruise_document, cruise_drive
from test_calibrate import map_error  # the fit against the simulated car's map

from dbw_bridge.calibrate import CalibrationConf, CalibrationDataError, calibrate
from dbw_bridge.calibrate.extract import extract
from dbw_bridge.calibrate.report import gap_warnings, report_text, summary
from dbw_bridge.canlog import CandumpWriter, Frame
from dbw_bridge.cli import main
from dbw_bridge.config import INPUT_ROLES, REQUIRED_BY_DEFAULT, config_from_mapping
from dbw_bridge.errors import ConfigError
from dbw_bridge.sim._frames import TxMessage, load_codec
from dbw_bridge.sim.vehicle_model import VehicleParams

#: The grid of the by-hand drive (speeds 0-25 m/s), as the pedal-report test of test_calibrate.py uses.
CONF = CalibrationConf(speed_bin_edges_mps=(0.0, 5.0, 10.0, 15.0, 20.0, 25.0), min_samples_per_cell=20)
DT = CONF.sample_period_s
#: Decelerations the controller asks for in town [m/s^2], where the cruise control's braking lands.
DECELERATIONS = (-1.5, -1.0, -0.5)


def _stamp(line: str) -> float:
    return float(line[1:line.index(")")])


def _cut(source: Path, target: Path, keep) -> Path:
    """``source``'s lines whose time stamp ``keep`` accepts, into ``target``."""
    target.write_text("".join(line + "\n" for line in source.read_text().splitlines() if keep(_stamp(line))))
    return target


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    folder = tmp_path_factory.mktemp("cruise")
    dbc = cruise_dbc(folder)
    log = folder / "bus.log"
    windows = cruise_drive(log, dbc)
    settle = CONF.cruise_settle_s
    by_hand = _cut(log, folder / "by_hand.log",
                   lambda t: not any(a <= t < b + settle for a, b in windows))  # the cruise stretches cut out
    return {"dbc": dbc, "log": log, "windows": windows, "by_hand": by_hand, "folder": folder}


def _config(drive, mapped: bool):
    return config_from_mapping(cruise_document(drive["dbc"], mapped=mapped), "cruise.yaml")


@pytest.fixture(scope="module")
def fits(drive):
    """The table without the role, with it, and of the by-hand part alone."""
    return {
        "unguarded": calibrate([drive["log"]], _config(drive, mapped=False), CONF),
        "guarded": calibrate([drive["log"]], _config(drive, mapped=True), CONF),
        "by_hand": calibrate([drive["by_hand"]], _config(drive, mapped=False), CONF),
    }


def _truth_command(speed: float, accel: float) -> float:
    """The command [%] at which the simulated car's steady acceleration is ``accel`` (bisection on the model)."""
    from dbw_bridge.sim.vehicle_model import steady_state_accel

    low, high = -100.0, 100.0
    for _ in range(60):
        mid = 0.5 * (low + high)
        low, high = (mid, high) if steady_state_accel(VehicleParams(), speed, mid) < accel else (low, mid)
    return 0.5 * (low + high)


# --- the table ----------------------------------------------------------------------------------------------


def test_without_the_role_the_cruise_controls_braking_is_learnt_as_coasting(fits):
    """The proof that the guard is needed: where the cruise control braked (12.5 to 22.5 m/s), the unguarded
    table asks for less brake than the car needs, at -0.5 m/s^2 none at all (it opens the throttle)."""
    unguarded, by_hand = fits["unguarded"], fits["by_hand"]
    assert unguarded.command_source == "pedals"
    for speed in (12.5, 17.5, 22.5):
        truth = {a: _truth_command(speed, a) for a in DECELERATIONS}
        assert by_hand.table.lookup(speed, -0.5) < 0.0 and truth[-0.5] < -4.0  # it takes brake
        assert unguarded.table.lookup(speed, -0.5) > 0.0, speed  # throttle for a deceleration
        assert unguarded.table.lookup(speed, -1.0) > truth[-1.0] + 1.5, speed  # too little brake (2 to 3.4 %)


def test_with_the_role_the_table_is_the_by_hand_drives(fits):
    guarded, by_hand = fits["guarded"], fits["by_hand"]
    assert guarded.table.speeds == by_hand.table.speeds
    for speed in guarded.table.speeds:
        for accel in DECELERATIONS:
            # the by-hand table and the guarded one rest on the same samples (bar the edges of the cut)
            assert guarded.table.lookup(speed, accel) == pytest.approx(by_hand.table.lookup(speed, accel), abs=0.5)
            # and both are the car's: the pedal-report fit's tolerance (test_calibrate.py: 5 % RMS of the map)
            assert guarded.table.lookup(speed, accel) == pytest.approx(_truth_command(speed, accel), abs=2.5)
    assert map_error(guarded).rms_pct < 5.0
    assert map_error(fits["unguarded"]).rms_pct > map_error(guarded).rms_pct


def test_the_left_out_seconds_are_counted_by_reason(fits, drive):
    left = fits["guarded"].cruise
    windows = drive["windows"]
    assert len(windows) == 2 and all(b - a == CRUISE_S for a, b in windows)
    # every sample of the two 16 s windows was driven (pedals 0 %, in drive, moving), each followed by 2 s
    assert left.active_s == pytest.approx(2 * CRUISE_S, abs=3 * DT)
    assert left.settling_s == pytest.approx(2 * CONF.cruise_settle_s, abs=3 * DT)
    assert left.unknown_s <= 0.05  # before the first CRUISE_RPT frame only
    assert left.total_s == pytest.approx(left.active_s + left.settling_s + left.unknown_s)
    assert fits["unguarded"].cruise is None
    assert fits["guarded"].driven == pytest.approx(fits["unguarded"].driven - round(left.total_s / DT), abs=2)


def test_the_report_and_the_summary_say_what_was_left_out_and_why(fits):
    guarded = fits["guarded"]
    line = next(line for line in summary(guarded) if line.startswith("cruise control"))
    left = guarded.cruise
    assert line == (f"cruise control (inputs.cruise_active): {left.total_s:.1f} s of driven samples left out: "
                    f"{left.active_s:.1f} s while it drove, {left.settling_s:.1f} s settling after it "
                    f"(calibration_fit.cruise_settle_s {CONF.cruise_settle_s:g} s), {left.unknown_s:.1f} s "
                    "without a fresh report")
    assert line in report_text(guarded)
    assert not [w for w in gap_warnings(guarded) if "cruise" in w]


def test_without_the_role_a_drive_from_the_pedals_is_warned_about(fits):
    warnings = [w for w in gap_warnings(fits["unguarded"]) if "cruise" in w]
    assert warnings == ["inputs.cruise_active is not mapped: nothing tells calibration when the car's own "
                        "cruise control (ACC, openpilot) drove, and pedal reports of 0 % under it count as "
                        "coasting (docs/calibration.md, \"A real car's log\")"]
    assert f"- {warnings[0]}\n" in report_text(fits["unguarded"])
    assert not [line for line in summary(fits["unguarded"]) if line.startswith("cruise control")]


def test_the_cli_prints_the_left_out_seconds_and_the_warning(drive, tmp_path, capsys):
    for mapped in (True, False):
        config = tmp_path / f"cruise_{mapped}.yaml"
        config.write_text(yaml.safe_dump(cruise_document(drive["dbc"], mapped=mapped)))
        params = tmp_path / "params.yaml"
        params.write_text(yaml.safe_dump({"calibration_fit": {"speed_bin_edges_mps": list(CONF.speed_bin_edges_mps),
                                                              "min_samples_per_cell": 20}}))
        out = tmp_path / f"table_{mapped}.csv"
        assert main(["calibrate", str(drive["log"]), "--config", str(config), "--params", str(params),
                     "--out", str(out), "--report", str(tmp_path / f"report_{mapped}")]) == 0
        stdout = capsys.readouterr().out
        if mapped:
            assert "cruise control (inputs.cruise_active): 36.0 s of driven samples left out: 32.0 s while it " \
                   "drove, 4.0 s settling after it" in stdout
            assert "inputs.cruise_active is not mapped" not in stdout
        else:
            assert "  inputs.cruise_active is not mapped: nothing tells calibration" in stdout
            assert "cruise control (inputs.cruise_active)" not in stdout
        text = (tmp_path / f"report_{mapped}" / "report.txt").read_text()
        assert ("cruise control (inputs.cruise_active): 36.0 s" in text) is mapped
        assert ("inputs.cruise_active is not mapped" in text) is not mapped


# --- hand-made logs: the exact windows, both sources, everything left out -------------------------------------


def _hand_made(path: Path, dbc: Path, cruise: tuple[float, float] | None, seconds: float = 10.0,
               commands: bool = False, cruise_frames: bool = True) -> Path:
    """10 m/s in drive for ``seconds``: the driver's throttle at 20 % (or, with ``commands``, our bridge's
    THROTTLE_CMD at 20 %, enabled), CRUISE_ACTIVE set in ``[cruise)``; frames every 10 ms (reports 20 ms)."""
    codec = load_codec(dbc)
    names = ["VEHICLE_SPEED_RPT", "GEAR_RPT", "DRIVER_RPT"] + (["THROTTLE_CMD", "BRAKE_CMD"] if commands else [])
    tx = {name: TxMessage(codec, name) for name in names + (["CRUISE_RPT"] if cruise_frames else [])}
    tx["VEHICLE_SPEED_RPT"].values.update(VEH_SPEED=36.0, DIRECTION=1, SPEED_VALID=1)
    tx["GEAR_RPT"].values["GEAR_STATE"] = 3
    if commands:
        tx["THROTTLE_CMD"].values.update(THROTTLE_PEDAL_CMD=20.0, THROTTLE_ENABLE=1)
        tx["BRAKE_CMD"].values.update(BRAKE_PEDAL_CMD=0.0, BRAKE_ENABLE=1)
    else:
        tx["DRIVER_RPT"].values["THROTTLE_PEDAL_DRIVER"] = 20.0
    with CandumpWriter(path) as writer:
        for k in range(round(seconds * 100)):
            t = k / 100
            if cruise_frames:
                tx["CRUISE_RPT"].values["CRUISE_ACTIVE"] = int(cruise is not None and cruise[0] <= t < cruise[1])
            for name, message in tx.items():
                if name in ("GEAR_RPT", "DRIVER_RPT", "CRUISE_RPT") and k % 2:
                    continue
                msg = message.frame(t)
                writer.write(Frame(t, "can0", msg.arbitration_id, bytes(msg.data), False, False, False, False,
                                   False, False))
    return path


@pytest.mark.parametrize("source", ["pedals", "commands"])
def test_the_window_and_its_settling_are_not_driven_whatever_the_command_source(tmp_path, source):
    """Our own command frames too: while the car's cruise control drives, they are not what drives it."""
    dbc = cruise_dbc(tmp_path)
    log = _hand_made(tmp_path / "a.log", dbc, cruise=(3.0, 5.0), commands=source == "commands")
    config = config_from_mapping(cruise_document(dbc), "cruise.yaml")
    data = extract([log], config, CONF, command_source=source)
    assert data.command_source == source
    [segment] = data.segments
    t = segment.t
    settle = CONF.cruise_settle_s
    assert segment.driven[(t > 0.05) & (t < 2.99)].all()
    assert not segment.driven[(t > 3.01) & (t < 4.99)].any()  # set
    assert not segment.driven[(t > 5.01) & (t < 5.0 + settle - 0.01)].any()  # settling
    assert segment.driven[(t > 5.0 + settle + 0.01) & (t < 9.98)].all()
    assert data.cruise.active_s == pytest.approx(2.0, abs=0.025)
    assert data.cruise.settling_s == pytest.approx(settle, abs=0.025)


def test_a_shorter_settle_time(tmp_path):
    dbc = cruise_dbc(tmp_path)
    log = _hand_made(tmp_path / "a.log", dbc, cruise=(3.0, 5.0))
    conf = CalibrationConf(cruise_settle_s=0.5)
    data = extract([log], config_from_mapping(cruise_document(dbc), "cruise.yaml"), conf)
    [segment] = data.segments
    assert not segment.driven[(segment.t > 5.01) & (segment.t < 5.49)].any()
    assert segment.driven[(segment.t > 5.51) & (segment.t < 9.98)].all()
    assert data.cruise.settling_s == pytest.approx(0.5, abs=0.025)


def test_the_settling_counts_from_the_cruise_controls_end_even_in_a_gap_of_the_speed(tmp_path):
    """The cruise control on and off while the speed reports are silent (0.8 s: a gap, two segments): the
    samples after the gap are within the settle time all the same."""
    dbc = cruise_dbc(tmp_path)
    log = _hand_made(tmp_path / "a.log", dbc, cruise=(3.2, 3.6))
    speed_id = f"{load_codec(dbc).message('VEHICLE_SPEED_RPT').frame_id:03X}#"
    lines = [line for line in log.read_text().splitlines() if not (speed_id in line and 3.0 < _stamp(line) < 3.8)]
    log.write_text("".join(line + "\n" for line in lines))
    data = extract([log], config_from_mapping(cruise_document(dbc), "cruise.yaml"), CONF)
    assert len(data.segments) == 2
    after = data.segments[1]
    end = 3.6 + CONF.cruise_settle_s
    assert not after.driven[after.t < end - 0.01].any() and after.driven[(after.t > end + 0.01) & (after.t < 9.98)].all()
    assert data.cruise.active_s == 0.0  # no sample on the grid while it drove
    assert data.cruise.settling_s == pytest.approx(end - 3.8, abs=0.025)


def test_silent_cruise_reports_are_left_out_and_settled_after(tmp_path):
    """CRUISE_RPT silent for a second: past the role's timeout nothing says the cruise control was off."""
    dbc = cruise_dbc(tmp_path)
    log = _hand_made(tmp_path / "a.log", dbc, cruise=None)
    cruise_id = f"{load_codec(dbc).message('CRUISE_RPT').frame_id:03X}#"
    lines = [line for line in log.read_text().splitlines() if not (cruise_id in line and 3.0 <= _stamp(line) < 4.0)]
    log.write_text("".join(line + "\n" for line in lines))
    config = config_from_mapping(cruise_document(dbc), "cruise.yaml")
    timeout = config.inputs["cruise_active"].timeout
    data = extract([log], config, CONF)
    [segment] = data.segments
    stale, back = 2.98 + timeout, 4.0
    assert segment.driven[segment.t < stale - 0.01].all()
    assert not segment.driven[(segment.t > stale + 0.01) & (segment.t < back + CONF.cruise_settle_s - 0.01)].any()
    assert segment.driven[(segment.t > back + CONF.cruise_settle_s + 0.01) & (segment.t < 9.98)].all()
    assert (data.cruise.active_s, data.cruise.unknown_s, data.cruise.settling_s) == pytest.approx(
        (0.0, back - stale, CONF.cruise_settle_s), abs=0.025)


def test_a_log_driven_by_the_cruise_control_throughout_is_a_data_error(tmp_path, capsys):
    dbc = cruise_dbc(tmp_path)
    log = _hand_made(tmp_path / "a.log", dbc, cruise=(0.0, math.inf))
    config = config_from_mapping(cruise_document(dbc), "cruise.yaml")
    with pytest.raises(CalibrationDataError) as error:
        extract([log], config, CONF)
    assert str(error.value) == (
        f"{log}: every driven sample is left out for the car's own cruise control (inputs.cruise_active, "
        "CRUISE_RPT.CRUISE_ACTIVE): 10.0 s (10.0 s while it drove, 0.0 s settling after it, 0.0 s without a "
        "fresh report); calibration needs a drive by hand or by the bridge with the cruise control off")
    config_file = tmp_path / "cruise.yaml"
    config_file.write_text(yaml.safe_dump(cruise_document(dbc)))
    out = tmp_path / "t.csv"
    assert main(["calibrate", str(log), "--config", str(config_file), "--out", str(out)]) == 2
    assert "every driven sample is left out for the car's own cruise control" in capsys.readouterr().err
    assert not out.exists()


def test_a_mapped_role_without_reports_leaves_everything_out(tmp_path):
    """No CRUISE_RPT in the log: nothing says the cruise control was off, so nothing counts as driven."""
    dbc = cruise_dbc(tmp_path)
    log = _hand_made(tmp_path / "a.log", dbc, cruise=None, cruise_frames=False)
    config = config_from_mapping(cruise_document(dbc), "cruise.yaml")
    with pytest.raises(CalibrationDataError, match=r"0\.0 s while it drove, 0\.0 s settling after it, 10\.0 s "
                                                   r"without a fresh report"):
        extract([log], config, CONF)
    # without the role the same log calibrates as before (the 20 % throttle is driven)
    assert extract([log], config_from_mapping(cruise_document(dbc, mapped=False), "c.yaml"), CONF).driven_samples


def test_a_log_without_cruise_control_loses_nothing(tmp_path):
    dbc = cruise_dbc(tmp_path)
    log = _hand_made(tmp_path / "a.log", dbc, cruise=None)
    guarded = extract([log], config_from_mapping(cruise_document(dbc), "cruise.yaml"), CONF)
    unguarded = extract([log], config_from_mapping(cruise_document(dbc, mapped=False), "c.yaml"), CONF)
    assert guarded.driven_samples == unguarded.driven_samples == 1000  # the first report comes with the first speed
    assert guarded.cruise.active_s == guarded.cruise.settling_s == 0.0


# --- the role and the parameter -------------------------------------------------------------------------------


def test_the_role_is_an_optional_flag(tmp_path):
    assert INPUT_ROLES["cruise_active"] == "flag" and "cruise_active" not in REQUIRED_BY_DEFAULT
    config = config_from_mapping(cruise_document(cruise_dbc(tmp_path)), "cruise.yaml")
    cfg = config.inputs["cruise_active"]
    assert (cfg.message, cfg.signals, cfg.si_unit, cfg.required) == ("CRUISE_RPT", ("CRUISE_ACTIVE",), "", False)
    assert cfg.timeout == pytest.approx(config.safety.input_timeout_periods * 0.02)


def test_the_role_on_a_float_signal_is_refused(tmp_path):
    dbc = cruise_dbc(tmp_path)
    text = dbc.read_text().replace(' SG_ CRUISE_ACTIVE : 0|1@1+ (1,0) [0|1] "" DBW_BRIDGE',
                                   ' SG_ CRUISE_ACTIVE : 0|32@1+ (1,0) [0|1] "" DBW_BRIDGE')
    text += "\nSIG_VALTYPE_ 260 CRUISE_ACTIVE : 1;\n"
    dbc.write_text(text)
    with pytest.raises(ConfigError, match="inputs.cruise_active: CRUISE_RPT.CRUISE_ACTIVE is an IEEE float signal"):
        config_from_mapping(cruise_document(dbc), "cruise.yaml")


@pytest.mark.parametrize("value", [-0.1, 30.5, math.nan])
def test_the_settle_time_is_checked(value):
    with pytest.raises(ValueError, match="cruise_settle_s"):
        CalibrationConf(cruise_settle_s=value)
    with pytest.raises(ConfigError, match="calibration_fit.cruise_settle_s"):
        CalibrationConf.from_mapping({"cruise_settle_s": value})
