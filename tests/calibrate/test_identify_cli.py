"""The workflow as a user runs it: ``sim calibrate-drive --identify`` -> ``calibrate --identify`` -> ``bench --vehicle``.

A short simulated drive (two ladder speeds, three steps each, a short
coast-down, no sensor noise), so the whole chain runs in seconds.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from paths import REFERENCE_CONFIG

from dbw_bridge.cli import main
from dbw_bridge.sim.twin import load_vehicle, measured_dead_time
from dbw_bridge.sim.vehicle_model import VehicleParams


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("drive")
    code = main(["--log-level", "WARNING", "sim", "calibrate-drive", "--identify", "--out", str(out), "--speeds",
                 "6,14", "--commands", "30,-30,60", "--hold", "3", "--coast-down", "9,3", "--no-noise"])
    assert code == 0
    return out


def test_the_drive_holds_each_step_from_a_steady_command_and_ends_with_a_coast_down(drive: Path) -> None:
    rows = [line.split(",") for line in (drive / "steps.csv").read_text().splitlines()]
    assert rows[0] == ["ladder_speed_mps", "command_pct", "start_s", "end_s", "reached", "kind"]
    assert [r[5] for r in rows[1:]] == ["step"] * 6 + ["coast-down"]
    assert rows[-1][:2] == ["9", "0"] and all(r[4] == "1" for r in rows[1:])


def test_calibrate_identify_writes_the_table_the_report_and_the_twin(drive: Path, tmp_path: Path, capsys) -> None:
    out = tmp_path / "cal"
    out.mkdir()
    code = main(["--log-level", "WARNING", "calibrate", str(drive / "bus.log"), "--config", str(REFERENCE_CONFIG),
                 "--out", str(out / "table.csv"), "--report", str(out / "report"), "--identify"])
    printed = capsys.readouterr().out
    assert code == 0, printed
    assert "identification: " in printed and f"wrote {out / 'twin.yaml'}" in printed
    twin = load_vehicle(out / "twin.yaml")
    assert twin.calibration == (out / "table.csv").resolve()
    true = VehicleParams()
    assert twin.params.throttle_tau_s == pytest.approx(true.throttle_tau_s, rel=0.03)
    assert twin.params.brake_tau_s == pytest.approx(true.brake_tau_s, rel=0.03)
    # the simulator's convention (sim_dead_time: the continuous-time value plus half a step), unrounded
    assert twin.params.throttle_dead_time_s == pytest.approx(true.throttle_dead_time_s, abs=0.004)
    assert twin.params.brake_dead_time_s == pytest.approx(true.brake_dead_time_s, abs=0.004)
    found = json.loads((out / "report" / "identification.json").read_text())
    dead = found["parameters"]["throttle_dead_time_s"]
    assert dead["value"] == pytest.approx(measured_dead_time(true.throttle_dead_time_s), abs=0.004)
    assert dead["unit"] == "[s]" and dead["se"] > 0 and dead["identified"] is True
    assert found["quality"]["all"]["r2"] > 0.999 and found["twin"] == str(out / "twin.yaml")
    text = (out / "report" / "identification.txt").read_text()
    assert "throttle_tau_s" in text and "twin (VehicleParams for `--vehicle`)" in text
    pytest.importorskip("matplotlib")
    assert (out / "report" / "identify_steps.png").stat().st_size > 10_000
    assert (out / "report" / "identify_coastdown.png").stat().st_size > 10_000


def test_the_bench_runs_on_the_twin(drive: Path, tmp_path: Path, capsys) -> None:
    twin = tmp_path / "twin.yaml"
    assert main(["--log-level", "WARNING", "calibrate", str(drive / "bus.log"), "--config", str(REFERENCE_CONFIG),
                 "--out", str(tmp_path / "table.csv"), "--identify", "--twin", str(twin), "--mass-kg", "1500"]) == 0
    assert load_vehicle(twin).params.mass_kg == 1500.0
    capsys.readouterr()
    code = main(["--log-level", "WARNING", "bench", "--vehicle", str(twin), "--out", str(tmp_path / "b"),
                 "--duration", "5", "--no-report"])
    printed = capsys.readouterr().out
    assert code in (0, 1) and f"vehicle: {twin}, calibration {(tmp_path / 'table.csv').resolve()}" in printed


@pytest.mark.parametrize(("argv", "message"), [
    (["--twin", "t.yaml"], "error: --twin: needs --identify"),
    (["--identify", "--report-delay", "-1"], "error: --report-delay: expected a finite number >= 0, got -1.0"),
    (["--identify", "--mass-kg", "3"], "error: --mass-kg: 3.0 is below the minimum 50.0"),
])
def test_calibrate_identify_bad_flags(drive: Path, tmp_path: Path, capsys, argv: list[str], message: str) -> None:
    out = tmp_path / "table.csv"
    assert main(["calibrate", str(drive / "bus.log"), "--config", str(REFERENCE_CONFIG), "--out", str(out),
                 *argv]) == 2
    assert message in capsys.readouterr().err
    assert not out.exists()


def test_the_params_file_identify_section(drive: Path, tmp_path: Path, capsys) -> None:
    params = tmp_path / "p.yaml"
    params.write_text("calibration_fit: {min_samples_per_cell: 20}\nidentify: {filter_cutof_hz: 2}\n")
    out = tmp_path / "table.csv"
    argv = ["calibrate", str(drive / "bus.log"), "--config", str(REFERENCE_CONFIG), "--out", str(out), "--identify",
            "--params", str(params)]
    assert main(argv) == 2
    assert f"error: {params}: identify.filter_cutof_hz: unknown key (did you mean 'filter_cutoff_hz'?)" in \
        capsys.readouterr().err
    params.write_text("identify: {min_active_samples: 100000}\n")
    assert main(argv) == 2
    assert "the drive determines none of the model's parameters" in capsys.readouterr().err
    assert not out.exists()
    params.write_text("identify: {open_loop_only: false, min_active_samples: 1000}\n")
    assert main(argv + ["--report", str(tmp_path / "r")]) == 0
    found = json.loads((tmp_path / "r" / "identification.json").read_text())
    assert found["conf"]["open_loop_only"] is False and found["conf"]["min_active_samples"] == 1000
    assumed = [name for name, p in found["parameters"].items() if not p["identified"]]
    assert "power_per_mass_w_kg" in assumed  # this short drive never reaches the power limit for 10 s
    assert "not determined by the data" in (tmp_path / "r" / "identification.txt").read_text()


def test_calibrate_drive_coast_down_needs_identify(tmp_path: Path, capsys) -> None:
    assert main(["sim", "calibrate-drive", "--out", str(tmp_path), "--coast-down", "10,1"]) == 2
    assert "--coast-down: needs --identify" in capsys.readouterr().err
    assert main(["sim", "calibrate-drive", "--out", str(tmp_path), "--identify", "--coast-down", "10"]) == 2
    assert "--coast-down: expected FROM,TO [m/s], got 10.0" in capsys.readouterr().err
