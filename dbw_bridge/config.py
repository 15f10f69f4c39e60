"""Typed, immutable bridge configuration loaded from YAML.

A config maps the bridge's *roles* (speed, gear, pitch, driver inputs, the
planner's target, the command outputs) onto messages and signals of one DBC,
names each message's end-to-end scheme, and carries the supervisor's and the
controller's tunables. Paths inside a config are relative to the config file.

Every problem is one :class:`~dbw_bridge.errors.ConfigError` naming the file,
the key path and what is wrong, e.g.::

    configs/x.yaml: inputs.speed.signal: 'VEH_SPD' is not a signal of VEHICLE_SPEED_RPT (did you mean 'VEH_SPEED'?)
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dbw_bridge.codec import DbcCodec, MessageLayout, load_layouts
from dbw_bridge.codec_layout import bit_positions
from dbw_bridge.control.calibration import CalibrationTable
from dbw_bridge.control.conf import LonControllerConf
from dbw_bridge.data import find_config
from dbw_bridge.e2e import SCHEMES, make_scheme
from dbw_bridge.errors import ConfigError, DbcError, InvalidValue
from dbw_bridge.params import did_you_mean, from_mapping, param, read_yaml
from dbw_bridge.physics import GRAVITY, KMH_PER_MPS, MPS_PER_MPH
from dbw_bridge.record_conf import RecordConf
from dbw_bridge.safety.conf import MAX_ACC_CEILING, VEHICLE_MAX_SPEED_CEILING, SafetyConf, timeout_ceiling
from dbw_bridge.safety.reductions import KEYS as ACKNOWLEDGE_KEYS
from dbw_bridge.safety.reductions import find_reductions, unacknowledged

log = logging.getLogger(__name__)

# --- the bridge's vocabulary -------------------------------------------------

#: SI unit of each physical quantity, and the DBC units that convert to it (factor).
QUANTITIES: dict[str, tuple[str, dict[str, float]]] = {
    "speed": ("m/s", {"m/s": 1.0, "km/h": 1 / KMH_PER_MPS, "kph": 1 / KMH_PER_MPS, "kmh": 1 / KMH_PER_MPS,
                      "mph": MPS_PER_MPH}),
    "accel": ("m/s^2", {"m/s^2": 1.0, "m/s2": 1.0, "m/s²": 1.0, "m/s/s": 1.0, "g": GRAVITY}),
    "angle": ("rad", {"rad": 1.0, "deg": math.pi / 180, "°": math.pi / 180}),
    "distance": ("m", {"m": 1.0, "cm": 0.01, "km": 1000.0}),
    "percent": ("%", {"%": 1.0, "pct": 1.0}),
    "flag": ("", {"": 1.0}),
    "enum": ("", {"": 1.0}),
}

#: The bridge's own names for enum inputs; a config maps DBC values onto these.
ENUMS: dict[str, tuple[str, ...]] = {
    "gear": ("park", "reverse", "neutral", "drive", "invalid"),
    "direction": ("standstill", "forward", "reverse", "invalid"),
    "target_direction": ("forward", "reverse"),
}

#: Input roles: quantity, and the group that shares freshness and requiredness semantics.
INPUT_ROLES: dict[str, str] = {
    "speed": "speed",
    "speed_valid": "flag",
    "direction": "enum",
    "gear": "enum",
    "pitch": "angle",
    "long_accel": "accel",
    "imu_valid": "flag",
    "driver_brake_pedal": "percent",
    "driver_throttle_pedal": "percent",
    "brake_pressed": "flag",
    "disengage_button": "flag",
    "target_speed": "speed",
    "target_accel": "accel",
    "stop_distance": "distance",
    "engage_request": "flag",
    "target_direction": "enum",
    # the car's own longitudinal automation (cruise control, ACC, openpilot) is driving: calibration leaves
    # those samples out (docs/calibration.md); the bridge hands an engaged car back (docs/safety.md)
    "cruise_active": "flag",
}

#: Roles required by default (a config may override with ``required:``, acknowledged for a safety input).
REQUIRED_BY_DEFAULT = frozenset({
    "speed", "gear", "target_speed", "engage_request",
    "brake_pressed", "driver_brake_pedal", "driver_throttle_pedal", "disengage_button",
})

#: What a ``long_accel`` input measures: an accelerometer's specific force (a + g*sin(pitch)), or
#: the kinematic acceleration dv/dt with gravity removed by the sender.
ACCEL_KINDS = ("specific_force", "kinematic")

#: Roles that come from the planner (their timeout is the target timeout).
TARGET_ROLES = frozenset({"target_speed", "target_accel", "stop_distance", "engage_request", "target_direction"})

#: Output roles and the fields each maps to a DBC signal (required fields first).
OUTPUT_ROLES: dict[str, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "throttle": (("command", "enable"), ()),
    "brake": (("command", "enable"), ()),
    "status": (("state",), ("fault_flags", "accel_cmd")),
}
# No acceleration command output: it would have no enable and no envelope (a vehicle would read the 0 m/s^2
# sent while OFF as "hold this speed"). The request is reported in the status frame's ``accel_cmd``.

#: The DBW_STATE names that a status output's state signal must be able to carry.
STATE_NAMES = ("OFF", "READY", "ENGAGED", "SAFE_STOP", "FAULT")

COMBINE = ("mean", "min", "max")


# --- the typed result --------------------------------------------------------


@dataclass(frozen=True, slots=True)
class BusConfig:
    """How the daemon opens the CAN bus through python-can (flags override these)."""

    interface: str = param("socketcan", "[-]", "python-can interface: socketcan, virtual, pcan, kvaser, slcan, ...")
    channel: str = param("vcan0", "[-]", "the interface's channel (e.g. can0)")
    bitrate: int | None = param(500000, "[bit/s]", "bus bitrate, > 0 (null: the interface's own setting)")
    fd: bool = param(False, "[-]", "open the bus as CAN FD")
    receive_own_messages: bool = param(False, "[-]", "the interface echoes the bridge's own frames back to it")

    def __post_init__(self) -> None:
        """:raises InvalidValue: ``"field: problem"`` (config key and flags share this check)."""
        for name in ("interface", "channel"):
            if not isinstance(getattr(self, name), str) or not getattr(self, name):
                raise InvalidValue(name, f"expected a non-empty name, got {getattr(self, name)!r}")
        bitrate = self.bitrate
        if bitrate is not None and (isinstance(bitrate, bool) or not isinstance(bitrate, int) or bitrate <= 0):
            raise InvalidValue("bitrate", f"expected a positive number of bit/s (or null), got {bitrate!r}")


@dataclass(frozen=True, slots=True)
class MessageConfig:
    """One message the bridge receives or sends, with its E2E protection."""

    name: str
    frame_id: int
    is_extended_id: bool
    length: int
    period: float | None  # [s] from the DBC's GenMsgCycleTime, or the config's ``period``
    e2e: str  # scheme name
    e2e_options: Mapping[str, Any]
    max_counter_delta: int


@dataclass(frozen=True, slots=True)
class InputConfig:
    """One input role resolved against the DBC: where it is, how to convert it, when it is stale."""

    role: str
    message: str
    frame_id: int
    signals: tuple[str, ...]
    combine: str | None  # None for a single signal
    dbc_unit: str
    si_unit: str
    factor: float  # SI value = DBC value * factor
    values: Mapping[int, str] | None  # enum: raw DBC value -> bridge name
    timeout: float  # [s]
    required: bool
    minimum: float | None  # [SI], from the DBC
    maximum: float | None  # [SI], from the DBC
    kind: str | None = None  # long_accel only: one of ACCEL_KINDS
    is_float: bool = False  # an IEEE float signal (a NaN or infinite payload decodes as such)
    page: str | None = None  # the multiplexed page carrying the signals ("PAGE=2"), None: every frame
    period: float | None = None  # [s] the page's report period (a paged role only; else the message's)


@dataclass(frozen=True, slots=True)
class OutputConfig:
    """One output role: a message the bridge sends and which signal carries each field."""

    role: str
    message: str
    frame_id: int
    period: float  # [s]
    signals: Mapping[str, str]  # field -> DBC signal
    state_values: Mapping[str, int] | None = None  # status only: state name -> raw


@dataclass(frozen=True)
class BridgeConfig:
    """The whole resolved configuration. ``codec`` is the compiled DBC (restricted to used messages)."""

    source: str
    dbc_path: Path
    codec: DbcCodec = field(repr=False, compare=False)
    bus: BusConfig
    cycle_time: float
    messages: Mapping[str, MessageConfig]
    inputs: Mapping[str, InputConfig]
    outputs: Mapping[str, OutputConfig]
    safety: SafetyConf
    control: LonControllerConf
    calibration_path: Path | None
    calibration: CalibrationTable | None = field(repr=False, compare=False)
    record: RecordConf = field(default_factory=RecordConf)  # the daemon's flight recorder

    def message_by_id(self, frame_id: int) -> MessageConfig:
        """The message config of ``frame_id`` (KeyError when the bridge does not use it)."""
        for message in self.messages.values():
            if message.frame_id == frame_id:
                return message
        raise KeyError(frame_id)

    @property
    def rx_frame_ids(self) -> frozenset[int]:
        """Frame ids the bridge reads (for kernel receive filters): inputs, monitored messages, and its own
        transmit ids (a frame with one of them from another node is a transmit-ID conflict)."""
        return frozenset(m.frame_id for m in self.messages.values()) | frozenset(
            i.frame_id for i in self.inputs.values()
        )


# --- loading ------------------------------------------------------------------

TOP_LEVEL_KEYS = ("dbc", "bus", "cycle_time", "messages", "inputs", "outputs", "safety", "control", "calibration",
                  "acknowledge", "record")


class _Loader:
    """Resolves one YAML document; ``fail`` raises with the file name prefixed."""

    def __init__(self, source: str, base: Path) -> None:
        self.source = source
        self.base = base

    def fail(self, where: str, problem: str) -> ConfigError:
        return ConfigError(f"{self.source}: {where}: {problem}")

    def mapping(self, value: Any, where: str, allowed: tuple[str, ...] | None = None) -> Mapping[str, Any]:
        if value is None:
            return {}
        if not isinstance(value, Mapping):
            raise self.fail(where, f"expected a mapping, got {value!r}")
        if allowed is not None:
            for key in value:
                if key not in allowed:
                    raise self.fail(f"{where}.{key}", f"unknown key{did_you_mean(str(key), allowed)}")
        return value

    def path(self, value: Any, where: str) -> Path:
        if not isinstance(value, str) or not value:
            raise self.fail(where, f"expected a file path, got {value!r}")
        path = Path(value)
        if not path.is_absolute():
            path = (self.base / path).resolve()
        if not path.is_file():
            raise self.fail(where, f"{value!r} not found (looked at {path})")
        return path

    def message(self, catalog: _Catalog, name: Any, where: str, pages: bool = True) -> MessageLayout:
        """The DBC message ``name`` (or frame id); ``pages=False`` refuses a multiplexed one."""
        names = catalog.names
        if isinstance(name, int):
            if name not in catalog.ids:
                raise self.fail(where, f"no message with frame id {name:#x} in the DBC")
            name = catalog.ids[name]
        if not isinstance(name, str) or name not in names:
            raise self.fail(where, f"{name!r} is not a message of the DBC{did_you_mean(str(name), names)}")
        try:
            layout = catalog.message(name)
        except DbcError as error:
            raise self.fail(where, str(error)) from error
        if layout.is_multiplexed and not pages:  # the bridge encodes whole frames of one layout
            raise self.fail(where, f"{name} is multiplexed (multiplexer {', '.join(layout.multiplexers)}): the "
                                   f"bridge does not send multiplexed messages")
        return layout

    def signal(self, message: MessageLayout, name: Any, where: str) -> str:
        names = [s.name for s in message.signals]
        if not isinstance(name, str) or name not in names:
            raise self.fail(where, f"{name!r} is not a signal of {message.name}{did_you_mean(str(name), names)}")
        return name


class _Catalog:
    """The DBC's messages, compiled one by one on first use.

    A real car's DBC may hold messages the codec refuses (overlapping
    signals, say); only the messages a config uses need to compile.
    """

    def __init__(self, path: Path, use_cache: bool = True) -> None:
        self.dbc = load_layouts(path, use_cache=use_cache)  # DbcError naming the file (and line, byte)
        self.path = path
        self.names = self.dbc.names
        self.ids = self.dbc.ids
        self._index = {name: i for i, name in enumerate(self.names)}

    def message(self, name: str) -> MessageLayout:
        return self.dbc.layout(self._index[name])  # DbcError (with the file's line) for a refused one

    def codec(self, names: list[str]) -> DbcCodec:
        return DbcCodec.from_layouts(self.dbc, names)


def load_config(path: str | Path, dbc: str | Path | None = None, *, use_cache: bool = True) -> BridgeConfig:
    """Load and validate the config at ``path``; ``dbc`` overrides its ``dbc:`` key; ``use_cache=False``:
    the DBC is parsed, never taken from the layouts cache (the daemon; see :func:`codec.load_layouts`).

    ``path`` may also name a bundled config (``"reference"``, ``"toyota_rav4"``; see
    :mod:`dbw_bridge.data`).

    :raises ConfigError: for any problem, naming the file, the key path and the problem.
    """
    path = find_config(path)
    document = read_yaml(path)
    return config_from_mapping(document, source=str(path), base=path.parent, dbc=dbc, use_cache=use_cache)


def config_from_mapping(
    document: Any, source: str = "<config>", base: Path | None = None, dbc: str | Path | None = None,
    *, use_cache: bool = True,
) -> BridgeConfig:
    """Resolve an already parsed YAML document (see :func:`load_config`)."""
    loader = _Loader(source, base if base is not None else Path.cwd())
    if document is None:
        raise ConfigError(f"{source}: empty: expected a mapping with at least dbc: and inputs:")
    if not isinstance(document, Mapping):
        raise ConfigError(f"{source}: expected a mapping at the top level, got {type(document).__name__}")
    top = loader.mapping(document, "<top>", TOP_LEVEL_KEYS)

    # DBC
    if dbc is not None:
        dbc_path = Path(dbc)
        if not dbc_path.is_file():
            raise ConfigError(f"--dbc: {str(dbc)!r} not found")
    elif top.get("dbc") is None:
        raise loader.fail("dbc", "not set: give the DBC file here or with --dbc PATH")
    else:
        dbc_path = loader.path(top["dbc"], "dbc")
    try:
        catalog = _Catalog(dbc_path, use_cache)
    except DbcError as error:
        raise loader.fail("dbc", str(error)) from error

    cycle_time = top.get("cycle_time", 0.01)
    if isinstance(cycle_time, bool) or not isinstance(cycle_time, (int, float)) or not 0.001 <= cycle_time <= 1.0:
        raise loader.fail("cycle_time", f"expected a control period in seconds within 0.001..1, got {cycle_time!r}")
    cycle_time = float(cycle_time)

    bus = from_mapping(BusConfig, loader.mapping(top.get("bus"), "bus"), f"{source}: bus")
    record = from_mapping(RecordConf, loader.mapping(top.get("record"), "record"), f"{source}: record")
    if record.dir is not None:  # relative to the config file, like every path in it
        record = dataclasses.replace(record, dir=str(loader.base / record.dir))
    safety = from_mapping(SafetyConf, loader.mapping(top.get("safety"), "safety"), f"{source}: safety")
    control_section = loader.mapping(top.get("control"), "control")
    try:
        control = LonControllerConf.from_mapping(control_section, where="control")
    except ConfigError as error:
        raise ConfigError(f"{source}: {error}") from error
    if "ts" not in control_section:
        control = dataclasses.replace(control, ts=cycle_time)
    elif abs(control.ts - cycle_time) > 1e-12:
        raise loader.fail("control.ts", f"{control.ts} s differs from cycle_time {cycle_time} s (leave it out)")
    if not control.vehicle_max_speed <= VEHICLE_MAX_SPEED_CEILING:
        raise loader.fail("control.vehicle_max_speed",
                          f"{control.vehicle_max_speed!r} is above the maximum {VEHICLE_MAX_SPEED_CEILING!r} m/s "
                          "(the target speed limit; docs/safety.md)")
    if not control.max_acc <= MAX_ACC_CEILING:
        raise loader.fail("control.max_acc",
                          f"{control.max_acc!r} is above the maximum {MAX_ACC_CEILING!r} m/s^2 "
                          "(the strongest acceleration command; docs/safety.md)")

    if not top.get("inputs"):
        raise loader.fail("inputs", "missing or empty: the bridge needs its input roles (speed, gear, ...)")
    periods = _message_periods(loader, top.get("messages"))
    inputs = _load_inputs(loader, catalog, top.get("inputs"), safety, periods, cycle_time)
    outputs = _load_outputs(loader, catalog, top.get("outputs"), cycle_time)
    _check_roles(loader, inputs, outputs)
    _check_command_signals(loader, catalog, outputs, safety)
    used = {i.message for i in inputs.values()} | {o.message for o in outputs.values()}
    messages = _load_messages(loader, catalog, top.get("messages"), used, periods)
    _check_e2e_overlap(loader, catalog, messages, inputs, outputs)
    used |= set(messages)
    _check_acknowledgements(loader, top.get("acknowledge"), inputs, messages,
                            drives="throttle" in outputs or "brake" in outputs, safety=safety)

    calibration_path = None
    calibration = None
    if top.get("calibration") is not None:
        calibration_path = loader.path(top["calibration"], "calibration")
        try:
            calibration = CalibrationTable.from_csv(calibration_path)
        except (ValueError, ConfigError) as error:
            raise loader.fail("calibration", str(error)) from error
        except OSError as error:
            raise loader.fail("calibration", f"{calibration_path}: cannot read: {error.strerror or error}") from error
    elif "throttle" in outputs or "brake" in outputs:
        raise loader.fail("calibration", "not set: pedal outputs need a calibration table (CSV)")

    codec = catalog.codec(sorted(used))
    return BridgeConfig(
        source=source,
        dbc_path=dbc_path,
        codec=codec,
        bus=bus,
        cycle_time=cycle_time,
        messages=messages,
        inputs=inputs,
        outputs=outputs,
        safety=safety,
        control=control,
        calibration_path=calibration_path,
        calibration=calibration,
        record=record,
    )


INPUT_KEYS = ("message", "signal", "signals", "combine", "unit", "values", "timeout", "required", "kind", "period")


def _message_periods(loader: _Loader, section: Any) -> dict[str, float]:
    """The ``messages.<name>.period`` overrides [s] (the DBC's GenMsgCycleTime otherwise)."""
    periods: dict[str, float] = {}
    for name, spec in loader.mapping(section, "messages").items():
        if isinstance(spec, Mapping) and "period" in spec:
            period = spec["period"]
            if isinstance(period, bool) or not isinstance(period, (int, float)) or not 0.0 < period <= 10.0:
                raise loader.fail(f"messages.{name}.period", f"expected a period in seconds within 0..10, got {period!r}")
            periods[str(name)] = float(period)
    return periods


def _check_acknowledgements(loader: _Loader, section: Any, inputs: Mapping[str, InputConfig],
                            messages: Mapping[str, MessageConfig], drives: bool, safety: SafetyConf) -> None:
    """Every safety reduction acknowledged (and every acknowledgement a real one); a warning for each."""
    section = loader.mapping(section, "acknowledge", ACKNOWLEDGE_KEYS)
    acknowledged: dict[str, list[str]] = {}
    for key in ACKNOWLEDGE_KEYS:
        names = section.get(key, [])
        if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
            raise loader.fail(f"acknowledge.{key}", f"expected a list of names, got {names!r}")
        acknowledged[key] = names
    reductions = find_reductions(inputs, messages, drives, safety.direction_check)
    missing = unacknowledged(reductions, acknowledged)
    if missing:
        r = missing[0]
        raise loader.fail(r.where, f"{r.detail}; to accept that, list {r.name!r} under acknowledge.{r.key} "
                                   "(docs/safety.md, \"Acknowledged reductions\")")
    for key, names in acknowledged.items():
        real = {r.name for r in reductions if r.key == key}
        for i, name in enumerate(names):
            if name not in real:
                raise loader.fail(f"acknowledge.{key}[{i}]", f"{name!r}: nothing to acknowledge "
                                  f"({', '.join(sorted(real)) or 'no reduction of this kind'})")
    for r in reductions:
        log.warning("%s: safety reduction acknowledged (acknowledge.%s: %s): %s", loader.source, r.key, r.name,
                    r.detail)


#: The driver's pedal inputs and the safety key of the threshold their override must be able to pass.
_OVERRIDE_THRESHOLDS = {"driver_brake_pedal": "driver_brake_override_pct",
                        "driver_throttle_pedal": "driver_throttle_override_pct"}


def _load_inputs(
    loader: _Loader, codec: _Catalog, section: Any, safety: SafetyConf, periods: Mapping[str, float],
    cycle_time: float,
) -> dict[str, InputConfig]:
    section = loader.mapping(section, "inputs", tuple(INPUT_ROLES))
    result: dict[str, InputConfig] = {}
    for role, spec in section.items():
        where = f"inputs.{role}"
        spec = loader.mapping(spec, where, INPUT_KEYS)
        if "message" not in spec:
            raise loader.fail(f"{where}.message", "missing")
        message = loader.message(codec, spec["message"], f"{where}.message")
        if ("signal" in spec) == ("signals" in spec):
            raise loader.fail(where, "give exactly one of 'signal' or 'signals'")
        if "signal" in spec:
            signals = (loader.signal(message, spec["signal"], f"{where}.signal"),)
            combine = None
            if "combine" in spec:
                raise loader.fail(f"{where}.combine", "only with 'signals' (several signals)")
        else:
            raw = spec["signals"]
            if not isinstance(raw, list) or len(raw) < 2:
                raise loader.fail(f"{where}.signals", f"expected a list of two or more signals, got {raw!r}")
            signals = tuple(loader.signal(message, s, f"{where}.signals[{i}]") for i, s in enumerate(raw))
            combine = spec.get("combine", "mean")
            if combine not in COMBINE:
                raise loader.fail(f"{where}.combine", f"{combine!r} is not one of {', '.join(COMBINE)}")
        layouts = [message.signal(s) for s in signals]
        quantity = INPUT_ROLES[role]
        floats = [s.name for s in layouts if s.is_float]
        if floats and quantity in ("flag", "enum"):  # NaN is no raw value of a table, and no flag state
            raise loader.fail(where, f"{message.name}.{floats[0]} is an IEEE float signal: a {quantity} role "
                                     f"needs an integer signal")
        pages = {message.selectors(s) for s in signals}
        if len(pages) > 1:  # no frame would carry them all
            raise loader.fail(where, f"the signals are on different pages of {message.name} "
                                     f"({'; '.join(_page_text(p) or 'every frame' for p in sorted(pages))})")
        page = _page_text(pages.pop()) or None
        units = {s.unit or "" for s in layouts}
        si_unit, known = QUANTITIES[quantity]
        dbc_unit = spec.get("unit", None)
        if dbc_unit is None:
            if len(units) > 1:
                raise loader.fail(f"{where}.signals", f"the signals have different units {sorted(units)}")
            dbc_unit = units.pop()
        if not isinstance(dbc_unit, str):
            raise loader.fail(f"{where}.unit", f"expected a unit string, got {dbc_unit!r}")
        if quantity in ("flag", "enum"):
            factor = 1.0
        elif dbc_unit in known:
            factor = known[dbc_unit]
        else:
            hint = "set 'unit:' to the signal's real unit" if dbc_unit == "" else "set 'unit:' to override"
            raise loader.fail(
                f"{where}.unit" if "unit" in spec else where,
                f"unit {dbc_unit!r} of {message.name}.{signals[0]} is not a {quantity} unit "
                f"({', '.join(repr(u) for u in known)}); {hint}",
            )
        values = None
        if quantity == "enum":
            values = _load_enum_values(loader, layouts[0], role, spec.get("values"), f"{where}.values")
        elif "values" in spec:
            raise loader.fail(f"{where}.values", f"only for enum roles ({', '.join(ENUMS)})")

        period = periods.get(message.name, message.cycle_time)
        role_period = None
        if page is not None:  # the DBC's cycle time is the message's: the page's frames come less often
            role_period = spec.get("period")
            if isinstance(role_period, bool) or not isinstance(role_period, (int, float)) or \
                    not 0.0 < role_period <= 10.0:
                raise loader.fail(f"{where}.period", f"{message.name}.{signals[0]} is on page {page}: give the "
                                  f"period of that page's frames in seconds (within 0..10), got {role_period!r}")
            period = role_period = float(role_period)
        elif "period" in spec:
            raise loader.fail(f"{where}.period", f"only for a signal on a multiplexed page ({message.name} sends "
                                                 f"it in every frame: messages.{message.name}.period)")
        timeout_periods = safety.target_timeout_periods if role in TARGET_ROLES else safety.input_timeout_periods
        timeout = spec.get("timeout")
        ceiling = timeout_ceiling(role, cycle_time)
        if timeout is None:
            if period is None:
                raise loader.fail(
                    f"{where}.timeout", f"{message.name} has no cycle time in the DBC: give a timeout in seconds"
                )
            timeout = timeout_periods * period
            if not timeout <= ceiling:
                raise loader.fail(f"{where}.timeout", f"{timeout!r} s ({timeout_periods!r} periods of "
                                  f"{message.name}) is above the maximum {ceiling:.6g} s: give a timeout in seconds")
        elif isinstance(timeout, bool) or not isinstance(timeout, (int, float)) or not timeout > 0:
            raise loader.fail(f"{where}.timeout", f"expected a timeout in seconds > 0, got {timeout!r}")
        elif not timeout <= ceiling:
            raise loader.fail(f"{where}.timeout", f"{timeout!r} is above the maximum {ceiling:.6g} s (docs/safety.md)")
        required = spec.get("required", role in REQUIRED_BY_DEFAULT)
        if not isinstance(required, bool):
            raise loader.fail(f"{where}.required", f"expected true or false, got {required!r}")
        kind = None
        if role == "long_accel":
            kind = spec.get("kind", "kinematic")
            if kind not in ACCEL_KINDS:
                raise loader.fail(f"{where}.kind", f"{kind!r} is not one of {', '.join(ACCEL_KINDS)}")
        elif "kind" in spec:
            raise loader.fail(f"{where}.kind", "only for long_accel (specific_force or kinematic)")

        minimum = maximum = None
        if quantity not in ("flag", "enum"):
            mins = [s.minimum for s in layouts]
            maxs = [s.maximum for s in layouts]
            if all(m is not None for m in mins) and all(m is not None for m in maxs):
                lo, hi = min(mins), max(maxs)  # type: ignore[type-var]
                if hi > lo:  # a [0|0] range in a DBC means "not given"
                    minimum, maximum = lo * factor, hi * factor
        threshold = _OVERRIDE_THRESHOLDS.get(role)
        if threshold is not None and maximum is not None and not maximum > getattr(safety, threshold):
            raise loader.fail(where, f"the range of {message.name}.{signals[0]} ends at {maximum:g} %, not above "
                                     f"safety.{threshold} {getattr(safety, threshold):g} %: the driver could never "
                                     "take the car back (a fraction needs the DBC scaled to percent)")
        result[role] = InputConfig(
            role=role,
            message=message.name,
            frame_id=message.frame_id,
            signals=signals,
            combine=combine,
            dbc_unit=dbc_unit,
            si_unit=si_unit,
            factor=factor,
            values=values,
            timeout=float(timeout),
            required=required,
            minimum=minimum,
            maximum=maximum,
            kind=kind,
            is_float=bool(floats),
            page=page,
            period=role_period,
        )
    return result


def _page_text(selectors: tuple[tuple[str, tuple[int, ...]], ...]) -> str:
    """``PAGE=2``, ``OUTER=0, INNER=1|3``: where a signal is (empty: in every frame)."""
    return ", ".join(f"{mux}={'|'.join(map(str, values))}" for mux, values in selectors)


def _load_enum_values(loader: _Loader, layout: Any, role: str, values: Any, where: str) -> dict[int, str]:
    """Map raw DBC values (or their value-table names) onto the bridge's names for ``role``."""
    allowed = ENUMS[role]
    if values is None:
        raise loader.fail(where, f"missing: map the DBC values to {', '.join(allowed)}")
    values = loader.mapping(values, where)
    choices = dict(layout.choices or {})
    by_name = {str(name): raw for raw, name in choices.items()}
    result: dict[int, str] = {}
    for key, name in values.items():
        if isinstance(key, bool):
            raise loader.fail(f"{where}.{key}", "expected a raw value or a value-table name")
        if isinstance(key, int):
            raw = key
        elif str(key) in by_name:
            raw = by_name[str(key)]
        else:
            raise loader.fail(
                f"{where}.{key}",
                f"{key!r} is neither a number nor a value name of {layout.name}"
                f"{did_you_mean(str(key), by_name) if by_name else ''}",
            )
        if name not in allowed:
            raise loader.fail(f"{where}.{key}", f"{name!r} is not one of {', '.join(allowed)}{did_you_mean(str(name), allowed)}")
        result[raw] = name
    return result


def _check_roles(loader: _Loader, inputs: Mapping[str, InputConfig], outputs: Mapping[str, OutputConfig]) -> None:
    """Outputs the bridge could not send as configured: on a message it receives, two output roles
    on one message (each role builds its own frame), two fields of one output on one signal."""
    readers = {i.message: role for role, i in inputs.items()}
    owners: dict[str, str] = {}
    for role, out in outputs.items():
        where = f"outputs.{role}.message"
        if out.message in readers:
            raise loader.fail(where, f"{out.message} is an input message (inputs.{readers[out.message]} reads it): "
                                     "the bridge would send frames with an id it receives")
        if out.message in owners:
            raise loader.fail(where, f"{out.message} is already the message of outputs.{owners[out.message]}: "
                                     "each output role sends its own message")
        owners[out.message] = role
        carried: dict[str, str] = {}
        for key, signal in out.signals.items():
            if signal in carried:
                raise loader.fail(f"outputs.{role}.{key}", f"{signal} already carries outputs.{role}.{carried[signal]}")
            carried[signal] = key


OUTPUT_KEYS_EXTRA = ("message", "period")
#: The output fields that carry a physical command: (role, field) -> quantity. The bridge sends them in
#: SI units (percent, m/s^2), clamped into the signal's DBC range and never converted.
COMMAND_FIELDS: dict[tuple[str, str], str] = {
    ("throttle", "command"): "percent",
    ("brake", "command"): "percent",
    ("status", "accel_cmd"): "accel",
}


def _check_command_signals(loader: _Loader, codec: _Catalog, outputs: Mapping[str, OutputConfig],
                           safety: SafetyConf) -> None:
    """Refuse a command signal that cannot carry what the bridge sends (a DBC disagreeing with the bridge),
    an ENABLE signal that cannot carry 0 and 1, and a throttle output without a brake output.

    The unit must be the quantity's SI unit (a fraction, ``bar`` or ``g`` would multiply every command
    on the wire), the DBC range must hold 0 (the clamp would turn "no throttle" into the range's
    minimum, sent while braking), and a brake must reach ``max_brake_pct`` (else SAFE_STOP's brake is
    clamped to less than the safety config asks for).
    """
    if "throttle" in outputs and "brake" not in outputs:
        raise loader.fail("outputs.brake", "missing: a throttle output needs a brake output (SAFE_STOP brakes the "
                                           "car to a stop; without one every stop would coast)")
    for role in ("throttle", "brake"):
        out = outputs.get(role)
        if out is None:
            continue
        layout = codec.message(out.message).signal(out.signals["enable"])
        lo, hi = layout.minimum, layout.maximum
        ranged = lo is not None and hi is not None and hi > lo
        for value in (0.0, 1.0):  # ENABLE = 0 must go out as 0 (a clamp or a rounding must not make it "on")
            raw = (value - float(layout.offset)) / float(layout.scale)
            if (not layout.is_float and abs(raw - round(raw)) > 1e-9) or (ranged and not lo <= value <= hi):
                raise loader.fail(f"outputs.{role}.enable", f"{out.message}.{layout.name} cannot carry {value:g} "
                                                            "exactly (its scale, offset or range): ENABLE is 0 or 1")
    for (role, key), quantity in COMMAND_FIELDS.items():
        out = outputs.get(role)
        if out is None or key not in out.signals:
            continue
        where = f"outputs.{role}.{key}"
        layout = codec.message(out.message).signal(out.signals[key])
        si_unit, known = QUANTITIES[quantity]
        unit = layout.unit or ""
        if known.get(unit) != 1.0:
            raise loader.fail(where, f"unit {unit!r} of {out.message}.{layout.name} is not {si_unit!r}: the bridge "
                                     f"sends the {role} {key} in {si_unit} unconverted (fix the DBC's unit or scale)")
        zero = -float(layout.offset) / float(layout.scale)  # the raw value of a command of 0
        if not layout.is_float and (abs(zero - round(zero)) > 1e-9
                                    or not layout.raw_minimum <= round(zero) <= layout.raw_maximum):
            raise loader.fail(where, f"{out.message}.{layout.name} cannot carry a {role} {key} of 0 (its offset "
                                     f"{layout.offset:g} at a scale of {layout.scale:g}): no command could be a zero")
        lo, hi = layout.minimum, layout.maximum
        if lo is None or hi is None or not hi > lo:  # no range given: the encoder's raw range holds
            continue
        if not lo <= 0.0 <= hi:
            raise loader.fail(where, f"the range [{lo:g}|{hi:g}] of {out.message}.{layout.name} does not hold 0: "
                                     f"a {role} {key} of 0 would be sent as {lo if lo > 0 else hi:g} {si_unit}")
        if role == "brake" and hi < safety.max_brake_pct:
            raise loader.fail(where, f"the range [{lo:g}|{hi:g}] of {out.message}.{layout.name} ends below "
                                     f"safety.max_brake_pct {safety.max_brake_pct:g} %: a safe stop would be clamped "
                                     f"to {hi:g} % (lower max_brake_pct, or fix the DBC)")


def _load_outputs(loader: _Loader, codec: _Catalog, section: Any, cycle_time: float) -> dict[str, OutputConfig]:
    section = loader.mapping(section, "outputs", tuple(OUTPUT_ROLES))
    result: dict[str, OutputConfig] = {}
    for role, spec in section.items():
        where = f"outputs.{role}"
        required, optional = OUTPUT_ROLES[role]
        spec = loader.mapping(spec, where, OUTPUT_KEYS_EXTRA + required + optional)
        if "message" not in spec:
            raise loader.fail(f"{where}.message", "missing")
        message = loader.message(codec, spec["message"], f"{where}.message", pages=False)
        signals: dict[str, str] = {}
        for key in required + optional:
            if key in spec:
                signals[key] = loader.signal(message, spec[key], f"{where}.{key}")
            elif key in required:
                raise loader.fail(f"{where}.{key}", f"missing: the signal of {message.name} that carries the {key}")
        period = spec.get("period", message.cycle_time if message.cycle_time is not None else cycle_time)
        if isinstance(period, bool) or not isinstance(period, (int, float)) or period <= 0:
            raise loader.fail(f"{where}.period", f"expected a period in seconds > 0, got {period!r}")
        period = float(period)
        ratio = period / cycle_time
        if abs(ratio - round(ratio)) > 1e-9:
            raise loader.fail(f"{where}.period", f"{period} s is not a whole number of control cycles ({cycle_time} s)")
        state_values = None
        if role == "status":
            layout = message.signal(signals["state"])
            by_name = {str(name).upper(): raw for raw, name in (layout.choices or {}).items()}
            missing = [n for n in STATE_NAMES if n not in by_name]
            if missing:
                raise loader.fail(
                    f"{where}.state", f"{message.name}.{layout.name} has no value-table entries for {', '.join(missing)}"
                )
            state_values = {n: by_name[n] for n in STATE_NAMES}
        result[role] = OutputConfig(role, message.name, message.frame_id, period, signals, state_values)
    return result


MESSAGE_KEYS = ("e2e", "max_counter_delta", "options", "period")


def _check_e2e_overlap(loader: _Loader, codec: _Catalog, messages: Mapping[str, MessageConfig],
                       inputs: Mapping[str, InputConfig], outputs: Mapping[str, OutputConfig]) -> None:
    """Refuse a mapped signal on the bits a message's E2E scheme writes: the scheme's positions come from
    ``messages.<name>.options``, not from the DBC, and a DBC that puts COUNTER and CHECKSUM elsewhere
    would have a command overwritten on the wire (or a checksum decoded as an input)."""
    mapped: dict[str, list[tuple[str, str]]] = {}
    for role, cfg in inputs.items():
        for signal in cfg.signals:
            mapped.setdefault(cfg.message, []).append((f"inputs.{role}.signal", signal))
    for role, out in outputs.items():
        for key, signal in out.signals.items():
            mapped.setdefault(out.message, []).append((f"outputs.{role}.{key}", signal))
    for name, pairs in mapped.items():
        message = messages.get(name)
        if message is None or message.e2e == "none":
            continue
        layout = codec.message(name)
        scheme = make_scheme(message.e2e, layout.length, **message.e2e_options)
        written = scheme.writes
        for where, signal in pairs:
            bits = bit_positions(layout.signal(signal), layout.length)
            clash = sorted({b // 8 for b in bits if written >> b & 1})
            if clash:
                raise loader.fail(where, f"{name}.{signal} overlaps the bytes {', '.join(map(str, clash))} where its "
                                         f"{message.e2e} scheme writes the counter and checksum: set "
                                         f"messages.{name}.options to where the DBC puts them")


def _load_messages(loader: _Loader, codec: _Catalog, section: Any, used: set[str],
                   periods: Mapping[str, float]) -> dict[str, MessageConfig]:
    section = loader.mapping(section, "messages")
    result: dict[str, MessageConfig] = {}
    for name in section:
        loader.message(codec, name, f"messages.{name}")
    # A message listed here but used by no role is still received and E2E-checked (monitored).
    for name in sorted(used | set(section)):
        where = f"messages.{name}"
        spec = loader.mapping(section.get(name), where, MESSAGE_KEYS)
        layout = codec.message(name)
        scheme = spec.get("e2e", "none")
        if scheme not in SCHEMES:
            raise loader.fail(f"{where}.e2e", f"{scheme!r} is not a scheme ({', '.join(sorted(SCHEMES))})")
        options = loader.mapping(spec.get("options"), f"{where}.options")
        try:
            modulus = make_scheme(scheme, layout.length, **options).counter_modulus
        except (TypeError, ValueError) as error:
            raise loader.fail(f"{where}.options", str(error)) from error
        delta = spec.get("max_counter_delta", 1)
        top = min(15, modulus - 1) if modulus else 15
        if isinstance(delta, bool) or not isinstance(delta, int) or not 1 <= delta <= top:
            raise loader.fail(f"{where}.max_counter_delta", f"expected an integer within 1..{top}, got {delta!r}")
        result[name] = MessageConfig(
            name=name,
            frame_id=layout.frame_id,
            is_extended_id=layout.is_extended_frame,
            length=layout.length,
            period=periods.get(name, layout.cycle_time),
            e2e=scheme,
            e2e_options=dict(options),
            max_counter_delta=delta,
        )
    return result
