"""Vehicle files: a simulated vehicle's parameters in YAML (``--vehicle FILE``), and the twin.

``dbw-bridge calibrate --identify`` writes ``twin.yaml``: the
:class:`~dbw_bridge.sim.vehicle_model.VehicleParams` identified from a
calibration drive (what the data could not determine taken from the
reference vehicle and listed as assumed), their standard errors, and the
calibration table fitted to the same drive. ``dbw-bridge bench --vehicle FILE``
and ``dbw-bridge sim --vehicle FILE`` run any scenario on that vehicle. A
hand-written vehicle file needs only ``vehicle:`` (missing keys are the
reference vehicle's)::

    vehicle:                    # VehicleParams keys, SI units (docs/calibration.md, "The twin")
      mass_kg: 2080.0
      throttle_tau_s: 0.35
    calibration: table.csv      # optional: the bench's bridge drives with this table (relative to this file)
    uncertainty:                # optional: standard errors, in the keys' units
      throttle_tau_s: 0.003
    identified: [throttle_tau_s]   # optional, for the reader: keys the identification determined
    assumed: [mass_kg]             # optional: keys it took from the reference vehicle
    source: {...}                  # optional, for the reader: where the file came from

Order on a scenario (:func:`apply_vehicle`): the file's vehicle first, then
the scenario's own ``vehicle.params.params`` keys, then its ``overrides:``
(``mass_scale``, ``extra_dead_time_s``) as without ``--vehicle``.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbw_bridge.config import BridgeConfig
from dbw_bridge.control.calibration import CalibrationError, CalibrationTable
from dbw_bridge.errors import ConfigError
from dbw_bridge.fileio import atomic_write
from dbw_bridge.params import check_document, did_you_mean, from_mapping, read_yaml
from dbw_bridge.sim.network import load_node_class
from dbw_bridge.sim.scenario import NodeSpec, Scenario
from dbw_bridge.sim.vehicle_model import VehicleParams

__all__ = ["TOP_LEVEL_KEYS", "VEHICLE_PERIOD_S", "VehicleFile", "apply_vehicle", "bridge_config", "load_vehicle",
           "measured_dead_time", "sim_dead_time", "vehicle_params", "vehicle_yaml", "write_vehicle"]

TOP_LEVEL_KEYS = ("vehicle", "calibration", "uncertainty", "identified", "assumed", "source")
#: The simulated vehicle's step (``SimVehicle``'s default ``period_s``): its actuators move once per step.
VEHICLE_PERIOD_S = 0.01
_FIELDS = {f.name: f for f in dataclasses.fields(VehicleParams)}


@dataclass(frozen=True)
class VehicleFile:
    """A loaded vehicle file (see the module docstring)."""

    params: VehicleParams
    path: Path | None = None
    calibration: Path | None = None  #: absolute, checked to load as a table
    uncertainty: Mapping[str, float] = field(default_factory=dict)  #: VehicleParams key -> standard error
    identified: tuple[str, ...] = ()
    assumed: tuple[str, ...] = ()
    source: Mapping[str, Any] = field(default_factory=dict)

    @property
    def name(self) -> str:
        """The file's name (or ``<vehicle>``)."""
        return str(self.path) if self.path is not None else "<vehicle>"


def sim_dead_time(dead_time_s: float, period_s: float = VEHICLE_PERIOD_S) -> float:
    """The simulator's ``*_dead_time_s`` that gives a measured (continuous-time) dead time.

    The simulated vehicle holds over each ``period_s`` step its actuator's
    first-order response at the step's end, half a step ahead of a continuous
    lag on average. So a parameter ``d`` shows as ``d - period_s / 2`` from
    command frame to response; this returns the measured value plus half a
    step, unrounded: the simulator takes a dead time off its step grid as it
    is (the command switches inside the step, :class:`~dbw_bridge.sim.vehicle_model.VehicleModel`).
    """
    return max(0.0, round(dead_time_s + period_s / 2, 9))


def measured_dead_time(sim_dead_time_s: float, period_s: float = VEHICLE_PERIOD_S) -> float:
    """The continuous-time dead time a simulated vehicle shows for its ``*_dead_time_s`` (inverse of
    :func:`sim_dead_time`): less half a step (0 for less than that)."""
    return max(0.0, round(sim_dead_time_s - period_s / 2, 9))


def _unit_hint(key: str) -> str:
    f = _FIELDS.get(key)
    if f is None:
        return ""
    unit = f.metadata.get("unit", "")
    low, high = f.metadata.get("min"), f.metadata.get("max")
    allowed = f", allowed {low:g} to {high:g}" if low is not None and high is not None else ""
    return f" ({key} is in {unit}{allowed})" if unit else ""


def vehicle_params(mapping: Any, where: str, base: VehicleParams | None = None) -> VehicleParams:
    """:class:`VehicleParams` from a mapping of its keys; errors name the key path, its unit and range.

    :raises ConfigError: not a mapping, an unknown key (with a suggestion), a wrong type, a value out of range.
    """
    try:
        return from_mapping(VehicleParams, mapping, where, base if base is not None else VehicleParams())
    except ConfigError as error:
        text = str(error)
        match = re.match(rf"{re.escape(where)}\.(\w+): ", text)
        hint = _unit_hint(match.group(1)) if match and "unknown key" not in text else ""
        raise ConfigError(text + hint) from error


def _key_list(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(k, str) for k in value):
        raise ConfigError(f"{where}: expected a list of vehicle keys, got {value!r}")
    for i, key in enumerate(value):
        if key not in _FIELDS:
            raise ConfigError(f"{where}[{i}]: {key!r} is not a vehicle key{did_you_mean(key, _FIELDS)}")
    return tuple(value)


def _uncertainty(value: Any, where: str) -> dict[str, float]:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ConfigError(f"{where}: expected a mapping of vehicle keys to standard errors, got {value!r}")
    out = {}
    for key, se in value.items():
        key = str(key)
        if key not in _FIELDS:
            raise ConfigError(f"{where}.{key}: not a vehicle key{did_you_mean(key, _FIELDS)}")
        if isinstance(se, bool) or not isinstance(se, (int, float)) or not math.isfinite(se) or se < 0:
            raise ConfigError(f"{where}.{key}: expected a standard error >= 0{_unit_hint(key)}, got {se!r}")
        out[key] = float(se)
    return out


def vehicle_from_mapping(document: Any, source: str = "<vehicle>", base_dir: Path | None = None) -> VehicleFile:
    """Check a parsed vehicle file (see :func:`load_vehicle`)."""
    document = check_document(document, source, TOP_LEVEL_KEYS, "with a 'vehicle:' key", required="vehicle",
                              hint="the VehicleParams keys, e.g. 'vehicle: {mass_kg: 1600}'")
    params = vehicle_params(document["vehicle"], f"{source}: vehicle")
    calibration = None
    if document.get("calibration") is not None:
        value = document["calibration"]
        if not isinstance(value, str):
            raise ConfigError(f"{source}: calibration: expected a table path, got {value!r}")
        calibration = (base_dir or Path.cwd()) / value
        try:
            CalibrationTable.from_csv(calibration)
        except FileNotFoundError:
            raise ConfigError(f"{source}: calibration: {calibration}: no such file") from None
        except (OSError, CalibrationError) as error:
            raise ConfigError(f"{source}: calibration: {error}") from error
    uncertainty = _uncertainty(document.get("uncertainty"), f"{source}: uncertainty")
    identified = _key_list(document.get("identified"), f"{source}: identified")
    assumed = _key_list(document.get("assumed"), f"{source}: assumed")
    info = document.get("source")
    if info is not None and not isinstance(info, Mapping):
        raise ConfigError(f"{source}: source: expected a mapping, got {info!r}")
    return VehicleFile(params, Path(source) if source != "<vehicle>" else None, calibration, uncertainty,
                       identified, assumed, dict(info or {}))


def load_vehicle(path: str | Path) -> VehicleFile:
    """Load and check the vehicle file at ``path`` (paths inside are relative to it).

    :raises ConfigError: unreadable file, invalid YAML, or a bad key (file, key path, unit and range named).
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"{path}: no such vehicle file")
    return vehicle_from_mapping(read_yaml(path), str(path), path.parent)


def _number(value: float) -> str:
    return f"{value:.6g}" if value != 0 else "0.0"


def vehicle_yaml(vehicle: VehicleFile, header: Sequence[str] = (), calibration: str | None = None) -> str:
    """The YAML text of a vehicle file: every VehicleParams key with its unit and description.

    :param calibration: the ``calibration:`` value to write (a path relative to the file).
    """
    lines = [f"# {h}" if h else "#" for h in header]
    lines.append("vehicle:  # VehicleParams [SI units]; docs/calibration.md, \"The twin\"")
    for name, f in _FIELDS.items():
        status = ("identified" if name in vehicle.identified else "assumed" if name in vehicle.assumed else "")
        se = vehicle.uncertainty.get(name)
        note = f", +- {se:.3g}" if se is not None else ""
        comment = f"{f.metadata.get('unit', '')} {f.metadata.get('doc', '')}"
        if status:
            comment += f" ({status}{note})"
        lines.append(f"  {name}: {_number(getattr(vehicle.params, name))}  # {comment}")
    if calibration is not None:
        lines.append(f"calibration: {_quote(calibration)}  # the table fitted to the same drive (relative to this file)")
    if vehicle.uncertainty:
        lines.append("uncertainty:  # standard errors of the identified keys, in their units")
        lines += [f"  {k}: {v:.6g}" for k, v in vehicle.uncertainty.items()]
    for key, values in (("identified", vehicle.identified), ("assumed", vehicle.assumed)):
        if values:
            lines.append(f"{key}: [{', '.join(values)}]")
    if vehicle.source:
        import yaml

        lines.append("source:")
        text = yaml.safe_dump(dict(vehicle.source), sort_keys=False, default_flow_style=False, width=100)
        lines += ["  " + line for line in text.splitlines()]
    return "\n".join(lines) + "\n"


def _quote(text: str) -> str:
    import yaml

    return yaml.safe_dump(text, default_style=None).splitlines()[0] if text else "''"


def write_vehicle(path: str | Path, vehicle: VehicleFile, header: Sequence[str] = ()) -> VehicleFile:
    """Write ``vehicle`` to ``path`` atomically, after checking the text loads back as the same vehicle.

    A calibration table is referred to relative to ``path``'s directory.

    :raises ConfigError: the text would not load (nothing is written).
    """
    path = Path(path)
    calibration = None
    if vehicle.calibration is not None:
        table = Path(vehicle.calibration).resolve()
        try:
            calibration = str(table.relative_to(path.parent.resolve()))
        except ValueError:
            calibration = str(table)
    text = vehicle_yaml(vehicle, header, calibration)
    import yaml

    loaded = vehicle_from_mapping(yaml.safe_load(text), str(path), path.parent)
    with atomic_write(path) as handle:
        handle.write(text)
    return loaded


# --- on a scenario ---------------------------------------------------------------------


def apply_vehicle(scenario: Scenario, vehicle: VehicleFile) -> Scenario:
    """``scenario`` on ``vehicle``: its vehicle node gets the file's parameters (see the module docstring).

    :raises ConfigError: the scenario's vehicle class takes no ``params``, or its own
        ``vehicle.params.params`` are not VehicleParams keys.
    """
    spec = scenario.vehicle
    try:
        cls = load_node_class(spec.cls)
        signature = inspect.signature(cls)
        takes = "params" in signature.parameters or any(
            p.kind is p.VAR_KEYWORD for p in signature.parameters.values())
    except (ValueError, TypeError) as error:
        raise ConfigError(f"{scenario.source}: vehicle.class: {error}") from None
    if not takes:
        raise ConfigError(f"{scenario.source}: vehicle.class: {spec.cls} takes no 'params', so it cannot run "
                          f"{vehicle.name}")
    own = spec.params.get("params")
    params = vehicle.params
    if isinstance(own, VehicleParams):
        params = own  # a scenario built in code with a whole vehicle: it wins, as its keys would
    elif own is not None:
        params = vehicle_params(own, f"{scenario.source}: vehicle.params.params", base=vehicle.params)
    node = NodeSpec(spec.cls, {**spec.params, "params": params})
    return dataclasses.replace(scenario, vehicle=node)


def bridge_config(config: BridgeConfig, vehicle: VehicleFile) -> BridgeConfig:
    """``config`` with the vehicle file's calibration table, if it names one (else ``config`` itself)."""
    if vehicle.calibration is None:
        return config
    table = CalibrationTable.from_csv(vehicle.calibration)
    return dataclasses.replace(config, calibration_path=vehicle.calibration, calibration=table)
