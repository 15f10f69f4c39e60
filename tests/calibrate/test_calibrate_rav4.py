"""``calibrate`` on the real RAV4 log: refused before the log is read, with what to map, nothing written.

configs/toyota_rav4.yaml maps no pedals because opendbc's toyota_2017.dbc and the comma2k19 segment give
none (docs/calibration.md, "A real car's log"); the facts that rest on are pinned here against the log's
raw bytes, so a newcomer's question ("why can I not calibrate this car?") keeps a true answer.
"""

from __future__ import annotations

import csv
from pathlib import Path

import pytest
import yaml
from paths import RAV4_DBC, RAV4_FULL, REFERENCE_CONFIG, REPO, RealLog

from dbw_bridge.calibrate.extract import check_config
from dbw_bridge.cli import main
from dbw_bridge.config import load_config
from dbw_bridge.errors import ConfigError

RAV4_CONFIG = REPO / "configs" / "toyota_rav4.yaml"
WHAT_TO_MAP = ("calibration needs the pedal commands that were driven: map outputs.throttle and outputs.brake "
               "(the bridge's command frames) or inputs.driver_throttle_pedal and inputs.driver_brake_pedal (the "
               "car's pedal position reports in percent, for a drive by hand)")


def _errors(capsys: pytest.CaptureFixture[str]) -> list[str]:
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err + captured.out
    return [line for line in captured.err.splitlines() if not line[:4].isdigit()]  # not the log lines


@pytest.mark.parametrize("extra, message", [
    ([], f"{WHAT_TO_MAP}; the config maps none of them"),
    (["--identify"], f"{WHAT_TO_MAP}; the config maps none of them"),
    (["--command-source", "pedals"], "inputs.driver_throttle_pedal: not mapped; --command-source pedals needs "
                                     "the vehicle's throttle and brake pedal reports"),
    (["--command-source", "commands"], "outputs.throttle: not mapped; --command-source commands needs the "
                                       "throttle and brake command messages"),
], ids=["auto", "identify", "pedals", "commands"])
def test_calibrate_on_the_rav4_log_says_what_to_map_and_writes_nothing(real_log: RealLog, tmp_path: Path,
                                                                       capsys, extra, message):
    out = tmp_path / "table.csv"
    out.write_text("previous table\n")
    report = tmp_path / "report"
    code = main(["calibrate", str(real_log.path), "--config", str(RAV4_CONFIG), "--dbc", str(RAV4_DBC),
                 "--out", str(out), "--report", str(report), *extra])
    errors = _errors(capsys)
    assert code == 2, errors
    assert errors == [f"error: {RAV4_CONFIG}: {message}"]
    assert out.read_text() == "previous table\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["table.csv"]  # no report, no twin, no temporary


def test_a_config_with_half_a_pedal_pair_is_told_which_half_it_has(tmp_path: Path):
    """A throttle pedal without its brake pedal is no command source (a table must brake): the error says
    which of the four roles the config has, not that it has none."""
    document = yaml.safe_load(REFERENCE_CONFIG.read_text())
    for key in ("dbc", "calibration"):
        document[key] = str((REFERENCE_CONFIG.parent / document[key]).resolve())
    del document["outputs"]["throttle"], document["outputs"]["brake"], document["inputs"]["driver_brake_pedal"]
    path = tmp_path / "config.yaml"
    path.write_text(yaml.safe_dump(document))
    with pytest.raises(ConfigError) as raised:
        check_config(load_config(path))
    assert str(raised.value) == f"{path}: {WHAT_TO_MAP}; the config maps only inputs.driver_throttle_pedal"


# --- what the log holds (docs/calibration.md and the config's comment quote these) ----------------------

def _raw(log: Path) -> dict[tuple[str, int], list[bytes]]:
    """Payloads by (channel, frame id), read from the candump text by hand (the oracle, not the decoder)."""
    frames: dict[tuple[str, int], list[bytes]] = {}
    for line in log.read_text().splitlines():
        _, channel, frame = line.split()
        can_id, data = frame.split("#")
        frames.setdefault((channel, int(can_id, 16)), []).append(bytes.fromhex(data))
    return frames


@pytest.mark.shared
def test_the_whole_rav4_log_has_no_pedal_position_of_its_dbc(tmp_path: Path, capsys):
    if not RAV4_FULL.path.is_file():
        pytest.skip(f"needs {RAV4_FULL.path} (the whole 60 s RAV4 log; only the workplace's ../shared has it)")
    raw = _raw(RAV4_FULL.path)
    out = tmp_path / "pedals.csv"
    assert main(["decode", str(RAV4_FULL.path), "--dbc", str(RAV4_DBC), "--messages", "BRAKE", "CLUTCH",
                 "GAS_PEDAL_HYBRID", "BRAKE_2", "PCM_CRUISE_2", "ACC_CONTROL", "--out", str(out)]) == 0
    _errors(capsys)
    rows: dict[tuple[str, str], list[dict[str, str]]] = {}
    for row in csv.DictReader(out.open()):
        rows.setdefault((row["channel"], row["message"]), []).append(row)

    # BRAKE (0x0A6, BRAKE_AMOUNT) and CLUTCH (0x361, GAS_PEDAL_ALT): not on either bus
    for can_id, name in ((0x0A6, "BRAKE"), (0x361, "CLUTCH")):
        assert not any(key[1] == can_id for key in raw) and not any(key[1] == name for key in rows)
    # GAS_PEDAL_HYBRID (0x245) and BRAKE_2 (0x230): can1 only, 1,200 frames each (20 Hz), the "pedal" constant
    for can_id, name in ((0x245, "GAS_PEDAL_HYBRID"), (0x230, "BRAKE_2")):
        assert ("can0", can_id) not in raw and len(raw["can1", can_id]) == 1200
        assert ("can0", name) not in rows and len(rows["can1", name]) == 1200
    assert {p[2] for p in raw["can1", 0x245]} == {16}  # start bit 23, 8 bits: byte 2; 16 * 0.005 = 0.08
    assert {r["GAS_PEDAL_HYBRID.GAS_PEDAL"] for r in rows["can1", "GAS_PEDAL_HYBRID"]} == {"0.08"}
    # PCM_CRUISE_2.BRAKE_PRESSED (0x1D3, start bit 3: byte 0, bit 3): 0 in all 1,890 frames of can0
    assert len(raw["can0", 0x1D3]) == 1890 and not any(p[0] & 0x08 for p in raw["can0", 0x1D3])
    assert {r["PCM_CRUISE_2.BRAKE_PRESSED"] for r in rows["can0", "PCM_CRUISE_2"]} == {"0"}
    # ACC_CONTROL.ACCEL_CMD (0x343, bytes 0-1 signed, 0.001 m/s^2): openpilot's request on can0, in m/s^2
    accel = [int.from_bytes(p[:2], "big", signed=True) for p in raw["can0", 0x343]]
    assert len(accel) == RAV4_FULL.acc == 2000 and (min(accel), max(accel)) == (-2364, 872)
    decoded = [float(r["ACC_CONTROL.ACCEL_CMD"]) for r in rows["can0", "ACC_CONTROL"]]
    assert (min(decoded), max(decoded)) == pytest.approx((-2.364, 0.872))
    # frames at IDs the DBC does not describe (GAS_PEDAL / BRAKE_MODULE in opendbc's car-specific DBCs)
    assert len(raw["can0", 0x2C1]) == 1890 and len(raw["can0", 0x224]) == 2487
    assert "BO_ 705 " not in RAV4_DBC.read_text() and "BO_ 548 " not in RAV4_DBC.read_text()
