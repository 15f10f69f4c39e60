"""What ``dbw-bridge tune`` searches and how: :class:`TuneConf` and the searchable controller keys.

The searched keys are :class:`~dbw_bridge.control.conf.LonControllerConf` keys,
dotted as in the config (``high_speed_pid_conf.kp`` is ``control:
{high_speed_pid_conf: {kp: ...}}``). :data:`SEARCHABLE` lists the keys the
search may move, each with the range it stays in: a number moves by a factor
(up and down), a switch is flipped, and a key that 0 turns off (the delay
compensation's ``feedforward_lead_time``) is turned on at its ``start`` and
off again below its range.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from dbw_bridge.control.conf import LonControllerConf
from dbw_bridge.errors import ConfigError
from dbw_bridge.params import check_ranges, did_you_mean, from_mapping, markdown_table, param


@dataclass(frozen=True, slots=True)
class KeyRange:
    """A searchable controller key: numbers move by factors within ``[low, high]``; switches flip.

    ``start`` (not 0): 0 is the key's "off"; from 0 the search tries ``start``, and a step down below
    ``low`` tries 0 again.
    """

    low: float = 0.0
    high: float = 0.0
    switch: bool = False
    start: float = 0.0


#: Every key the search may move, with its range (in the key's own unit, see docs/control.md).
SEARCHABLE: dict[str, KeyRange] = {
    "station_pid_conf.kp": KeyRange(0.02, 2.0),
    "low_speed_pid_conf.kp": KeyRange(0.3, 10.0),
    "low_speed_pid_conf.ki": KeyRange(0.02, 3.0),
    "high_speed_pid_conf.kp": KeyRange(0.2, 8.0),
    "high_speed_pid_conf.ki": KeyRange(0.02, 3.0),
    "switch_speed": KeyRange(0.5, 10.0),
    "speed_controller_input_limit": KeyRange(0.3, 5.0),
    "station_reference_leash": KeyRange(0.1, 5.0),
    "enable_speed_station_preview": KeyRange(switch=True),
    "preview_window": KeyRange(1.0, 100.0),
    "pedal_switch_band": KeyRange(0.05, 0.5),
    "pedal_switch_hysteresis": KeyRange(0.01, 0.2),
    "pedal_min_dwell_time": KeyRange(0.1, 2.0),
    "standstill_release_rate": KeyRange(50.0, 1000.0),
    "max_jerk": KeyRange(0.5, 20.0),
    "min_jerk": KeyRange(-20.0, -0.5),
    "feedforward_lead_time": KeyRange(0.05, 1.5, start=0.25),
    "feedforward_lead_filter_time": KeyRange(0.02, 1.0),
}

#: The keys searched by default: the speed PID's gains for each speed range (both gains of both
#: ranges: the launches of a car with slow actuators live in the low range), the station gain, the
#: jerk limit, the launch's brake release, the pedal band and the pedal dwell time (the handover
#: between the pedals, which a slow actuator makes longer still), and the delay compensation's lead
#: (``feedforward_lead_time``: off at the start, tried at 0.25 s): 10 keys, 20 candidates a round.
#: (The preview, ``enable_speed_station_preview``, is searchable but off the default list: on the
#: bench it tripled the UDDS error of every car tried, docs/calibration.md.)
DEFAULT_KEYS = ("high_speed_pid_conf.kp", "high_speed_pid_conf.ki", "low_speed_pid_conf.kp",
                "low_speed_pid_conf.ki", "station_pid_conf.kp", "max_jerk", "standstill_release_rate",
                "pedal_switch_band", "pedal_min_dwell_time", "feedforward_lead_time")


@dataclass(frozen=True, slots=True)
class TuneConf:
    """Settings of ``dbw-bridge tune`` (the ``tune:`` section of ``--params``)."""

    cycles: tuple[str, ...] = param(
        ("urban", "udds"), "[-]",
        "drive cycles the cost is taken over: 'urban' (the urban scenario's own profile) or a cycle "
        "(bundled name or CSV path)")
    search_duration_s: float = param(
        200.0, "[s]",
        "the search runs each cycle's first so many seconds (plus the scenario's lead-in); the "
        "before/after table and the robustness check run them whole", minimum=10.0)
    check_scenarios: tuple[str, ...] = param(
        ("hills",), "[-]",
        "bench scenarios (bundled names or paths) run whole on the twin: a move is taken only when they fail "
        "none of their own checks that the start passes (hills: launches and stops on +-6 % grades, where "
        "standstill_release_rate and the launch act), and the before/after table reports them")
    check_whole_cycles: bool = param(
        True, "[-]",
        "a move is also run on the cost's cycles whole (the before/after table's runs) and taken only when it "
        "misses no goal there that the start meets: the shortened cycles of the search do not show every pedal "
        "switch of the whole ones")
    keys: tuple[str, ...] = param(
        DEFAULT_KEYS, "[-]", "controller keys searched, dotted as in the config (one of SEARCHABLE)")
    rounds: int = param(
        4, "[-]", "search rounds: each tries every key one step up and one step down", minimum=0)
    step_factor: float = param(
        1.6, "[-]",
        "a number moves by this factor; after a round that improved nothing, by its square root",
        minimum=1.01, maximum=10.0)
    rmse_resolution_kmh: float = param(
        0.002, "[km/h]",
        "speed RMSEs closer than this are equal for the cost, so pedal switches and jerk decide",
        minimum=0.0)
    early_stop: bool = param(
        True, "[-]",
        "the search stops after a round whose best meets every goal on the cost's cycles whole (on the twin it "
        "runs on) with early_stop_margin to spare; false: it runs every round")
    early_stop_margin: float = param(
        0.05, "[-]",
        "the fraction of the RMSE and pedal-switch goals to spare for early_stop (0.05: RMSE <= 0.2375 km/h, "
        "<= 5.7 switches/min)", minimum=0.0, maximum=0.9)
    search_on_harder_twin: bool = param(
        True, "[-]",
        "the search (and every move's checks) runs on the harder perturbed twin instead of the twin itself: the "
        "goals are to hold on every perturbed twin, and the harder one binds; the before/after table is the twin's "
        "(no effect without standard errors in the twin)")
    perturbation_sigmas: float = param(
        2.0, "[-]",
        "the robustness twins move the identified keys by this many standard errors", minimum=0.0)
    rmse_kmh_max: float = param(0.25, "[km/h]", "goal: speed RMSE on every cycle", minimum=0.0)
    band_seconds_max: float = param(
        0.0, "[s]", "goal: time outside the 2 mph band on every cycle", minimum=0.0)
    overlap_max: int = param(0, "[cycles]", "goal: throttle and brake both applied", minimum=0)
    switches_per_min_max: float = param(6.0, "[/min]", "goal: pedal switches per minute", minimum=0.0)

    def __post_init__(self) -> None:
        check_ranges(self)
        if not self.cycles:
            raise ValueError("cycles: expected at least one drive cycle")
        if len(set(self.check_scenarios)) != len(self.check_scenarios):
            raise ValueError(f"check_scenarios: a scenario is listed twice: {list(self.check_scenarios)}")
        if len(set(self.keys)) != len(self.keys):
            raise ValueError(f"keys: a key is listed twice: {list(self.keys)}")
        for key in self.keys:
            if key not in SEARCHABLE:
                raise ValueError(f"keys: {key!r} is not a searchable controller key"
                                 f"{did_you_mean(key, SEARCHABLE)} (searchable: {', '.join(SEARCHABLE)})")

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None, where: str = "tune") -> TuneConf:
        """:raises ConfigError: an unknown key, a wrong type, a value out of range (naming the key path)."""
        return from_mapping(cls, mapping, where, base=cls())


def parameter_table_markdown() -> str:
    """The Markdown table of :class:`TuneConf` (docs/calibration.md)."""
    return markdown_table(TuneConf)


def searchable_table_markdown() -> str:
    """The Markdown table of :data:`SEARCHABLE` (docs/calibration.md)."""
    lines = ["| key | range | default search |", "|---|---|---|"]
    for key, r in SEARCHABLE.items():
        span = "true / false" if r.switch else f"{r.low:g} to {r.high:g}"
        if r.start:
            span = f"0 (off), or {span}; turned on at {r.start:g}"
        lines.append(f"| `{key}` | {span} | {'yes' if key in DEFAULT_KEYS else ''} |")
    return "\n".join(lines) + "\n"


# --- reading and writing dotted keys ---------------------------------------------------------


def get_key(conf: LonControllerConf, key: str) -> Any:
    """The value of dotted ``key`` in ``conf``."""
    value: Any = conf
    for part in key.split("."):
        value = getattr(value, part)
    return value


def nested(values: Mapping[str, Any]) -> dict[str, Any]:
    """``{"a.b": 1, "c": 2}`` -> ``{"a": {"b": 1}, "c": 2}`` (a ``control:`` mapping)."""
    out: dict[str, Any] = {}
    for key, value in values.items():
        parts = key.split(".")
        node = out
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = value
    return out


def with_values(conf: LonControllerConf, values: Mapping[str, Any], where: str = "control") -> LonControllerConf:
    """``conf`` with the dotted ``values``.

    :raises ConfigError: a value the controller refuses (out of range, a hysteresis wider than its band).
    """
    return from_mapping(LonControllerConf, nested(values), where, base=conf)


def conf_mapping(conf: LonControllerConf) -> dict[str, Any]:
    """Every key of ``conf`` as a ``control:`` mapping (nested PID confs as mappings)."""
    return {f.name: (dataclasses.asdict(getattr(conf, f.name)) if dataclasses.is_dataclass(getattr(conf, f.name))
                     else getattr(conf, f.name))
            for f in dataclasses.fields(conf)}


def check_keys(keys: tuple[str, ...], where: str) -> None:
    """:raises ConfigError: a key :class:`TuneConf` would refuse, named after ``where`` (a flag or file)."""
    try:
        TuneConf(keys=keys)
    except ValueError as error:
        raise ConfigError(f"{where}: {str(error).removeprefix('keys: ')}") from None
