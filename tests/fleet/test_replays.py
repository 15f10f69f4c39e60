"""Fleet replay in this process (the sequential runner: "alone"): rows, summary files, errors, --compare.

The Dask runs of the same functions are in test_dask.py; here the expectations
come from how the logs were made and from the per-log outputs read with the
csv module, never from the fleet code's own summary.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest
from fleet_helpers import (CONFIG, add_bad_lines, assert_same_files, corrupt_speed_frames, drop_speed, make_log,
                           tree_bytes)

from dbw_bridge.config import load_config
from dbw_bridge.errors import ConfigError
from dbw_bridge.fleet.engine import sequential_runner
from dbw_bridge.fleet.logs import find_logs
from dbw_bridge.fleet.outdir import remove_leftovers, staged_dir
from dbw_bridge.fleet.replays import FLAG_NAMES, cycle_stats, fleet_replay
from dbw_bridge.replay import ReplayOptions, replay

OPTIONS = ReplayOptions(skip_bad_lines=True)


@pytest.fixture(scope="module")
def fleet_logs(tmp_path_factory) -> Path:
    """Three short drives: clean; with 3 lone corrupted speed frames, a burst of 12 and 4 bad lines; without
    speed; and a corrupt log."""
    root = tmp_path_factory.mktemp("logs")
    make_log(root / "drive_2.log", 4.0, seed=2)
    e2e = make_log(root / "drive_10.log", 4.0, seed=10)
    burst = [1002.5 + 0.01 * i for i in range(12)]  # 120 ms of bad CRCs: the bridge raises E2E
    assert corrupt_speed_frames(e2e, [1001.0, 1001.5, 1003.5, *burst]) == 15
    add_bad_lines(e2e, 4)
    drop_speed(make_log(root / "no_speed.log", 2.0, seed=3))
    (root / "zz_corrupt.log").write_text("(1000.000000) can0 100#0011\n(1000.010000) can0 100#ZZ\n")
    return root


def signal_rows(path: Path) -> list[dict[str, str]]:
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def log_lines(path: Path) -> list[str]:
    return [line for line in path.read_text().splitlines() if line.strip()]


@pytest.fixture(scope="module")
def fleet_run(fleet_logs, tmp_path_factory):
    out = tmp_path_factory.mktemp("fleet")
    # skip_bad_lines: a bad line is counted, not fatal; zz_corrupt's ZZ line still fails without it below
    return fleet_replay(find_logs([str(fleet_logs)]), CONFIG, out, OPTIONS, sequential_runner())


def test_rows_in_natural_order_with_what_each_log_holds(fleet_run, fleet_logs):
    rows = {r["name"]: r for r in fleet_run.rows}
    assert [r["name"] for r in fleet_run.rows] == ["drive_2", "drive_10", "no_speed", "zz_corrupt"]
    config = load_config(CONFIG)
    rx_ids = {f"{m.frame_id:03X}" for m in config.messages.values()} - {
        f"{o.frame_id:03X}" for o in config.outputs.values()}
    for name in ("drive_2", "drive_10", "no_speed"):
        row = rows[name]
        lines = log_lines(fleet_logs / f"{name}.log")
        configured = [line for line in lines if line.split()[2].split("#")[0] in rx_ids and "#ZZ" not in line]
        stamps = [float(line[1:line.index(")")]) for line in configured]
        assert row["status"] == "ok", row
        assert row["frames"] == len(configured)
        assert row["duration_s"] == pytest.approx(stamps[-1] - stamps[0], abs=1e-6)
        cycles = signal_rows(fleet_run.out_dir / name / "signals.csv")
        assert row["cycles"] == len(cycles)
        engaged = sum(c["state"] == "ENGAGED" for c in cycles)
        assert row["engaged_s"] == pytest.approx(engaged * config.cycle_time)
        changes = sum(1 for a, b in zip([{"state": "OFF"}] + cycles, cycles) if a["state"] != b["state"])
        assert row["transitions"] == changes
        summary = json.loads((fleet_run.out_dir / name / "summary.json").read_text())
        assert row["transitions"] == len(summary["transitions"])  # the bridge's own events agree
        assert row["final_state"] == cycles[-1]["state"]
    assert rows["drive_2"]["e2e_rejections"] == {}
    assert rows["drive_2"]["bad_lines"] == 0
    # the 15 bad CRCs made, and the good frame after the burst: its counter is 13 ahead (COUNTER_JUMP)
    assert rows["drive_10"]["e2e_rejections"] == {"VEHICLE_SPEED_RPT": 16}
    assert rows["drive_10"]["bad_lines"] == 4


def test_fault_onsets_leave_out_the_start_up_but_not_a_missing_input(fleet_run):
    rows = {r["name"]: r for r in fleet_run.rows}
    assert set(rows["drive_2"]["faults"]) == set(FLAG_NAMES)
    assert sum(rows["drive_2"]["faults"].values()) == 0  # only the first cycle's timeouts: not onsets
    cycles = signal_rows(fleet_run.out_dir / "drive_10" / "signals.csv")
    e2e_bit = 1 << 5
    rises = sum(1 for a, b in zip(cycles, cycles[1:]) if int(b["faults"]) & e2e_bit and not int(a["faults"]) & e2e_bit)
    assert rises >= 1
    assert rows["drive_10"]["faults"]["E2E"] == rises
    assert rows["no_speed"]["faults"]["SPEED_TIMEOUT"] == 1  # never heard: a fault
    assert rows["no_speed"]["engaged_s"] == 0


def test_a_corrupt_log_is_a_row_with_its_error_and_no_folder(fleet_run, fleet_logs):
    row = next(r for r in fleet_run.rows if r["name"] == "zz_corrupt")
    assert row["status"] == "ok"  # skip_bad_lines: its bad line is counted
    strict = fleet_replay(find_logs([str(fleet_logs / "zz_corrupt.log"), str(fleet_logs / "drive_2.log")]), CONFIG,
                          fleet_run.out_dir.parent / "strict", ReplayOptions(), sequential_runner())
    rows = {r["name"]: r for r in strict.rows}
    assert rows["zz_corrupt"]["status"] == "error"
    assert rows["zz_corrupt"]["error"] == f"{fleet_logs / 'zz_corrupt.log'}:2: expected data as pairs of hex digits, got 'ZZ'"
    assert not (strict.out_dir / "zz_corrupt").exists()
    assert rows["drive_2"]["status"] == "ok"  # nothing else lost
    assert [r["name"] for r in strict.failed] == ["zz_corrupt"]
    document = json.loads((strict.out_dir / "fleet.json").read_text())
    assert document["totals"]["errors"] == 1 and document["totals"]["replayed"] == 1


def test_each_log_has_exactly_the_outputs_of_a_single_replay(fleet_run, fleet_logs, tmp_path):
    config = load_config(CONFIG)
    for name in ("drive_2", "drive_10"):
        single = tmp_path / name
        replay([str((fleet_logs / f"{name}.log").resolve())], config, single, OPTIONS)
        assert_same_files(tree_bytes(fleet_run.out_dir / name), tree_bytes(single))


def test_fleet_csv_and_json_hold_the_rows(fleet_run):
    with (fleet_run.out_dir / "fleet.csv").open(newline="") as handle:
        table = {r["name"]: r for r in csv.DictReader(handle)}
    assert table["drive_10"]["e2e_rejected_VEHICLE_SPEED_RPT"] == "16"
    assert table["drive_10"]["bad_lines"] == "4"
    assert table["no_speed"]["fault_SPEED_TIMEOUT"] == "1"
    document = json.loads((fleet_run.out_dir / "fleet.json").read_text())
    assert document["partial"] is False
    assert [r["name"] for r in document["logs"]] == [r["name"] for r in fleet_run.rows]
    assert document["totals"]["frames"] == sum(r["frames"] for r in fleet_run.rows)
    assert "wall" not in json.dumps(document)  # no wall-clock figure: byte-identical however scheduled
    assert (fleet_run.out_dir / "fleet.png").read_bytes()[:4] == b"\x89PNG"


def test_compare_with_a_reference_run(fleet_run, fleet_logs, tmp_path):
    logs = find_logs([str(fleet_logs / "drive_2.log"), str(fleet_logs / "drive_10.log")])
    ref = tmp_path / "ref"
    fleet_replay(logs, CONFIG, ref, OPTIONS, sequential_runner())
    same = fleet_replay(logs, CONFIG, tmp_path / "same", OPTIONS, sequential_runner(), reference=ref)
    assert [r["compare"]["same"] for r in same.rows] == [True, True] and not same.differing
    # the reference's 40th command frame of drive_10 differs in one payload byte
    commands = ref / "drive_10" / "commands.log"
    lines = commands.read_text().splitlines(keepends=True)
    stamp, channel, token = lines[39].split()
    frame_id, data = token.split("#")
    payload = bytearray.fromhex(data)
    payload[0] ^= 0x10
    lines[39] = f"{stamp} {channel} {frame_id}#{payload.hex().upper()}\n"
    commands.write_text("".join(lines))
    changed = fleet_replay(logs, CONFIG, tmp_path / "new", OPTIONS, sequential_runner(), reference=ref)
    assert [r["name"] for r in changed.differing] == ["drive_10"]
    first = changed.differing[0]["compare"]["first"]
    assert first["line"] == 40
    assert first["time"] == float(stamp[1:-1])
    from fleet_helpers import CODEC
    assert first["message"] == CODEC.message(int(frame_id, 16)).name
    assert first["signals"]  # the signals of byte 0 that changed
    assert changed.differing[0]["compare"]["differing_frames"] == 1
    with (changed.out_dir / "fleet.csv").open(newline="") as handle:
        table = {r["name"]: r for r in csv.DictReader(handle)}
    assert (table["drive_10"]["compare"], table["drive_2"]["compare"]) == ("differs", "same")


def test_compare_needs_a_fleet_run_and_names_logs_it_lacks(fleet_logs, tmp_path):
    logs = find_logs([str(fleet_logs / "drive_2.log")])
    with pytest.raises(ConfigError, match="no fleet.json there"):
        fleet_replay(logs, CONFIG, tmp_path / "a", OPTIONS, sequential_runner(), reference=tmp_path)
    ref = tmp_path / "ref"
    fleet_replay(find_logs([str(fleet_logs / "no_speed.log")]), CONFIG, ref, OPTIONS, sequential_runner())
    result = fleet_replay(logs, CONFIG, tmp_path / "b", OPTIONS, sequential_runner(), reference=ref)
    assert result.rows[0]["compare"] == {"same": False, "error": "not in the reference run"}
    assert result.differing == result.rows


def test_cycle_stats_rules(tmp_path):
    """Start-up flags are onsets only if they last 1 s; a rising flag is one onset; transitions from OFF."""
    path = tmp_path / "signals.csv"
    rows = ["time,state,faults,fault_names,x"]
    for k in range(300):
        state = "OFF" if k < 10 else "READY" if k < 20 else "ENGAGED" if k < 250 else "SAFE_STOP"
        faults = 0
        if k == 0:
            faults = 0b11111  # all five timeouts, the start-up
        elif k < 150:
            faults = 0b00010  # GEAR_TIMEOUT lasts past the start-up window: one onset
        if 200 <= k < 210 or 220 <= k < 230:
            faults |= 1 << 5  # E2E twice
        rows.append(f"{1000 + k * 0.01:.6f},{state},{faults},,")
    path.write_text("\n".join(rows) + "\n")
    stats = cycle_stats(path, 0.01)
    assert stats["engaged_s"] == pytest.approx(2.3)
    assert stats["transitions"] == 3
    assert {k: v for k, v in stats["faults"].items() if v} == {"GEAR_TIMEOUT": 1, "E2E": 2}
    short = tmp_path / "short.csv"  # shorter than the window: what is still set at the end counts
    short.write_text("time,state,faults,x\n1.0,OFF,3,\n1.01,OFF,1,\n")
    assert {k: v for k, v in cycle_stats(short, 0.01)["faults"].items() if v} == {"SPEED_TIMEOUT": 1}


def test_a_staged_folder_replaces_the_old_one_whole_or_not_at_all(tmp_path):
    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "old.txt").write_text("old")
    with staged_dir(tmp_path, "a") as staging:
        (staging / "new.txt").write_text("new")
        assert not (tmp_path / "a" / "new.txt").exists()
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == ["new.txt"]
    with pytest.raises(RuntimeError):
        with staged_dir(tmp_path, "a") as staging:
            (staging / "half.txt").write_text("half")
            raise RuntimeError("the log was bad")
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # no half set, and no stale one either
    (tmp_path / ".b.123.staging").mkdir()  # a killed attempt's
    assert remove_leftovers(tmp_path) == 1 and not list(tmp_path.iterdir())
