"""Bench sweeps: every variant of a sweep file as one bench run, in parallel, and the sweep summary.

Each variant is one task (:func:`run_variant`): from the variant's parameters
a worker builds the scenario (the base or the varied one, with the varied
vehicle parameters on top of the scenario's own, its sensor noise, grade,
duration and the variant's seed) and the bridge config (loaded once per
worker; a calibration-table error applied to a copy of its table), runs
:func:`dbw_bridge.sim.bench.run_bench` into a staged ``DIR/<id>/`` (the
outputs of ``dbw-bridge bench``: ``bus.log``, ``signals.csv``,
``metrics.json``, ``report.png``) and returns the metrics and checks. A
variant that fails its goals is a FAIL row; one that cannot be built or
crashes is an ERROR row with the reason; the others run on.

:func:`run_sweep` writes ``sweep.csv`` (every variant, worst first: crashed,
then failed with the most failed goals first, then by speed RMSE; no
wall-clock figure, so it is byte-identical however the sweep was scheduled)
and ``sweep.png`` (metric distributions, metric against each varied parameter).
"""

from __future__ import annotations

import csv
import dataclasses
import io
import logging
import math
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import dbw_bridge
from dbw_bridge.config import BridgeConfig
from dbw_bridge.control.calibration import CalibrationError, CalibrationTable
from dbw_bridge.errors import ConfigError, DbwError
from dbw_bridge.fileio import atomic_write
from dbw_bridge.fleet import cache
from dbw_bridge.fleet.engine import ProgressFn, TaskOutcome
from dbw_bridge.fleet.outdir import remove_leftovers, staged_dir
from dbw_bridge.fleet.replays import Runner
from dbw_bridge.fleet.sweep_file import SensorNoise, SweepSpec, TableError, Variant
from dbw_bridge.params import from_mapping
from dbw_bridge.sim.scenario import Expect, NodeSpec, Scenario
from dbw_bridge.sim.vehicle_model import VehicleParams

__all__ = ["METRICS", "SweepResult", "VariantTask", "build_variant", "format_sweep", "run_sweep", "run_variant",
           "variant_tasks"]

log = logging.getLogger(__name__)

#: Metrics of every variant in sweep.csv: (column, metrics.json key or derived, label). Deterministic only:
#: the wall-clock figures of metrics.json (wall_s, cpu_s, real-time factors, peak RSS) stay out.
METRICS: tuple[tuple[str, str], ...] = (
    ("speed_rmse_kmh", "speed RMSE [km/h]"),
    ("speed_max_error_kmh", "max speed error [km/h]"),
    ("band_violations", "band violations"),
    ("band_violation_s", "band violation time [s]"),
    ("overlap_cycles", "throttle/brake overlap [cycles]"),
    ("pedal_switches_per_min", "pedal switches [/min]"),
    ("jerk_rms_mps3", "jerk RMS [m/s^3]"),
    ("stop_error_max_abs_m", "stop position error [m]"),
    ("reaction_cycles_max", "detection to throttle 0 [cycles]"),
    ("safe_state_s_max", "fault to safe state [s]"),
    ("unexpected_disengagements", "unexpected disengagements"),
    ("engaged_s", "engaged [s]"),
    ("final_state", "final state"),
)
#: Drawn in sweep.png: (metric, label, the Expect field that is its goal).
PLOTTED = (("speed_rmse_kmh", "speed RMSE [km/h]", "rmse_kmh_max"),
           ("speed_max_error_kmh", "max speed error [km/h]", "max_error_kmh_max"),
           ("pedal_switches_per_min", "pedal switches [/min]", "switches_per_min_max"),
           ("jerk_rms_mps3", "jerk RMS [m/s^3]", "jerk_rms_max"))
VARIANT_FILES = ("bus.log", "signals.csv", "metrics.json", "report.png")


@dataclass(frozen=True, slots=True)
class VariantTask:
    """What a worker needs to run one variant: the variant, resolved file paths and flags; nothing big."""

    variant: Variant
    source: str  #: the sweep file (for error messages)
    scenarios: Mapping[str, str]  #: scenario as written -> absolute path
    cycles: Mapping[str, str]
    base_scenario: str
    base_cycle: str | None
    duration: float | None
    expect: Mapping[str, Any]
    out: str  #: absolute DIR
    signals_every: int = 1
    write_report: bool = True
    vehicle_file: str | None = None  #: absolute path of a vehicle file (``vehicle_file:``, ``--vehicle``)
    version: str = dbw_bridge.__version__


def distorted_table(table: CalibrationTable, error: TableError) -> CalibrationTable:
    """``table`` with ``error`` applied to every point (see :class:`TableError`).

    :raises CalibrationError: the distorted points do not make a table.
    """
    points = [(speed, accel * error.accel_scale, command * error.command_scale + error.command_offset_pct)
              for speed, accel, command in table.points()]
    return CalibrationTable.from_points(
        points, source=f"{table.source} (commands x{error.command_scale:g} {error.command_offset_pct:+g} %, "
                       f"accelerations x{error.accel_scale:g})")


def _group(params: Mapping[str, Any], group: str) -> dict[str, Any]:
    prefix = f"{group}."
    return {k[len(prefix):]: v for k, v in params.items() if k.startswith(prefix)}


def build_variant(task: VariantTask) -> tuple[Scenario, BridgeConfig, Path | None]:
    """The variant's scenario, bridge config and drive cycle (None: the scenario's profile).

    Order on the vehicle: the vehicle file (if any, as ``bench --vehicle``: its
    parameters, and its calibration table for the bridge), the scenario's own
    ``vehicle.params.params``, then the varied ``vehicle.*`` keys, then the
    scenario's ``overrides:`` (mass scale, extra dead time) as the bench applies
    them; the table error applies to the table the bridge ends up with.

    :raises ConfigError: a parameter the scenario's vehicle or table cannot take.
    """
    v = task.variant
    where = f"{task.source}: {v.id}"
    scenario_key = v.params.get("scenario", task.base_scenario)
    scenario = cache.cached_scenario(task.scenarios[scenario_key])
    vehicle = None
    if task.vehicle_file is not None:
        from dbw_bridge.sim.twin import apply_vehicle

        vehicle = cache.cached_vehicle(task.vehicle_file)
        scenario = apply_vehicle(scenario, vehicle)
    cycle_key = v.params.get("cycle", task.base_cycle)
    cycle = Path(task.cycles[cycle_key]) if cycle_key is not None else None
    changes: dict[str, Any] = {"seed": v.seed}
    if task.duration is not None:
        changes["duration"] = task.duration
    if "grade" in v.params:
        changes["overrides"] = dataclasses.replace(scenario.overrides, grade=v.params["grade"])
    if task.expect:
        changes["expect"] = from_mapping(Expect, task.expect, f"{where}: expect", base=scenario.expect)
    vehicle_keys = _group(v.params, "vehicle")
    noise = from_mapping(SensorNoise, _group(v.params, "noise"), f"{where}: noise")
    if vehicle_keys or _group(v.params, "noise"):
        node_params = dict(scenario.vehicle.params)
        if vehicle_keys:
            base = node_params.get("params")
            if isinstance(base, Mapping):
                base = from_mapping(VehicleParams, base, f"{scenario.source}: vehicle.params.params")
            node_params["params"] = from_mapping(VehicleParams, vehicle_keys, f"{where}: vehicle",
                                                 base=base if isinstance(base, VehicleParams) else VehicleParams())
        for key, value in dataclasses.asdict(noise).items():
            if f"noise.{key}" in v.params:
                node_params[key] = value
        changes["vehicle"] = NodeSpec(scenario.vehicle.cls, node_params)
    scenario = scenario.with_overrides(**changes)
    config = cache.cached_config(scenario.config)
    if vehicle is not None:
        from dbw_bridge.sim.twin import bridge_config

        config = bridge_config(config, vehicle)
    table_error = from_mapping(TableError, _group(v.params, "calibration"), f"{where}: calibration")
    if not table_error.is_default:
        if config.calibration is None:
            raise ConfigError(f"{where}: calibration: the scenario's config {config.source} has no table to distort")
        try:
            config = dataclasses.replace(config, calibration=distorted_table(config.calibration, table_error))
        except CalibrationError as error:
            raise ConfigError(f"{where}: calibration: {error}") from None
    return scenario, config, cycle


def _worst(reactions: Sequence[Mapping[str, Any]], key: str) -> Any:
    values = [r.get(key) for r in reactions]
    if not values:
        return None
    return None if any(x is None for x in values) else max(values)


def _row(task: VariantTask, **values: Any) -> dict[str, Any]:
    v = task.variant
    row: dict[str, Any] = {"id": v.id, "index": v.index, "status": "ERROR", "failed": [], "params": dict(v.params),
                           "seed": v.seed, "error": None, "checks": []}
    row.update(dict.fromkeys(k for k, _ in METRICS))
    row.update(values)
    return row


def run_variant(task: VariantTask) -> dict[str, Any]:
    """Run one variant on a worker (see the module docstring); its summary row (``status`` PASS, FAIL or ERROR)."""
    from dbw_bridge.sim.bench import run_bench

    if task.version != dbw_bridge.__version__:
        return _row(task, error=f"this worker runs dbw-bridge {dbw_bridge.__version__}, the client "
                                f"{task.version}: install the same version everywhere")
    try:
        scenario, config, cycle = build_variant(task)
        with staged_dir(Path(task.out), task.variant.id) as staging:
            result = run_bench(scenario, staging, profile=cycle, signals_every=task.signals_every,
                               write_report=task.write_report, config=config)
    except (DbwError, ValueError, OSError) as error:
        return _row(task, error=f"{type(error).__name__}: {error}" if not isinstance(error, DbwError) else str(error))
    m = result.metrics
    values = {k: m.get(k) for k, _ in METRICS if k in m}
    values["reaction_cycles_max"] = _worst(m["fault_reactions"], "detect_to_throttle_zero_cycles")
    values["safe_state_s_max"] = _worst(m["fault_reactions"], "to_safe_state")
    return _row(task, status="PASS" if result.passed else "FAIL",
                failed=[c.name for c in result.checks if not c.passed],
                checks=[{"name": c.name, "value": c.value, "goal": c.goal, "passed": c.passed}
                        for c in result.checks], **values)


# ------------------------------------------------------------------ the sweep


@dataclass
class SweepResult:
    """What :func:`run_sweep` did: every variant's row, worst first."""

    spec: SweepSpec
    rows: list[dict[str, Any]]
    out_dir: Path
    partial: bool = False
    written: list[Path] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        """Whether every variant ran and met its goals."""
        return all(r["status"] == "PASS" for r in self.rows)


_STATUS_RANK = {"ERROR": 0, "FAIL": 1, "PASS": 2, "CANCELLED": 3}


def worst_first(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Crashed variants, then failed ones (most failed goals first), then by speed RMSE (largest first)."""
    def key(r: dict[str, Any]) -> tuple[Any, ...]:
        rmse = r.get("speed_rmse_kmh")
        return (_STATUS_RANK.get(r["status"], 9), -len(r["failed"]),
                -(rmse if isinstance(rmse, (int, float)) and math.isfinite(rmse) else -1.0), r["index"])
    return sorted(rows, key=key)


def variant_tasks(spec: SweepSpec, out_dir: str | os.PathLike[str], *, duration: float | None = None,
                  signals_every: int = 1, write_report: bool = True,
                  vehicle_file: str | os.PathLike[str] | None = None) -> list[VariantTask]:
    """One task per variant of ``spec`` (``duration`` and ``vehicle_file`` replace the sweep file's)."""
    vehicle = vehicle_file if vehicle_file is not None else spec.vehicle_file
    out = str(Path(out_dir).resolve())
    scenarios = {k: str(Path(p).resolve()) for k, p in spec.scenarios.items()}
    cycles = {k: str(Path(p).resolve()) for k, p in spec.cycles.items()}
    return [VariantTask(v, spec.source, scenarios, cycles, spec.settings.scenario, spec.settings.cycle,
                        duration if duration is not None else spec.settings.duration, dict(spec.expect), out,
                        signals_every, write_report, None if vehicle is None else str(Path(vehicle).resolve()))
            for v in spec.variants]


def run_sweep(spec: SweepSpec, out_dir: str | os.PathLike[str], run: Runner, *, duration: float | None = None,
              signals_every: int = 1, write_report: bool = True, progress: ProgressFn | None = None,
              vehicle_file: str | os.PathLike[str] | None = None) -> SweepResult:
    """Run every variant of ``spec`` with ``run`` and write ``sweep.csv`` and ``sweep.png`` into ``out_dir``.

    :param vehicle_file: a vehicle file replacing the sweep file's ``vehicle_file:`` (``--vehicle``).
    """
    out = Path(out_dir).resolve()
    out.mkdir(parents=True, exist_ok=True)
    remove_leftovers(out)
    tasks = variant_tasks(spec, out, duration=duration, signals_every=signals_every, write_report=write_report,
                          vehicle_file=vehicle_file)
    outcome = run(run_variant, tasks, "variant", progress)
    rows = [_outcome_row(t, o) for t, o in zip(tasks, outcome.outcomes)]
    result = SweepResult(spec, worst_first(rows), out, outcome.interrupted)
    result.written = write_sweep_summary(result)
    return result


def _outcome_row(task: VariantTask, outcome: TaskOutcome) -> dict[str, Any]:
    if outcome.error is not None:
        return _row(task, status="CANCELLED" if outcome.error == "cancelled" else "ERROR", error=outcome.error)
    return outcome.value


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.9g}"
    if isinstance(value, tuple):
        return repr([list(v) if isinstance(v, tuple) else v for v in value])
    return str(value)


def sweep_columns(spec: SweepSpec) -> list[str]:
    """Header of ``sweep.csv``."""
    return (["rank", "id", "status", "failed"] + list(spec.parameters) + ["seed"] + [k for k, _ in METRICS]
            + ["error"])


def _csv_text(result: SweepResult) -> str:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(sweep_columns(result.spec))
    for rank, r in enumerate(result.rows, start=1):
        writer.writerow([rank, r["id"], r["status"], "|".join(r["failed"])]
                        + [_cell(r["params"].get(p)) for p in result.spec.parameters] + [r["seed"]]
                        + [_cell(r.get(k)) for k, _ in METRICS] + [r["error"] or ""])
    return buffer.getvalue()


def _goals(spec: SweepSpec) -> Expect:
    base = cache.cached_scenario(str(Path(spec.scenarios[spec.settings.scenario]).resolve()))
    return from_mapping(Expect, dict(spec.expect), f"{spec.source}: expect", base=base.expect)


def write_sweep_summary(result: SweepResult) -> list[Path]:
    """``sweep.csv`` and ``sweep.png`` (with matplotlib); the files written."""
    from dbw_bridge.fleet.plots import write_sweep_png

    out = result.out_dir
    with atomic_write(out / "sweep.csv", newline="") as handle:
        handle.write(_csv_text(result))
    written = [out / "sweep.csv"]
    goals = _goals(result.spec)
    counts = _status_counts(result.rows)
    png = write_sweep_png(result.rows, result.spec.parameters,
                          [(k, label, getattr(goals, g)) for k, label, g in PLOTTED], out / "sweep.png",
                          f"dbw-bridge sweep {result.spec.name}: {len(result.rows)} variants, {counts}")
    if png is not None:
        written.append(png)
    else:
        (out / "sweep.png").unlink(missing_ok=True)
    return written


def _status_counts(rows: Sequence[dict[str, Any]]) -> str:
    counts = {s: sum(r["status"] == s for r in rows) for s in _STATUS_RANK}
    return ", ".join(f"{n} {s.lower() if s != 'ERROR' else 'crashed'}" for s, n in
                     (("PASS", counts["PASS"]), ("FAIL", counts["FAIL"]), ("ERROR", counts["ERROR"]),
                      ("CANCELLED", counts["CANCELLED"])) if n or s in ("PASS", "FAIL"))


def _fmt(value: Any, spec: str) -> str:
    if value is None:
        return "-"
    if isinstance(value, float):
        return format(value, spec)
    return str(value)


def format_sweep(result: SweepResult, max_rows: int = 40) -> str:
    """The terminal summary: counts, then the variants worst first (at most ``max_rows``)."""
    spec = result.spec
    short = [p.split(".")[-1] for p in spec.parameters]
    header = ["#", "id", "status", *short, "RMSE km/h", "max err", "band", "overlap", "sw/min", "jerk",
              "stop m", "failed goals / error"]
    body = []
    for rank, r in enumerate(result.rows[:max_rows], start=1):
        body.append([str(rank), r["id"], r["status"], *[_cell(r["params"].get(p)) for p in spec.parameters],
                     _fmt(r["speed_rmse_kmh"], ".3f"), _fmt(r["speed_max_error_kmh"], ".2f"),
                     _fmt(r["band_violations"], "d"), _fmt(r["overlap_cycles"], "d"),
                     _fmt(r["pedal_switches_per_min"], ".2f"), _fmt(r["jerk_rms_mps3"], ".2f"),
                     _fmt(r["stop_error_max_abs_m"], ".2f"), r["error"] or ", ".join(r["failed"])])
    widths = [max(len(row[i]) for row in [header, *body]) for i in range(len(header))]
    numeric = set(range(3 + len(short), len(header) - 1))

    def line(cells: Sequence[str]) -> str:
        return "  ".join(c.rjust(w) if i in numeric else c.ljust(w)
                         for i, (c, w) in enumerate(zip(cells, widths))).rstrip()

    lines = [f"sweep {spec.name} ({spec.settings.sample}, {len(result.rows)} variants of {spec.settings.scenario}"
             f"{', varying ' + ', '.join(spec.parameters) if spec.parameters else ''}): {_status_counts(result.rows)}"
             + (" (INTERRUPTED)" if result.partial else ""),
             "worst first:", line(header), "  ".join("-" * w for w in widths), *[line(r) for r in body]]
    if len(result.rows) > max_rows:
        lines.append(f"... {len(result.rows) - max_rows} more variants in sweep.csv")
    lines.append(f"result: {'PASS' if result.passed else 'FAIL'}")
    lines.append(f"outputs: {result.out_dir}/ ({', '.join(p.name for p in result.written)}, one folder per variant)")
    return "\n".join(lines)
