"""``CalibrationConf``: every tunable of the calibration fit, one source of truth.

Each field carries its default, unit and description (``dbw_bridge.params``);
``dbw-bridge calibrate --params FILE`` reads them from the ``calibration_fit:``
section of a YAML file, and :class:`IdentifyConf` (the identification's) from
its ``identify:`` section; ``docs/calibration.md`` shows the generated tables.
The defaults suit a passenger car logged at 50-100 Hz on a calibration drive
of throttle and brake steps held for a few seconds each.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from itertools import pairwise
from pathlib import Path
from typing import Any, TypeVar

from dbw_bridge.errors import ConfigError
from dbw_bridge.params import check_ranges, from_mapping, markdown_table, param, read_yaml

#: Speed bin edges of the default grid [m/s]: 2 m/s bins up to 20 m/s, then 4 m/s bins to 40 m/s.
DEFAULT_SPEED_EDGES = (0.0, 2.0, 4.0, 6.0, 8.0, 10.0, 12.0, 14.0, 16.0, 18.0, 20.0,
                       24.0, 28.0, 32.0, 36.0, 40.0)
#: Command cell centres of the default grid [%]: negative is brake, positive throttle.
DEFAULT_COMMANDS = (-100.0, -80.0, -60.0, -40.0, -30.0, -20.0, -10.0, -5.0, 0.0, 5.0, 10.0, 15.0,
                    20.0, 30.0, 40.0, 50.0, 60.0, 80.0, 100.0)

SECTION = "calibration_fit"
#: The ``--params`` file's section for the identification (:class:`IdentifyConf`).
IDENTIFY_SECTION = "identify"
SECTIONS = (SECTION, IDENTIFY_SECTION)

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class CalibrationConf:
    """How :func:`dbw_bridge.calibrate.fit.fit_table` turns samples into a table."""

    # grid
    speed_bin_edges_mps: tuple[float, ...] = param(
        DEFAULT_SPEED_EDGES, "[m/s]", "speed bin edges, ascending; one table row per bin with data, at the bin centre")
    command_bins_pct: tuple[float, ...] = param(
        DEFAULT_COMMANDS, "[%]", "command cell centres, ascending (brake negative, throttle positive); cell edges lie halfway between")
    # signal processing
    sample_period_s: float = param(0.01, "[s]", "the signals are resampled onto this grid")
    filter_cutoff_hz: float = param(1.5, "[Hz]", "cutoff of the zero-phase low-pass (2nd-order Butterworth run forwards and backwards) on acceleration, speed and pitch")
    delay_s: float | None = param(None, "[s]", "pedal-to-acceleration delay; null: estimated by cross-correlation")
    max_delay_s: float = param(1.0, "[s]", "the delay estimate searches 0..max_delay_s")
    imu_includes_gravity: bool = param(False, "", "long_accel is an accelerometer's specific force (already holds g*sin(pitch)); false: kinematic dv/dt. A config's inputs.long_accel.kind: specific_force (the reference vehicle) makes it true")
    max_gap_s: float = param(0.2, "[s]", "a signal silent for longer splits the data into segments; a command older than this is not driven")
    # transient rejection
    max_pedal_rate_pct_s: float = param(20.0, "[%/s]", "samples where the (delayed) command moves faster than this are transients")
    settle_time_s: float = param(1.0, "[s]", "after a transient, samples are dropped for this long (actuator lag)")
    max_jerk_mps3: float = param(3.0, "[m/s^3]", "samples where the filtered acceleration changes faster than this are transients")
    min_speed_mps: float = param(0.3, "[m/s]", "samples below this speed are dropped (standing still the brakes hold, they do not decelerate)")
    cruise_settle_s: float = param(2.0, "[s]", "with inputs.cruise_active mapped: after the car's own cruise control stops driving (the flag clears, or its reports come back), samples are not driven for this long, while its brake pressure and engine torque ramp out; within 0..30", minimum=0.0, maximum=30.0)
    # cells
    min_samples_per_cell: int = param(30, "[samples]", "a cell with fewer steady samples counts as empty")
    fill_gaps: bool = param(True, "", "fill a cell without data from the same command at the neighbouring speeds (linear between them, the nearest beyond); false: a row holds its covered cells only")
    min_accel_step_mps2: float = param(0.002, "[m/s^2]", "fitted accelerations of neighbouring cells differ by at least this (a table row must be strictly monotonic)")

    def __post_init__(self) -> None:
        edges = self.speed_bin_edges_mps
        if len(edges) < 3:
            raise ValueError(f"speed_bin_edges_mps: need at least three edges (two bins), got {list(edges)}")
        if any(not math.isfinite(e) for e in edges) or any(b <= a for a, b in pairwise(edges)):
            raise ValueError(f"speed_bin_edges_mps: must be finite and strictly ascending, got {list(edges)}")
        if edges[0] < 0:
            raise ValueError(f"speed_bin_edges_mps: must not be negative, got {edges[0]}")
        commands = self.command_bins_pct
        if len(commands) < 2:
            raise ValueError(f"command_bins_pct: need at least two cells, got {list(commands)}")
        if any(not -100.0 <= c <= 100.0 for c in commands) or any(b <= a for a, b in pairwise(commands)):
            raise ValueError(f"command_bins_pct: must be strictly ascending within -100..100, got {list(commands)}")
        positive = ("sample_period_s", "filter_cutoff_hz", "max_delay_s", "max_gap_s", "max_pedal_rate_pct_s",
                    "max_jerk_mps3", "min_accel_step_mps2")
        for name in positive:
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name}: must be > 0, got {value!r}")
        for name in ("settle_time_s", "min_speed_mps"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name}: must be >= 0, got {value!r}")
        if not 0.0 <= self.cruise_settle_s <= 30.0:  # NaN fails too
            raise ValueError(f"cruise_settle_s: must be within 0..30 s, got {self.cruise_settle_s!r}")
        if self.delay_s is not None and not 0.0 <= self.delay_s <= 5.0:
            raise ValueError(f"delay_s: must be within 0..5 s or null, got {self.delay_s!r}")
        if self.filter_cutoff_hz >= 0.5 / self.sample_period_s:
            raise ValueError(f"filter_cutoff_hz: {self.filter_cutoff_hz} Hz must be below the Nyquist frequency "
                             f"{0.5 / self.sample_period_s:g} Hz of sample_period_s")
        if self.min_samples_per_cell < 1:
            raise ValueError(f"min_samples_per_cell: must be >= 1, got {self.min_samples_per_cell}")

    @property
    def speed_centres(self) -> tuple[float, ...]:
        """Centre of each speed bin [m/s]."""
        edges = self.speed_bin_edges_mps
        return tuple(0.5 * (a + b) for a, b in pairwise(edges))

    @property
    def command_edges(self) -> tuple[float, ...]:
        """Cell edges of the command grid [%]: halfway between centres, the ends open (+-inf)."""
        c = self.command_bins_pct
        return (-math.inf, *(0.5 * (a + b) for a, b in pairwise(c)), math.inf)

    @classmethod
    def from_mapping(cls, mapping: Mapping[str, Any] | None, where: str = SECTION) -> CalibrationConf:
        """Build from the ``calibration_fit:`` mapping; unknown keys and bad values name the key path.

        :raises ConfigError: unknown key (with a suggestion), wrong type, bad range.
        """
        return from_mapping(cls, mapping, where)

    @classmethod
    def from_yaml(cls, path: str | Path) -> CalibrationConf:
        """Read the ``calibration_fit:`` section of the YAML file at ``path`` (``identify:`` may sit beside it).

        :raises ConfigError: unreadable file, invalid YAML, other top-level keys, bad values.
        """
        return load_section(cls, path, SECTION)


def load_section(cls: type[T], path: str | Path, name: str) -> T:
    """``cls`` built from the ``name:`` section of the ``--params`` file at ``path`` (its defaults when absent).

    :raises ConfigError: unreadable file, invalid YAML, other top-level keys, bad values (key path named).
    """
    path = Path(path)
    return from_mapping(cls, _section(path, name), f"{path}: {name}")


def _section(path: Path, name: str) -> Mapping[str, Any] | None:
    """The ``name:`` section of the ``--params`` file at ``path`` (None when absent).

    :raises ConfigError: unreadable file, invalid YAML, a top-level key other than :data:`SECTIONS`.
    """
    document = read_yaml(path)
    if document is None:
        return None
    if not isinstance(document, Mapping):
        raise ConfigError(f"{path}: expected a mapping with a '{SECTION}:' or '{IDENTIFY_SECTION}:' key")
    extra = [str(k) for k in document if k not in SECTIONS]
    if extra:
        raise ConfigError(f"{path}: {extra[0]}: unknown top-level key (expected only "
                          f"{' or '.join(repr(s + ':') for s in SECTIONS)})")
    return document.get(name)


@dataclass(frozen=True, slots=True)
class IdentifyConf:
    """How :func:`dbw_bridge.calibrate.identify.identify` fits the vehicle's longitudinal dynamics."""

    filter_cutoff_hz: float = param(1.0, "[Hz]", "cutoff of the zero-phase low-pass applied alike to the measured acceleration (the speed's derivative) and the predicted one; lower is less noisy", minimum=0.05)
    min_speed_mps: float = param(0.5, "[m/s]", "samples below this speed are not fitted (stopping and standing still: the brakes hold)", minimum=0.0)
    settle_s: float = param(2.0, "[s]", "after the commands become known (start, gap, driver override) the actuators' state is unknown: so long is not fitted", minimum=0.0)
    max_command_age_s: float = param(0.1, "[s]", "a pedal command older than this is unknown (a by-wire vehicle times it out: the reference vehicle after 100 ms)", minimum=0.001)
    open_loop_only: bool = param(True, "", "fit only samples after commands that were each held for at least 1 s (steps and holds): a command that changes again sooner (a speed controller's corrections) reacts to the speed's noise and biases the dead times; such stretches and 1/filter_cutoff_hz after them are left out. false: fit them too (a drive by a human, who does not react to sensor noise)")
    report_delay_s: float = param(0.0, "[s]", "known delay of the speed report behind the car (sensor filter, gateway), taken off the measured dead times; 0: the whole delay is the actuators'", minimum=0.0, maximum=1.0)
    mass_kg: float | None = param(None, "[kg]", "the vehicle's mass if known: the twin's forces are the identified accelerations times it (the responses do not depend on it); null: the reference vehicle's", minimum=50.0, maximum=100_000.0)
    block_s: float = param(5.0, "[s]", "the standard errors treat residuals within blocks this long as correlated (block-robust covariance)", minimum=0.1)
    min_active_samples: int = param(300, "[samples]", "a parameter that changes the prediction at fewer fitted samples is not determined by the data and is assumed (the reference vehicle's)", minimum=1)
    max_iterations: int = param(60, "[-]", "Levenberg-Marquardt iterations at most", minimum=1)

    def __post_init__(self) -> None:
        check_ranges(self)


def parameter_table_markdown() -> str:
    """The Markdown table of every calibration-fit parameter."""
    return markdown_table(CalibrationConf)
