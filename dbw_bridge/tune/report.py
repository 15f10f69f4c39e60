"""What ``dbw-bridge tune`` writes: the config fragment, the tuned config, the table, the JSON and the plot.

:func:`write_outputs` writes into one staged folder (complete or absent):

- ``control.yaml``: the ``control:`` section to put in place of the base
  config's (the base's own keys, with the tuned values);
- ``config.yaml``: the base config with that section and the twin's
  calibration table, its paths absolute: ``dbw-bridge check-config`` and
  ``run --config`` take it as it is;
- ``tune.txt``: the before/after table per cycle, the robustness table, the search;
- ``tune.json``: the same for tools, with every candidate tried;
- ``tune.png`` (with matplotlib): before/after figures against the goals, the
  speed error over each cycle before and after, the perturbed twins, the search.

Nothing here has a wall-clock figure, so the same tuning gives the same bytes.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dbw_bridge.config import config_from_mapping
from dbw_bridge.errors import ConfigError
from dbw_bridge.fileio import OutputDir, atomic_write
from dbw_bridge.params import read_yaml
from dbw_bridge.tune.conf import nested
from dbw_bridge.tune.cost import Cost
from dbw_bridge.tune.search import TuneResult

__all__ = ["OUTPUTS", "config_document", "control_section", "format_result", "write_outputs"]

log = logging.getLogger(__name__)

OUTPUTS = ("control.yaml", "config.yaml", "tune.txt", "tune.json", "tune.png")

#: Table rows: (metrics key, label, format).
ROWS = (("speed_rmse_kmh", "speed RMSE [km/h]", "{:.3f}"),
        ("speed_max_error_kmh", "max speed error [km/h]", "{:.2f}"),
        ("band_violation_s", "outside the 2 mph band [s]", "{:.2f}"),
        ("overlap_cycles", "throttle/brake overlap [cycles]", "{:d}"),
        ("pedal_switches_per_min", "pedal switches [/min]", "{:.2f}"),
        ("jerk_rms_mps3", "jerk RMS [m/s^3]", "{:.3f}"),
        ("stop_error_max_abs_m", "stop position error [m]", "{:.2f}"))


def _merge(base: Mapping[str, Any], top: Mapping[str, Any]) -> dict[str, Any]:
    out = dict(base)
    for key, value in top.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def control_section(base_document: Mapping[str, Any], values: Mapping[str, Any]) -> dict[str, Any]:
    """The base config's ``control:`` mapping with the dotted ``values`` on top."""
    return _merge(base_document.get("control") or {}, nested(values))


def config_document(base_document: Mapping[str, Any], base_dir: Path, control: Mapping[str, Any],
                    calibration: Path | None) -> dict[str, Any]:
    """The tuned config: the base's keys, ``control`` in place of its section, the twin's table; paths absolute."""
    doc = dict(base_document)
    doc["control"] = dict(control)
    if doc.get("dbc") is not None:
        doc["dbc"] = str((base_dir / str(doc["dbc"])).resolve())
    if calibration is not None:
        doc["calibration"] = str(Path(calibration).resolve())
    elif doc.get("calibration") is not None:
        doc["calibration"] = str((base_dir / str(doc["calibration"])).resolve())
    record = doc.get("record")
    if isinstance(record, Mapping) and record.get("dir") is not None:
        doc["record"] = {**record, "dir": str((base_dir / str(record["dir"])).resolve())}
    return doc


def _fmt(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if spec == "{:d}":
        return str(int(value))
    return spec.format(value)


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    line = lambda cells: "  ".join(str(c).ljust(w) if i == 0 else str(c).rjust(w)  # noqa: E731
                                   for i, (c, w) in enumerate(zip(cells, widths))).rstrip()
    return [line(header), "  ".join("-" * w for w in widths), *[line(r) for r in rows]]


def _goal(key: str, result: TuneResult) -> str:
    c = result.conf
    return {"speed_rmse_kmh": f"<= {c.rmse_kmh_max:g}", "band_violation_s": f"<= {c.band_seconds_max:g}",
            "overlap_cycles": f"<= {c.overlap_max}", "pedal_switches_per_min": f"<= {c.switches_per_min_max:g}"
            }.get(key, "")


def _cost_line(cost: Cost) -> str:
    return cost.describe()


def format_result(result: TuneResult, header: Sequence[str] = ()) -> str:
    """``tune.txt`` (and the terminal's summary)."""
    lines = list(header)
    lines.append("before: the base config's values; after: the tuned ones; on the twin, whole cycles")
    head = ["metric"]
    for c in result.cycles:
        head += [f"{c.name} before", f"{c.name} after"]
    head.append("goal")
    body = []
    for key, label, spec in ROWS:
        row = [label]
        for c in result.cycles:
            row += [_fmt((result.before.get(c.name) or {}).get(key), spec),
                    _fmt((result.after.get(c.name) or {}).get(key), spec)]
        row.append(_goal(key, result))
        body.append(row)
    lines += _table(head, body)
    for label, runs in (("before", result.before), ("after", result.after)):
        misses = result.misses(runs)
        text = "; ".join(f"{c}: {', '.join(m)}" for c, m in misses.items() if m) or "every goal met"
        lines.append(f"{label}: {text}")
    if result.checks:
        lines.append("")
        lines.append("check scenarios (whole, on the twin; every move was checked on them): "
                     + ", ".join(c.name for c in result.checks))
        head = ["scenario", "RMSE before", "RMSE after", "band s before", "band s after", "failed checks after"]
        body = []
        for c in result.checks:
            b, a = result.checks_before.get(c.name) or {}, result.checks_after.get(c.name) or {}
            failed = ", ".join(a.get("failed_checks") or ()) or ("ran: " + a["error"] if a.get("error") else "none")
            body.append([c.name, _fmt(b.get("speed_rmse_kmh"), "{:.3f}"), _fmt(a.get("speed_rmse_kmh"), "{:.3f}"),
                         _fmt(b.get("band_violation_s"), "{:.2f}"), _fmt(a.get("band_violation_s"), "{:.2f}"),
                         failed])
        lines += _table(head, body)
        new = result.new_check_failures(result.checks_after)
        lines.append("after: " + (f"fails {', '.join(new)} (the start passes it)" if new
                                  else "no check failed that the start passes"))
    lines.append("")
    lines.append("tuned values (changed: *)")
    rows = [[("* " if result.start[k] != v else "  ") + k, str(result.start[k]), str(v)]
            for k, v in result.best.items()]
    lines += _table(["key", "before", "after"], rows)
    lines.append("")
    if result.robustness:
        lines.append(f"robustness: the tuned values on twins perturbed by {result.conf.perturbation_sigmas:g} "
                     "standard errors of the identification")
        head = ["twin"] + [f"{c.name} RMSE" for c in result.cycles] + [f"{c.name} band s" for c in result.cycles] + [
            "sw/min max", "result"]
        body = []
        for r in result.robustness:
            runs = r["runs"]
            misses = [f"{c}: {', '.join(m)}" for c, m in r["misses"].items() if m] + list(r.get("check_failures", ()))
            body.append([r["name"]] + [_fmt((runs.get(c.name) or {}).get("speed_rmse_kmh"), "{:.3f}")
                                       for c in result.cycles]
                        + [_fmt((runs.get(c.name) or {}).get("band_violation_s"), "{:.2f}") for c in result.cycles]
                        + [_fmt(max(((m or {}).get("pedal_switches_per_min") or 0.0) for m in runs.values()),
                                "{:.2f}"), "PASS" if not misses else "FAIL " + "; ".join(misses)])
        lines += _table(head, body)
        for r in result.robustness:
            lines.append(f"  {r['name']}: " + ", ".join(f"{k} {v:.6g}" for k, v in r["changes"].items()))
    else:
        lines.append("robustness: the twin has no standard errors (uncertainty:), so no perturbed twins were run")
    if result.table_short is not None:
        top, limit = result.table_short
        reach = max((c.top_speed for c in result.cycles), default=0.0)
        lines.append("")
        lines.append(f"table: its rows end at {top:g} m/s, below control.vehicle_max_speed {limit:g} m/s: above "
                     f"{top:g} m/s the controller uses the {top:g} m/s row. The cycles tuned on reach {reach:.1f} m/s"
                     + (": nothing above the table was tuned or checked" if reach <= top else
                        f": {top:g} to {reach:.1f} m/s ran on the last row"))
    lines.append("")
    lines.append(f"search: {len(result.rounds)} round(s), {result.evaluations} bench runs; cost on the search's "
                 f"cycles (first {result.conf.search_duration_s:g} s): start {_cost_line(result.start_cost)}; "
                 f"tuned {_cost_line(result.best_cost)}")
    if result.searched_on != "the twin":
        lines.append(f"  the search and its checks ran on the perturbed twin {result.searched_on} "
                     "(tune.search_on_harder_twin)")
    for kind, w in result.work.items():
        lines.append(f"  {kind}: {w['runs']:.0f} runs, {w['sim_s']:.0f} s simulated")
    for r in result.rounds:
        back = "" if not r.deferred else (f" ({len(r.deferred)} way(s) back tried last)" if r.deferred_tried
                                          else f" ({len(r.deferred)} way(s) back left out)")
        lines.append(f"  round {r.index}: step x{r.step:.3g}, {len(r.tried)} candidates{back}, "
                     f"{'improved' if r.improved else 'no improvement'}: {_cost_line(r.best_cost)}")
        for g in r.guarded:
            lines.append(f"    passed over: {g['key']} {g['value']} (improves the cost, fails {', '.join(g['failed'])})")
    lines.append(f"result: {'PASS' if result.passed else 'FAIL'} (the tuned values on the twin"
                 f"{' and every perturbed twin' if result.robustness else ''})")
    return "\n".join(lines) + "\n"


def _jsonable(x: Any) -> Any:
    if isinstance(x, Cost):
        return {**{f.name: _jsonable(getattr(x, f.name)) for f in dataclasses.fields(x)}}
    if isinstance(x, Mapping):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    return x


def result_json(result: TuneResult, inputs: Mapping[str, Any]) -> dict[str, Any]:
    """``tune.json``: inputs, conf, start and tuned values, costs, runs (without the plot series), search."""
    def runs(mapping: Mapping[str, Any]) -> dict[str, Any]:
        return {k: {kk: vv for kk, vv in (v or {}).items() if kk != "plot"} for k, v in mapping.items()}

    return _jsonable({
        "inputs": dict(inputs),
        "conf": dataclasses.asdict(result.conf),
        "cycles": [dataclasses.asdict(c) for c in result.cycles],
        "start": result.start, "tuned": result.best, "changed": result.changed,
        "start_cost": result.start_cost, "tuned_cost": result.best_cost,
        "before": runs(result.before), "after": runs(result.after),
        "robustness": [{**r, "runs": runs(r["runs"]), "checks": runs(r.get("checks", {}))}
                       for r in result.robustness],
        "check_scenarios": [dataclasses.asdict(c) for c in result.checks],
        "checks_before": runs(result.checks_before), "checks_after": runs(result.checks_after),
        "rounds": [dataclasses.asdict(r) for r in result.rounds],
        "bench_runs": result.evaluations,
        "searched_on": result.searched_on,
        "work": {kind: {"runs": w["runs"], "sim_s": w["sim_s"]} for kind, w in result.work.items()},
        "passed": result.passed,
    })


def write_outputs(result: TuneResult, out_dir: str | Path, base_config: str | Path, calibration: Path | None,
                  inputs: Mapping[str, Any], header: Sequence[str] = ()) -> list[Path]:
    """Write every output into ``out_dir`` (staged: all of them or none); the files written.

    :raises ConfigError: the tuned config would not load (nothing is written).
    """
    import yaml

    base_path = Path(base_config)
    base_doc = read_yaml(base_path)
    control = control_section(base_doc, result.best)
    doc = config_document(base_doc, base_path.parent.resolve(), control, calibration)
    try:
        config_from_mapping(doc, source="the tuned config", base=base_path.parent.resolve())
    except ConfigError as error:
        raise ConfigError(f"tune: the tuned config would not load: {error}") from error
    comments = "".join(f"# {h}\n" for h in header)
    fragment = (comments + "# The controller section to put in place of the config's control: (docs/calibration.md, "
                "\"Tuning\").\n" + yaml.safe_dump({"control": control}, sort_keys=False, default_flow_style=False))
    full = (comments + "# The base config with the tuned control: section and the twin's calibration table.\n"
            + yaml.safe_dump(doc, sort_keys=False, default_flow_style=None, width=100))
    text = format_result(result, header)
    with OutputDir(out_dir, stale=OUTPUTS) as staged:
        out = staged.path
        for name, content in (("control.yaml", fragment), ("config.yaml", full), ("tune.txt", text)):
            with atomic_write(out / name) as handle:
                handle.write(content)
        with atomic_write(out / "tune.json") as handle:
            json.dump(result_json(result, inputs), handle, indent=2, allow_nan=False)
            handle.write("\n")
        from dbw_bridge.tune.plot import write_tune_png

        write_tune_png(result, out / "tune.png")
    return [Path(out_dir) / p.name for p in staged.moved]
