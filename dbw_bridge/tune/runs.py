"""One bench run of the tuning as a fleet task, and the twins perturbed by the identification's uncertainty.

A :class:`RunTask` is small (paths, numbers, the candidate's controller values)
so it travels to a Dask worker as cheaply as to this process; :func:`run_task`
builds the scenario on the twin, the bridge config (the base config with the
twin's table and the candidate's controller values; loaded once per worker
through :mod:`dbw_bridge.fleet.cache`) and runs
:func:`dbw_bridge.sim.bench.run_bench` without outputs. It returns the
metrics that describe the drive (never the wall-clock ones), so a run gives
the same numbers on any worker, in any order.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import dbw_bridge
from dbw_bridge.errors import DbwError
from dbw_bridge.fleet import cache
from dbw_bridge.tune.conf import with_values

__all__ = ["METRIC_KEYS", "RunTask", "perturbed_twins", "run_task"]

#: The metrics a run returns (deterministic: no wall-clock figure).
METRIC_KEYS = ("speed_rmse_kmh", "speed_max_error_kmh", "band_violations", "band_violation_s", "overlap_cycles",
               "pedal_switches_per_min", "jerk_rms_mps3", "stop_error_max_abs_m", "unexpected_disengagements",
               "engaged_s", "sim_seconds")
#: Plot samples kept per run when a task asks for them [s].
PLOT_STEP_S = 0.2


@dataclass(frozen=True, slots=True)
class RunTask:
    """One bench run: the twin (perturbed by ``vehicle``) with the controller values ``control``."""

    scenario: str  #: absolute path of the base scenario
    cycle: str | None  #: absolute path of a drive cycle, None: the scenario's profile
    duration: float | None  #: simulated seconds, None: the whole cycle
    config: str  #: absolute path of the base bridge config
    vehicle_file: str  #: absolute path of the twin
    vehicle: tuple[tuple[str, float], ...] = ()  #: VehicleParams keys replaced (a perturbed twin)
    control: tuple[tuple[str, Any], ...] = ()  #: dotted controller keys replaced (the candidate)
    plot: bool = False  #: also return the speeds and the error over time
    planner: tuple[tuple[str, Any], ...] = ()  #: planner node parameters replaced (``accel_lead_s``)
    planner_class: str | None = None  #: the planner node's class instead of the scenario's (the delay study)
    version: str = dbw_bridge.__version__


def build_run(task: RunTask) -> tuple[Any, Any]:
    """The task's scenario (on the twin, perturbed) and bridge config (twin's table, candidate's values).

    :raises ConfigError: a value the controller or the vehicle refuses.
    """
    from dbw_bridge.sim.scenario import NodeSpec
    from dbw_bridge.sim.twin import apply_vehicle, bridge_config, vehicle_params

    twin = cache.cached_vehicle(task.vehicle_file)
    if task.vehicle:
        twin = dataclasses.replace(twin, params=vehicle_params(dict(task.vehicle), f"{twin.name}: perturbed",
                                                               base=twin.params))
    scenario = apply_vehicle(cache.cached_scenario(task.scenario), twin)
    if task.planner or task.planner_class:
        params = {**scenario.planner.params, **dict(task.planner)}
        planner = NodeSpec(task.planner_class or scenario.planner.cls, params)
        scenario = dataclasses.replace(scenario, planner=planner)
    config = bridge_config(cache.cached_config(task.config), twin)
    if task.control:
        config = dataclasses.replace(config, control=with_values(config.control, dict(task.control)))
    return scenario, config


def run_task(task: RunTask) -> dict[str, Any]:
    """Run one task (see the module docstring): ``{"error": None, metric: value, ...}`` or ``{"error": why}``."""
    from dbw_bridge.sim.bench import run_bench

    if task.version != dbw_bridge.__version__:
        return {"error": f"this worker runs dbw-bridge {dbw_bridge.__version__}, the client {task.version}"}
    table_log = logging.getLogger("dbw_bridge.control.calibration")
    level = table_log.level
    table_log.setLevel(logging.ERROR)  # the table's coverage warning: the client says it once, not every run
    try:
        scenario, config = build_run(task)
        result = run_bench(scenario, None, profile=task.cycle, duration=task.duration, config=config,
                           write_report=False)
    except (DbwError, ValueError) as error:
        return {"error": str(error) if isinstance(error, DbwError) else f"{type(error).__name__}: {error}"}
    finally:
        table_log.setLevel(level)
    m = result.metrics
    out: dict[str, Any] = {"error": None}
    out.update({k: m.get(k) for k in METRIC_KEYS})
    out["failed_checks"] = [c.name for c in result.checks if not c.passed]
    if task.plot:
        out["plot"] = _thin(result.plot)
    return out


def _thin(plot: Mapping[str, Any]) -> dict[str, list[float]]:
    """The bench's plot series every :data:`PLOT_STEP_S` (lists: they travel and serialise as they are)."""
    t = list(plot.get("t", ()))
    keep = []
    next_t = -math.inf
    for i, x in enumerate(t):
        if x >= next_t:
            keep.append(i)
            next_t = x + PLOT_STEP_S - 1e-9
    return {k: [float(plot[k][i]) for i in keep] for k in ("t", "target", "speed", "error") if k in plot}


# --- perturbed twins ---------------------------------------------------------------------------

#: How each identified key makes the car harder to control when it grows (+1) or shrinks (-1).
_HARDER = {
    "throttle_tau_s": 1, "throttle_dead_time_s": 1, "brake_tau_s": 1, "brake_dead_time_s": 1,
    "throttle_deadzone_pct": 1, "brake_deadzone_pct": 1,
    "max_drive_force_n": -1, "max_power_w": -1, "brake_gain_n_per_pct": -1,
    "drag_area_m2": 1, "rolling_coeff": 1, "creep_force_n": 1, "creep_fade_speed_mps": 1,
}


def perturbed_twins(params: Any, uncertainty: Mapping[str, float], sigmas: float
                    ) -> list[tuple[str, tuple[tuple[str, float], ...]]]:
    """The robustness twins: ``(name, VehicleParams changes)``.

    The two corners of the identification's uncertainty, every key with a
    standard error moved by ``sigmas`` of them: the car harder to drive
    (lags and dead times up, weaker drive and brakes, larger deadzones, more
    drag and creep) and easier (the other way). The simulator takes a dead
    time off its 10 ms step as it is (:mod:`dbw_bridge.sim.vehicle_model`),
    so each twin is 2 standard errors away, not a whole step. None without
    any standard error.
    """
    keys = [k for k in _HARDER if uncertainty.get(k, 0.0) > 0.0]
    if not keys:
        return []
    out = []
    for name, sign in (("harder", 1), ("easier", -1)):
        changes = tuple((key, round(max(0.0, getattr(params, key) + sign * _HARDER[key] * sigmas * uncertainty[key]),
                                    9)) for key in keys)
        out.append((f"{name} ({sigmas:g} sigma)", changes))
    return out

