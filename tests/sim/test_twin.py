"""Vehicle files (``--vehicle``, the twin): checked key by key, written and read back, applied to scenarios."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import pytest
from paths import REFERENCE_CONFIG, REPO

from dbw_bridge.cli import main
from dbw_bridge.config import load_config
from dbw_bridge.errors import ConfigError
from dbw_bridge.sim.nodes import build_nodes
from dbw_bridge.sim.scenario import builtin_scenario_path, load_scenario, scenario_from_mapping
from dbw_bridge.sim.twin import (
    VEHICLE_PERIOD_S,
    VehicleFile,
    apply_vehicle,
    bridge_config,
    load_vehicle,
    measured_dead_time,
    sim_dead_time,
    write_vehicle,
)
from dbw_bridge.sim.vehicle import SimVehicle
from dbw_bridge.sim.vehicle_model import VehicleModel, VehicleParams

TABLE = REFERENCE_CONFIG.parent / "calibration_reference.csv"


def _file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "vehicle.yaml"
    path.write_text(text)
    return path


def test_a_hand_written_file_needs_only_the_keys_it_changes(tmp_path: Path) -> None:
    vehicle = load_vehicle(_file(tmp_path, "vehicle:\n  mass_kg: 2080\n  throttle_tau_s: 0.35\n"))
    assert vehicle.params == dataclasses.replace(VehicleParams(), mass_kg=2080.0, throttle_tau_s=0.35)
    assert vehicle.calibration is None and vehicle.uncertainty == {} and vehicle.assumed == ()


@pytest.mark.parametrize("path", sorted((REPO / "configs" / "vehicles").glob("*.yaml")), ids=lambda p: p.stem)
def test_the_shipped_vehicles_load(path: Path) -> None:
    assert load_vehicle(path).params != VehicleParams()


@pytest.mark.parametrize(("text", "message"), [
    ("", "expected a mapping with a 'vehicle:' key, got an empty file"),
    ("calibration: t.csv\n", "vehicle: missing"),
    ("vehicle: {}\nvehicles: {}\n", "vehicles: unknown key (did you mean 'vehicle'?)"),
    ("vehicle: {mass: 2000}\n", "vehicle.mass: unknown key (did you mean 'mass_kg'?)"),
    ("vehicle: {mass_kg: -5}\n", "vehicle.mass_kg: -5.0 is below the minimum 50.0 (mass_kg is in [kg], allowed 50 to 100000)"),
    ("vehicle: {throttle_tau_s: 12}\n", "vehicle.throttle_tau_s: 12.0 is above the maximum 10.0 (throttle_tau_s is in [s], allowed 0 to 10)"),
    ("vehicle: {brake_deadzone_pct: fast}\n", "vehicle.brake_deadzone_pct: expected a number, got 'fast' (brake_deadzone_pct is in [%]"),
    ("vehicle: {mass_kg: .nan}\n", "vehicle.mass_kg: NaN is not allowed"),
    ("vehicle: [1, 2]\n", "vehicle: expected a mapping, got [1, 2]"),
    ("vehicle: {}\ncalibration: none.csv\n", "calibration: "),
    ("vehicle: {}\ncalibration: 3\n", "calibration: expected a table path, got 3"),
    ("vehicle: {}\nuncertainty: {mass: 1}\n", "uncertainty.mass: not a vehicle key (did you mean 'mass_kg'?)"),
    ("vehicle: {}\nuncertainty: {mass_kg: -1}\n", "uncertainty.mass_kg: expected a standard error >= 0 (mass_kg is in [kg]"),
    ("vehicle: {}\nassumed: [masss_kg]\n", "assumed[0]: 'masss_kg' is not a vehicle key (did you mean 'mass_kg'?)"),
    ("vehicle: {}\nidentified: mass_kg\n", "identified: expected a list of vehicle keys, got 'mass_kg'"),
    ("vehicle: {}\nsource: 3\n", "source: expected a mapping, got 3"),
    ("vehicle: {mass_kg: 1\n", "invalid YAML"),
])
def test_every_mistake_names_the_file_the_key_and_the_unit(tmp_path: Path, text: str, message: str) -> None:
    path = _file(tmp_path, text)
    with pytest.raises(ConfigError) as error:
        load_vehicle(path)
    assert str(error.value).startswith(f"{path}: ") and message in str(error.value)


def test_a_missing_file_and_a_broken_table(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="no such vehicle file"):
        load_vehicle(tmp_path / "none.yaml")
    (tmp_path / "t.csv").write_text("speed_mps,accel_mps2,command_pct\n0,1,2\n")
    with pytest.raises(ConfigError, match=r"calibration: .*t\.csv"):
        load_vehicle(_file(tmp_path, "vehicle: {}\ncalibration: t.csv\n"))


def test_written_files_read_back_the_same(tmp_path: Path) -> None:
    params = dataclasses.replace(VehicleParams(), mass_kg=1712.5, throttle_tau_s=0.2871234, brake_deadzone_pct=1.5)
    table = tmp_path / "cal" / "table.csv"
    table.parent.mkdir()
    table.write_bytes(TABLE.read_bytes())
    vehicle = VehicleFile(params, calibration=table, uncertainty={"throttle_tau_s": 0.004},
                          identified=("throttle_tau_s",), assumed=("mass_kg",), source={"logs": ["a.log"], "r2": 0.99})
    path = tmp_path / "cal" / "twin.yaml"
    loaded = write_vehicle(path, vehicle, header=("a twin",))
    again = load_vehicle(path)
    assert again.params == loaded.params
    assert math.isclose(again.params.throttle_tau_s, 0.2871234, rel_tol=1e-5)
    assert again.calibration == table and again.uncertainty == {"throttle_tau_s": 0.004}
    assert again.identified == ("throttle_tau_s",) and again.assumed == ("mass_kg",)
    assert again.source == {"logs": ["a.log"], "r2": 0.99}
    text = path.read_text()
    assert text.startswith("# a twin\n") and "calibration: table.csv" in text  # relative to the file
    assert "throttle_tau_s: 0.287123  # [s] throttle actuator first-order time constant (identified, +- 0.004)" in text


def test_the_vehicle_then_the_scenarios_own_keys_then_its_overrides(tmp_path: Path) -> None:
    vehicle = VehicleFile(dataclasses.replace(VehicleParams(), mass_kg=2000.0, brake_tau_s=0.3,
                                              throttle_dead_time_s=0.1))
    scenario = scenario_from_mapping({"config": str(REFERENCE_CONFIG), "overrides": {"mass_scale": 1.3,
                                      "extra_dead_time_s": 0.05},
                                      "vehicle": {"params": {"params": {"brake_tau_s": 0.2}}}}, base=tmp_path)
    nodes = build_nodes(apply_vehicle(scenario, vehicle), with_planner=False, with_bridge=False).nodes
    p = nodes["vehicle"].model.params
    assert p.mass_kg == pytest.approx(2600.0)  # the file's mass, scaled by the scenario
    assert p.brake_tau_s == 0.2  # the scenario's own key wins over the file
    assert p.throttle_dead_time_s == pytest.approx(0.15)  # the file's, plus the scenario's extra dead time
    plain = build_nodes(apply_vehicle(load_scenario(builtin_scenario_path("urban")), vehicle),
                        with_planner=False, with_bridge=False).nodes
    assert plain["vehicle"].model.params == vehicle.params


def test_a_vehicle_class_without_params_cannot_take_a_vehicle_file(tmp_path: Path) -> None:
    scenario = scenario_from_mapping({"vehicle": {"class": "dbw_bridge.sim.planner:SimPlanner"}}, source="s.yaml")
    with pytest.raises(ConfigError, match="s.yaml: vehicle.class: dbw_bridge.sim.planner:SimPlanner takes no 'params'"):
        apply_vehicle(scenario, VehicleFile(VehicleParams()))
    bad = scenario_from_mapping({"vehicle": {"params": {"params": {"mas_kg": 1}}}}, source="s.yaml")
    with pytest.raises(ConfigError, match=r"s.yaml: vehicle.params.params.mas_kg: unknown key"):
        apply_vehicle(bad, VehicleFile(VehicleParams()))


def test_the_files_table_replaces_the_configs(tmp_path: Path) -> None:
    config = load_config(REFERENCE_CONFIG)
    assert bridge_config(config, VehicleFile(VehicleParams())) is config
    table = tmp_path / "t.csv"
    table.write_text("speed_mps,accel_mps2,command_pct\n0,-1,-10\n0,1,10\n10,-1,-20\n10,1,20\n")
    swapped = bridge_config(config, VehicleFile(VehicleParams(), calibration=table))
    assert swapped.calibration_path == table and swapped.calibration.speeds == (0.0, 10.0)
    assert swapped.inputs == config.inputs


def _apparent_dead_time(params: VehicleParams) -> float:
    """The continuous-time dead time of the simulated throttle: area above its step response, less its lag."""
    model = VehicleModel(params, speed=10.0)
    positions = []
    for _ in range(400):
        model.step(VEHICLE_PERIOD_S, 50.0, 0.0)
        positions.append(model.throttle_pct)
    # step i holds positions[i] over [i dt, (i + 1) dt]; for a continuous lag after a dead time the area above
    # the normalised response is dead time + tau
    shortfall = sum(1.0 - x / 50.0 for x in positions) * VEHICLE_PERIOD_S
    return shortfall - params.throttle_tau_s


@pytest.mark.parametrize("dead_time", [0.02, 0.05, 0.08, 0.15, 0.18, 0.0237, 0.1226, 0.1263])
def test_the_simulators_dead_time_convention(dead_time: float) -> None:
    """What the simulator shows for a parameter (measured), and back (sim_dead_time): half a step less, on its
    10 ms steps or off them (a fractional dead time is simulated as it is, not rounded to a step)."""
    params = dataclasses.replace(VehicleParams(), throttle_dead_time_s=dead_time, throttle_tau_s=0.25)
    shown = _apparent_dead_time(params)
    assert shown == pytest.approx(measured_dead_time(dead_time), abs=2e-4)
    assert measured_dead_time(dead_time) == pytest.approx(dead_time - VEHICLE_PERIOD_S / 2)
    assert sim_dead_time(shown) == pytest.approx(dead_time, abs=2e-4)
    assert sim_dead_time(measured_dead_time(dead_time)) == pytest.approx(dead_time)


def test_the_twin_runs_on_the_simulated_vehicles_default_step() -> None:
    import inspect

    assert inspect.signature(SimVehicle).parameters["period_s"].default == VEHICLE_PERIOD_S


def test_cli_bench_and_sim_on_a_vehicle_file(tmp_path: Path, capsys) -> None:
    table = tmp_path / "t.csv"
    table.write_bytes(TABLE.read_bytes())
    path = _file(tmp_path, "vehicle: {mass_kg: 2080}\ncalibration: t.csv\n")
    out = tmp_path / "o"
    assert main(["bench", "--vehicle", str(path), "--out", str(out), "--duration", "6", "--no-report"]) in (0, 1)
    printed = capsys.readouterr().out
    assert f"vehicle: {path}, calibration {table}" in printed and "result: " in printed
    assert json.loads((out / "metrics.json").read_text())["scenario"] == "urban"
    bad = _file(tmp_path, "vehicle: {mass_kg: 5}\n")
    assert main(["bench", "--vehicle", str(bad), "--out", str(out)]) == 2
    assert "vehicle.mass_kg: 5.0 is below the minimum 50.0 (mass_kg is in [kg]" in capsys.readouterr().err
    assert main(["sim", "--vehicle", str(tmp_path / "none.yaml"), "--interface", "virtual"]) == 2
    assert "none.yaml: no such vehicle file" in capsys.readouterr().err
    assert main(["bench", "--vehicle", "heavvy", "--out", str(out)]) == 2
    assert "--vehicle: 'heavvy': no such file, and not a bundled vehicle (big_deadzones, heavy," in \
        capsys.readouterr().err
