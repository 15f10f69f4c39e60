"""Sweep files: which bench variants ``dbw-bridge bench --sweep FILE`` runs, checked key by key.

A sweep is a base scenario and the values to vary, as a grid (every
combination) or a seeded random sample::

    name: urban-robustness
    scenario: urban             # bundled name or path (relative to this file)
    cycle: null                 # optional: a drive cycle instead of the scenario's profile (like --cycle)
    vehicle_file: null          # optional: a vehicle file (a twin) every variant runs on (like --vehicle)
    duration: null              # optional [s]: every variant this long (like --duration)
    seed: 1                     # the sweep's seed: random samples and every variant's own seed
    sample: grid                # grid (every combination, in file order) or random
    samples: 100                # random: how many variants
    expect: {rmse_kmh_max: 0.6} # optional: goals on top of the scenario's expect:
    vary:
      vehicle:                  # VehicleParams keys (docs/sim.md): mass, lags, dead times, pedal maps
        mass_kg: [1400, 1600, 2000]                              # values
        throttle_dead_time_s: {min: 0.05, max: 0.2, steps: 4}    # a range: grid: steps values, random: uniform
      calibration:              # an error of the table the bridge uses (the vehicle is not changed)
        command_scale: [0.95, 1.0, 1.05]
      noise:                    # sensor noise of the simulated vehicle
        speed_noise_mps: [0.0, 0.05]
      grade: [0.0, 0.04, profile, [[0, 0], [300, 0.06]]]        # as the scenario's overrides.grade
      scenario: [urban, hills]  # scenarios (replace the base scenario)
      cycle: [udds, hwfet]      # drive cycles (replace the profile)

Every key is checked, as in every YAML of the project: an unknown key, a wrong
type or a value out of range is a :class:`~dbw_bridge.errors.ConfigError`
naming the file and the key path (``sweep.yaml: vary.vehicle.mas_kg: unknown
key (did you mean 'mass_kg'?)``). Each variant is identified by its index in
the sweep (``v0007``), and gets its own seed from the sweep's seed and its
parameters (never from the worker or the clock): the same variant gives the
same outputs alone, in any sweep and in any order.
"""

from __future__ import annotations

import dataclasses
import hashlib
import itertools
import json
import math
import random
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from dbw_bridge.data import find_cycle, find_scenario, find_vehicle
from dbw_bridge.errors import ConfigError
from dbw_bridge.fleet import cache
from dbw_bridge.params import check_document, check_ranges, did_you_mean, from_mapping, param, read_yaml
from dbw_bridge.sim.scenario import Expect, VehicleOverrides
from dbw_bridge.sim.vehicle_model import VehicleParams

__all__ = ["MAX_VARIANTS", "SensorNoise", "SweepSettings", "SweepSpec", "TableError", "Variant", "load_sweep",
           "sweep_from_mapping", "variant_seed"]

TOP_LEVEL_KEYS = ("name", "description", "scenario", "cycle", "vehicle_file", "duration", "seed", "sample",
                  "samples", "expect", "vary")
#: ``vary:`` groups whose keys are the fields of a parameter set.
_GROUPS = ("vehicle", "calibration", "noise")
VARY_KEYS = (*_GROUPS, "grade", "scenario", "cycle")
#: More variants than this is a mistake in the file (a grid that multiplied out), not a plan.
MAX_VARIANTS = 100_000


@dataclass(frozen=True, slots=True)
class TableError:
    """An error of the calibration table the bridge drives with (the simulated vehicle is unchanged):
    each point ``(speed, accel, command)`` becomes ``(speed, accel * accel_scale,
    command * command_scale + command_offset_pct)``."""

    command_scale: float = param(1.0, "[-]", "every pedal command of the table times this (0.05 to 20)",
                                 minimum=0.05, maximum=20.0)
    command_offset_pct: float = param(0.0, "[%]", "added to every pedal command of the table (-100 to 100; refused "
                                      "where it leaves a row no brake command: for the reference table, whose "
                                      "rows brake at -100 %, from 100 x command_scale on)",
                                      minimum=-100.0, maximum=100.0)
    accel_scale: float = param(1.0, "[-]", "every acceleration of the table times this (0.05 to 20; above 1 the "
                                           "table believes the car is livelier than it is)", minimum=0.05, maximum=20.0)

    def __post_init__(self) -> None:
        check_ranges(self)

    @property
    def is_default(self) -> bool:
        """Whether the table is used as it is."""
        return self == TableError()


@dataclass(frozen=True, slots=True)
class SensorNoise:
    """Noise of the simulated vehicle's reports (``SimVehicle``'s keywords); standard deviations."""

    speed_noise_mps: float = param(0.0, "[m/s]", "VEHICLE_SPEED_RPT noise while moving (0 to 10)", minimum=0.0, maximum=10.0)
    pitch_noise_deg: float = param(0.0, "[deg]", "IMU_RPT pitch noise (0 to 10)", minimum=0.0, maximum=10.0)
    accel_noise_mps2: float = param(0.0, "[m/s^2]", "IMU_RPT LONG_ACCEL noise (0 to 10)", minimum=0.0, maximum=10.0)

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True, slots=True)
class SweepSettings:
    """The sweep file's top-level settings (everything but ``vary:`` and ``expect:``)."""

    name: str | None = param(None, "[-]", "the sweep's name (default: the file's stem)")
    description: str = param("", "[-]", "free text")
    scenario: str = param("urban", "[-]", "the base scenario: bundled name or path relative to the sweep file")
    cycle: str | None = param(None, "[-]", "a drive cycle replacing the scenario's profile (bundled name or path)")
    vehicle_file: str | None = param(None, "[-]", "a vehicle file every variant runs on, as bench --vehicle (a twin, "
                                                  "or a bundled one by name); vary.vehicle keys go on top")
    duration: float | None = param(None, "[s]", "every variant's simulated duration (default: the scenario's)")
    seed: int = param(1, "[-]", "the sweep's seed: random samples and each variant's own seed")
    sample: Literal["grid", "random"] = param("grid", "[-]", "grid: every combination; random: a seeded sample")
    samples: int | None = param(None, "[-]", "random: the number of variants")

    def __post_init__(self) -> None:
        if self.duration is not None and not (math.isfinite(self.duration) and self.duration > 0):
            raise ValueError(f"duration: must be > 0, got {self.duration}")
        if self.sample == "random" and (self.samples is None or self.samples < 1):
            raise ValueError(f"samples: a random sweep needs samples: N >= 1, got {self.samples}")
        if self.sample == "grid" and self.samples is not None:
            raise ValueError("samples: only for sample: random (a grid runs every combination)")


@dataclass(frozen=True)
class Axis:
    """One varied parameter: its key (``vehicle.mass_kg``, ``grade``, ...) and its values or range."""

    key: str
    values: tuple[Any, ...] = ()  # explicit values (or the grid of a range)
    low: float | None = None  # a range, drawn uniformly in a random sweep
    high: float | None = None


@dataclass(frozen=True)
class Variant:
    """One bench run of the sweep: ``params`` by key, in the file's order, and its own seed."""

    index: int
    id: str
    params: Mapping[str, Any]
    seed: int


@dataclass(frozen=True)
class SweepSpec:
    """A loaded sweep file: its settings, axes and variants, and the files it names (resolved)."""

    source: str
    base_dir: Path
    settings: SweepSettings
    axes: tuple[Axis, ...]
    variants: tuple[Variant, ...]
    expect: Mapping[str, Any] = field(default_factory=dict)  # checked overrides of the scenario's expect:
    scenarios: Mapping[str, Path] = field(default_factory=dict)  # as written -> resolved
    cycles: Mapping[str, Path] = field(default_factory=dict)
    vehicle_file: Path | None = None  # resolved

    @property
    def name(self) -> str:
        """The sweep's name."""
        return self.settings.name or Path(self.source).stem

    @property
    def parameters(self) -> tuple[str, ...]:
        """The varied keys, in the file's order."""
        return tuple(a.key for a in self.axes)


def variant_seed(sweep_seed: int, params: Mapping[str, Any]) -> int:
    """A variant's seed from the sweep's seed and the variant's parameters (31 bits).

    A hash of their canonical JSON: the same parameters give the same seed in
    any sweep, at any index, on any worker.
    """
    text = json.dumps({"seed": sweep_seed, "params": params}, sort_keys=True, separators=(",", ":"))
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "big") & 0x7FFFFFFF


def _round(value: float, digits: int) -> float:
    return float(f"{value:.{digits}g}")


def _resolve(kind: str, text: Any, base: Path, where: str) -> Path:
    if not isinstance(text, str) or not text:
        raise ConfigError(f"{where}: expected a {kind} name or path, got {text!r}")
    path = Path(text)
    if "/" in text or path.suffix:
        path = path if path.is_absolute() else base / path
        if not path.is_file():
            raise ConfigError(f"{where}: {path}: no such file")
        return path
    return {"scenario": find_scenario, "cycle": find_cycle, "vehicle": find_vehicle}[kind](text, where)


def _grade(value: Any, where: str) -> float | str | tuple[tuple[float, float], ...]:
    """A grade as the scenario's ``overrides.grade`` takes it (checked by :class:`VehicleOverrides`)."""
    if isinstance(value, list):
        try:
            value = tuple((float(x), float(g)) for x, g in value)
        except (TypeError, ValueError):
            raise ConfigError(f"{where}: expected [[position_m, grade], ...], got {value!r}") from None
    elif isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise ConfigError(f"{where}: expected a number, 'profile' or [[position_m, grade], ...], got {value!r}")
    elif not isinstance(value, str):
        value = float(value)
    try:
        dataclasses.replace(VehicleOverrides(), grade=value)
    except ValueError as error:
        raise ConfigError(f"{where}: {error}") from None
    return value


_PARAMETER_SETS: dict[str, type] = {"vehicle": VehicleParams, "calibration": TableError, "noise": SensorNoise}


def _check_value(group: str, key: str, value: Any, where: str) -> Any:
    """``value`` of ``group.key`` checked through the parameter set's own loader (key path in errors)."""
    cls = _PARAMETER_SETS[group]
    built = from_mapping(cls, {key: value}, where)
    return getattr(built, key)


def _values_or_range(group: str, key: str, value: Any, where: str, sample: str) -> Axis:
    path = f"{group}.{key}"
    if isinstance(value, list):
        if not value:
            raise ConfigError(f"{where}: expected at least one value")
        checked = tuple(_check_value(group, key, v, where.rsplit(".", 1)[0]) for v in value)
        return Axis(path, checked)
    if isinstance(value, Mapping):
        for k in value:
            if k not in ("min", "max", "steps"):
                raise ConfigError(f"{where}.{k}: unknown key{did_you_mean(str(k), ('min', 'max', 'steps'))}")
        if "min" not in value or "max" not in value:
            raise ConfigError(f"{where}: a range needs min: and max:")
        low = _check_value(group, key, value["min"], where.rsplit(".", 1)[0])
        high = _check_value(group, key, value["max"], where.rsplit(".", 1)[0])
        if not isinstance(low, float) or not isinstance(high, float) or not low <= high:
            raise ConfigError(f"{where}: expected numbers with min <= max, got {value['min']!r}, {value['max']!r}")
        steps = value.get("steps")
        if sample == "grid":
            if isinstance(steps, bool) or not isinstance(steps, int) or steps < 1:
                raise ConfigError(f"{where}.steps: a range in a grid sweep needs steps: N >= 1, got {steps!r}")
            grid = (low,) if steps == 1 else tuple(_round(low + (high - low) * i / (steps - 1), 12)
                                                   for i in range(steps))
            return Axis(path, grid, low, high)
        if steps is not None:
            raise ConfigError(f"{where}.steps: only in a grid sweep (a random sweep draws uniformly in [min, max])")
        return Axis(path, (), low, high)
    return Axis(path, (_check_value(group, key, value, where.rsplit(".", 1)[0]),))


def _axes(vary: Any, source: str, base: Path, sample: str) -> tuple[list[Axis], dict[str, Path], dict[str, Path]]:
    where = f"{source}: vary"
    if not isinstance(vary, Mapping) or not vary:
        raise ConfigError(f"{where}: expected a mapping of what to vary ({', '.join(VARY_KEYS)})")
    axes: list[Axis] = []
    scenarios: dict[str, Path] = {}
    cycles: dict[str, Path] = {}
    for group, spec in vary.items():
        group = str(group)
        if group not in VARY_KEYS:
            raise ConfigError(f"{where}.{group}: unknown key{did_you_mean(group, VARY_KEYS)}")
        if group in _GROUPS:
            if not isinstance(spec, Mapping) or not spec:
                raise ConfigError(f"{where}.{group}: expected a mapping of {_PARAMETER_SETS[group].__name__} keys")
            known = [f.name for f in dataclasses.fields(_PARAMETER_SETS[group])]
            for key, value in spec.items():
                key = str(key)
                if key not in known:
                    raise ConfigError(f"{where}.{group}.{key}: unknown key{did_you_mean(key, known)}")
                axes.append(_values_or_range(group, key, value, f"{where}.{group}.{key}", sample))
            continue
        values = spec if isinstance(spec, list) else [spec]  # one value alone is a list of one
        if not isinstance(values, list) or not values:
            raise ConfigError(f"{where}.{group}: expected a list of values")
        if group == "grade":
            axes.append(Axis("grade", tuple(_grade(v, f"{where}.grade[{i}]") for i, v in enumerate(values))))
        else:
            table = scenarios if group == "scenario" else cycles
            for i, v in enumerate(values):
                resolved = _resolve(group, v, base, f"{where}.{group}[{i}]")
                table[v] = resolved
            axes.append(Axis(group, tuple(values)))
    return axes, scenarios, cycles


def _variants(axes: list[Axis], settings: SweepSettings) -> list[dict[str, Any]]:
    if settings.sample == "grid":
        total = math.prod(len(a.values) for a in axes)
        if total > MAX_VARIANTS:
            raise ConfigError(f"vary: the grid has {total:,} combinations, more than {MAX_VARIANTS:,}; "
                              "use fewer values or sample: random")
        return [dict(zip((a.key for a in axes), combo)) for combo in itertools.product(*(a.values for a in axes))]
    if settings.samples > MAX_VARIANTS:  # type: ignore[operator]
        raise ConfigError(f"samples: {settings.samples:,} is more than {MAX_VARIANTS:,}")
    rng = random.Random(settings.seed)
    result = []
    for _ in range(settings.samples):  # type: ignore[arg-type]
        params: dict[str, Any] = {}
        for a in axes:
            if a.low is not None and not a.values:
                params[a.key] = _round(rng.uniform(a.low, a.high), 6)  # type: ignore[arg-type]
            else:
                params[a.key] = a.values[rng.randrange(len(a.values))]
        result.append(params)
    return result


def _jsonable(value: Any) -> Any:
    if isinstance(value, tuple):
        return [_jsonable(v) for v in value]
    return value


def sweep_from_mapping(document: Any, source: str = "<sweep>", base: Path | None = None) -> SweepSpec:
    """Check a parsed sweep file (see :func:`load_sweep`)."""
    base = base if base is not None else Path.cwd()
    document = check_document(document, source, TOP_LEVEL_KEYS, "with a 'vary:' key", required="vary",
                              hint=f"what to vary: {', '.join(VARY_KEYS)}")
    settings = from_mapping(SweepSettings, {k: v for k, v in document.items() if k not in ("vary", "expect")},
                            source)
    scenario = _resolve("scenario", settings.scenario, base, f"{source}: scenario")
    # a bad base scenario is the sweep file's error, before any work; kept for the summary's goals (sweeps._goals)
    cache.cached_scenario(str(Path(scenario).resolve()))
    cycle = _resolve("cycle", settings.cycle, base, f"{source}: cycle") if settings.cycle is not None else None
    vehicle_file = None
    if settings.vehicle_file is not None:
        from dbw_bridge.sim.twin import load_vehicle

        vehicle_file = _resolve("vehicle", settings.vehicle_file, base, f"{source}: vehicle_file")
        load_vehicle(vehicle_file)  # checked now (its keys, its table)
    expect = document.get("expect") or {}
    from_mapping(Expect, expect, f"{source}: expect")  # checked now, applied to each variant's scenario
    axes, scenarios, cycles = _axes(document["vary"], source, base, settings.sample)
    for name, path in scenarios.items():
        cache.cached_scenario(str(Path(path).resolve()))
    scenarios.setdefault(settings.scenario, scenario)
    if cycle is not None:
        cycles.setdefault(settings.cycle, cycle)  # type: ignore[index]
    try:
        combos = _variants(axes, settings)
    except ConfigError as error:
        raise ConfigError(f"{source}: {error}") from None
    width = max(4, len(str(len(combos) - 1)))
    variants = tuple(Variant(i, f"v{i:0{width}d}", params, variant_seed(settings.seed, {
        k: _jsonable(v) for k, v in params.items()})) for i, params in enumerate(combos))
    return SweepSpec(source, base, settings, tuple(axes), variants, dict(expect), scenarios, cycles, vehicle_file)


def load_sweep(path: str | Path) -> SweepSpec:
    """Load and check the sweep file at ``path`` (paths inside are relative to it).

    :raises ConfigError: unreadable file, invalid YAML, or a bad key or value (file and key path named).
    """
    path = Path(path)
    return sweep_from_mapping(read_yaml(path), str(path), path.parent.resolve())
