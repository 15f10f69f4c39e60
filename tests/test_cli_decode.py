"""``dbw-bridge decode``: a recorded log as CSV (the config's roles, or any message of a DBC, checked
against cantools), errors with file:line."""

from __future__ import annotations

import csv
import io
import math

import pytest

from paths import REFERENCE_CONFIG, REPO
from reference_car import Harness, load_reference_config

from dbw_bridge.bridge import Bridge
from dbw_bridge.cli import main

RAV4_CONFIG = REPO / "configs" / "toyota_rav4.yaml"


def write_reference_log(path, seconds=0.2, corrupt_at=None):
    """A candump -L log of the scripted reference car (cantools-built frames)."""
    h = Harness(Bridge(load_reference_config()))
    h.inputs.VEH_SPEED = 36.0
    lines = []
    t = 0.0
    names = ["VEHICLE_SPEED_RPT", "GEAR_RPT", "LON_TARGET"]
    for k in range(round(seconds / 0.01)):
        h.t = t = round(1000.0 + k * 0.01, 6)
        for name in names:
            frame = h.frame(name)
            data = bytearray(frame.data)
            if corrupt_at is not None and k == corrupt_at and name == "VEHICLE_SPEED_RPT":
                data[0] ^= 0x01
            lines.append(f"({t:.6f}) can0 {frame.arbitration_id:03X}#{data.hex().upper()}")
    path.write_text("\n".join(lines) + "\n")


def rows(text):
    return list(csv.DictReader(io.StringIO(text)))


def test_decode_reference_log_to_csv(tmp_path, capsys):
    log = tmp_path / "car.log"
    write_reference_log(log, corrupt_at=5)
    out = tmp_path / "signals.csv"
    assert main(["decode", str(log), "--config", str(REFERENCE_CONFIG), "--out", str(out)]) == 0
    text = out.read_text()
    assert text.splitlines()[0] == "timestamp,channel,message,e2e," + ",".join(load_reference_config().inputs)
    table = rows(text)
    assert len(table) == 60  # one row per frame
    speeds = [r for r in table if r["message"] == "VEHICLE_SPEED_RPT" and r["e2e"] == "OK"]
    assert len(speeds) == 19  # 20 frames, one corrupted
    assert all(float(r["speed"]) == pytest.approx(10.0) for r in speeds)  # 36 km/h
    assert all(r["target_speed"] == "" for r in speeds)  # another message's role
    (bad,) = [r for r in table if r["e2e"] == "BAD_CHECKSUM"]
    assert bad["timestamp"] == "1000.050000" and bad["channel"] == "can0"
    assert bad["speed"] == bad["speed_valid"] == bad["direction"] == ""
    assert {r["gear"] for r in table if r["message"] == "GEAR_RPT"} == {"drive"}


def test_decode_is_replay_decode_only(tmp_path):
    """One table: ``decode --config`` writes what ``replay --decode-only`` writes into signals.csv."""
    log = tmp_path / "car.log"
    write_reference_log(log, corrupt_at=3)
    assert main(["decode", str(log), "--config", str(REFERENCE_CONFIG), "--out", str(tmp_path / "d.csv")]) == 0
    assert main(["replay", str(log), "--config", str(REFERENCE_CONFIG), "--decode-only", "--no-progress",
                 "--out", str(tmp_path / "r")]) == 0
    assert (tmp_path / "d.csv").read_bytes() == (tmp_path / "r" / "signals.csv").read_bytes()


def _cantools_rows(dbc, log, names=None):
    """The oracle: cantools' decode_message of every frame of the DBC's messages (all, or ``names``)."""
    import can
    import cantools

    db = cantools.database.load_file(str(dbc))
    wanted = {m.frame_id: m for m in db.messages if names is None or m.name in names}
    result = []
    for msg in can.LogReader(str(log)):
        message = wanted.get(msg.arbitration_id)
        if message is not None:
            try:
                values = message.decode(msg.data, decode_choices=False)
            except Exception:  # noqa: BLE001 - a multiplexer value without a page
                values = None
            result.append((f"{msg.timestamp:.6f}", message.name, values))
    return result


def _same_as_cantools(table, expected):
    assert len(table) == len(expected)
    for row, (stamp, name, values) in zip(table, expected):
        assert (row["timestamp"], row["message"]) == (stamp, name)
        mine = {k.split(".", 1)[1]: v for k, v in row.items() if k.startswith(name + ".") and v != ""}
        if values is None:
            assert row["e2e"] == "NO_PAGE" and mine == {}
            continue
        assert row["e2e"] == "NOT_PROTECTED"
        assert set(mine) == set(values), name
        for signal, value in values.items():
            assert float(mine[signal]) == pytest.approx(float(value), rel=1e-12, abs=1e-12), (signal, mine[signal])
            if isinstance(value, int):
                assert mine[signal] == str(value)


def test_decode_any_message_of_a_dbc_as_cantools(tmp_path):
    log = tmp_path / "car.log"
    write_reference_log(log, seconds=0.1)
    out = tmp_path / "all.csv"
    dbc = REPO / "dbc" / "dbw_reference.dbc"
    assert main(["decode", str(log), "--dbc", str(dbc), "--out", str(out)]) == 0
    table = rows(out.read_text())
    assert "VEHICLE_SPEED_RPT.VEH_SPEED" in table[0]
    _same_as_cantools(table, _cantools_rows(dbc, log))
    assert main(["decode", str(log), "--dbc", str(dbc), "--messages", "GEAR_RPT", "0x100", "--out", str(out)]) == 0
    table = rows(out.read_text())
    assert {r["message"] for r in table} == {"GEAR_RPT", "VEHICLE_SPEED_RPT"}
    _same_as_cantools(table, _cantools_rows(dbc, log, {"GEAR_RPT", "VEHICLE_SPEED_RPT"}))


def test_decode_multiplexed_and_float_messages_as_cantools(tmp_path):
    import random
    import struct

    rng = random.Random(7)
    dbc = REPO / "tests" / "data" / "features.dbc"
    lines = []
    for k in range(400):
        frame_id = rng.choice([0x100, 0x101, 0x102, 0x103, 0x104, 0x106])
        data = bytearray(rng.getrandbits(8) for _ in range(8))
        if frame_id == 0x100:
            data[0] = (data[0] & 0xF0) | rng.choice([0, 1, 2, 3, 4, 7])  # 7: no such page
        if frame_id == 0x103 and k % 5 == 0:
            data[:4] = struct.pack("<f", rng.choice([float("nan"), float("inf"), -0.0]))
        lines.append(f"({1000 + k / 100:.6f}) can0 {frame_id:03X}#{data.hex().upper()}")
    log = tmp_path / "features.log"
    log.write_text("\n".join(lines) + "\n")
    out = tmp_path / "features.csv"
    names = ["STATUS_PAGES", "BE_PAGES", "NESTED", "FLOATS", "DOUBLE_LE", "FLOAT_PAGES"]
    assert main(["decode", str(log), "--dbc", str(dbc), "--messages", *names, "--out", str(out)]) == 0
    table = rows(out.read_text())
    expected = _cantools_rows(dbc, log, set(names))
    assert any(values is None for _, _, values in expected)  # pages without a page
    for row, (_, _, values) in zip(table, expected):  # NaN and infinities as Python writes them
        for signal, value in (values or {}).items():
            if isinstance(value, float) and not math.isfinite(value):
                assert row[f"{row['message']}.{signal}"] == repr(value)
                values[signal] = 0.0
                row[f"{row['message']}.{signal}"] = "0.0"
    _same_as_cantools(table, expected)


def test_decode_needs_a_config_or_a_dbc(tmp_path, capsys):
    log = tmp_path / "car.log"
    write_reference_log(log, seconds=0.02)
    assert main(["decode", str(log)]) == 2
    assert capsys.readouterr().err.startswith("error: --config: give --config FILE")  # one sentence, not a tuple
    assert main(["decode", str(log), "--dbc", str(REPO / "dbc" / "dbw_reference.dbc"), "--messages", "NOPE"]) == 2
    assert "NOPE" in capsys.readouterr().err


def test_decode_bad_line_names_file_and_line(tmp_path, capsys):
    log = tmp_path / "bad.log"
    write_reference_log(log, seconds=0.02)
    text = log.read_text().splitlines()
    text.insert(2, "(1000.0) can0 100#ZZ")
    log.write_text("\n".join(text) + "\n")
    out = tmp_path / "signals.csv"
    assert main(["decode", str(log), "--config", str(REFERENCE_CONFIG), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert f"{log}:3:" in err
    assert not out.exists()  # nothing half-written
    assert main(["decode", str(log), "--config", str(REFERENCE_CONFIG), "--out", str(out), "--skip-bad-lines"]) == 0
    assert out.exists()


def test_decode_rav4_log_checksums_and_speed(tmp_path, real_log, rav4_dbc):
    out = tmp_path / "rav4.csv"
    argv = ["decode", str(real_log.path), "--config", str(RAV4_CONFIG), "--dbc", str(rav4_dbc), "--out", str(out)]
    assert main(argv + ["--channel", "can0"]) == 0
    table = rows(out.read_text())
    acc = [r for r in table if r["message"] == "ACC_CONTROL"]
    spd = [r for r in table if r["message"] == "SPEED"]
    assert len(acc) == real_log.acc and len(spd) == real_log.speed
    assert {r["e2e"] for r in acc + spd} == {"OK"}
    assert len([r for r in table if r["speed"] != ""]) == real_log.wheel


@pytest.mark.parametrize("first", ["garbage", "(1.0) can0 100#ZZ"])
def test_decode_to_stdout_writes_nothing_before_a_bad_first_line(tmp_path, capsys, first):
    """An unreadable log gives an error on stderr and no stdout at all (no lone CSV header)."""
    log = tmp_path / "bad.log"
    log.write_text(first + "\n")
    assert main(["decode", str(log), "--config", str(REFERENCE_CONFIG)]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert f"{log}:1:" in captured.err


def test_decode_of_a_log_without_frames_is_the_header_alone(tmp_path, capsys):
    log = tmp_path / "empty.log"
    log.write_text("")
    assert main(["decode", str(log), "--config", str(REFERENCE_CONFIG)]) == 0
    out = capsys.readouterr().out
    assert out.count("\n") == 1 and out.startswith("timestamp,channel,message,")
