"""Inputs for the tuning tests: a short cycle, a twin with standard errors, a badly tuned config, a runner's
answer (import as ``from tune_helpers import ...``)."""

from __future__ import annotations

from pathlib import Path

import yaml

from paths import REFERENCE_CONFIG

from dbw_bridge.params import read_yaml

#: A 34 s drive cycle above the low/high speed switch (FASTSim columns), with a launch and a stop.
SHORT_CYCLE = "cycSecs,cycMps\n0,0\n2,0\n6,4\n12,10\n20,10\n26,4\n30,0\n34,0\n"
#: A sluggish speed loop: the search must find better than this.
BAD_CONTROL = {"high_speed_pid_conf": {"kp": 0.3, "ki": 0.03}}


def short_cycle(folder: Path) -> Path:
    path = folder / "short.csv"
    path.write_text(SHORT_CYCLE)
    return path


def hill(folder: Path) -> Path:
    """A check scenario: the short cycle up a 6 % grade (a hill start, a stop on the hill), its own goals."""
    path = folder / "hill.yaml"
    path.write_text(yaml.safe_dump({
        "name": "short_hill", "config": str(REFERENCE_CONFIG), "seed": 5, "profile": str(short_cycle(folder)),
        "engage_at": 1.0, "overrides": {"grade": 0.06}, "driver": [{"start": 0.0, "end": 0.9, "brake_pct": 30}],
        "expect": {"band_violations_max": 0, "overlap_max": 0, "unexpected_disengagements_max": 0}}))
    return path


def params(folder: Path) -> Path:
    """A tune: section whose check scenario is :func:`hill` (the bundled hills take 130 s of simulation)."""
    path = folder / "tune_params.yaml"
    path.write_text(yaml.safe_dump({"tune": {"check_scenarios": [str(hill(folder))]}}))
    return path


def twin(folder: Path) -> Path:
    """The slow-actuators car as a twin with standard errors on its lags (no table: the config's)."""
    path = folder / "twin.yaml"
    path.write_text("vehicle: {throttle_tau_s: 0.35, throttle_dead_time_s: 0.18, brake_tau_s: 0.17, "
                    "brake_dead_time_s: 0.15}\nuncertainty: {throttle_tau_s: 0.004, brake_tau_s: 0.003}\n")
    return path


def config(folder: Path, control: dict | None = None) -> Path:
    """The reference config with ``control`` as its control: section, its paths absolute."""
    doc = read_yaml(REFERENCE_CONFIG)
    base = REFERENCE_CONFIG.parent
    doc["dbc"] = str((base / doc["dbc"]).resolve())
    doc["calibration"] = str((base / doc["calibration"]).resolve())
    doc["control"] = dict(BAD_CONTROL if control is None else control)
    path = folder / "bad.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


class _Outcome:
    def __init__(self, value):
        self.value, self.error = value, None


class TaskRun:
    """What a fleet runner returns (:class:`dbw_bridge.fleet.engine.TaskRun`'s shape): every task finished."""

    def __init__(self, values):
        self.outcomes, self.interrupted = [_Outcome(v) for v in values], False
