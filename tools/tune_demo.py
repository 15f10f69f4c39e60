"""From one calibration drive to a tuned controller, end to end, on held-out vehicles with known parameters.

For each variant of ``configs/vehicles/`` (heavier, slower actuators, bigger
deadzones; none of them used to develop the tuning):

1. ``dbw-bridge sim calibrate-drive --identify`` (the API, same programme) on
   the true vehicle: the calibration log (reused with ``--reuse`` if present);
2. ``dbw-bridge calibrate LOG --identify --report-delay 0.03``: the fitted
   table and the twin (timed);
3. ``dbw-bridge tune --vehicle twin.yaml --out tune --jobs N``: the tuned
   config (timed);
4. the bench on the **true** vehicle (not the twin), urban and UDDS whole,
   with the fitted table: the reference gains ("before") against the tuned
   config ("after"), on the fleet runner.

Prints Markdown (the tables of docs/calibration.md) and the time from the
log to the tuned config; writes everything into ``--out``. Dask binds to
127.0.0.1 only.
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import json
import logging
import math
import os
import sys
from pathlib import Path

from demo_common import (REFERENCE_CONFIG, ROOT, VEHICLES, calibrate_identify, cli,  # first: puts the repository on sys.path
                         identification_programme, timed, variant_names)

from dbw_bridge.sim.calibration_drive import run_calibration_drive  # noqa: E402
from dbw_bridge.sim.twin import load_vehicle  # noqa: E402

VARIANTS = {"heavy": VEHICLES / "heavy.yaml", "slow_actuators": VEHICLES / "slow_actuators.yaml",
            "big_deadzones": VEHICLES / "big_deadzones.yaml", "other_car": VEHICLES / "other_car.yaml",
            "held_out_wagon": VEHICLES / "held_out_wagon.yaml"}
DEFAULT_VARIANTS = ("heavy", "slow_actuators", "big_deadzones")
CYCLES = ("urban", "udds")
#: Goals of issue 16 on the true vehicle.
GOALS = {"speed_rmse_kmh": 0.25, "band_violation_s": 0.0, "overlap_cycles": 0, "pedal_switches_per_min": 6.0}


def children_cpu() -> float:
    t = os.times()
    return t.children_user + t.children_system


def true_runs(variant: Path, twin_path: Path, tuned_config: Path, run) -> dict:  # type: ignore[no-untyped-def]
    """Urban and UDDS on the true vehicle with the twin's table: reference gains and tuned config."""
    from dbw_bridge.data import find_cycle, find_scenario
    from dbw_bridge.tune.runs import RunTask, run_task

    true = load_vehicle(variant).params
    changes = tuple((f.name, getattr(true, f.name)) for f in dataclasses.fields(true))
    scenario = str(find_scenario("urban").resolve())
    tasks, labels = [], []
    for label, config in (("before", REFERENCE_CONFIG), ("after", tuned_config)):
        for cycle in CYCLES:
            path = None if cycle == "urban" else str(find_cycle(cycle).resolve())
            tasks.append(RunTask(scenario, path, None, str(config.resolve()), str(twin_path.resolve()),
                                 vehicle=changes))
            labels.append((label, cycle))
    outcome = run(run_task, tasks, "tune-demo-true")
    out: dict = {"before": {}, "after": {}}
    for (label, cycle), o in zip(labels, outcome.outcomes):
        out[label][cycle] = o.value if o.error is None else {"error": o.error}
    return out


#: The delay study's arms: (label, planner class or None, planner parameters as a function of the delay D,
#: controller keys replaced in the tuned config as a function of D).
DELAY_ARMS = (
    ("tuned config as it is", None, lambda d: {}, lambda d: {}),
    ("  controller lead off (feedforward_lead_time 0)", None, lambda d: {}, lambda d: {"feedforward_lead_time": 0.0}),
    ("  controller lead D - 0.25 s", None, lambda d: {},
     lambda d: {"feedforward_lead_time": round(max(0.0, d - 0.25), 4)}),
    ("  controller lead D", None, lambda d: {}, lambda d: {"feedforward_lead_time": round(d, 4)}),
    ("  controller lead off, the planner adds a causal lead by D - 0.25 s", "dbw_bridge.tune.delay:CausalLeadPlanner",
     lambda d: {"extra_lead_s": round(max(0.0, d - 0.25), 4)}, lambda d: {"feedforward_lead_time": 0.0}),
    ("  controller lead off, ideal: the planner sends the acceleration D ahead", None,
     lambda d: {"accel_lead_s": round(d, 4)}, lambda d: {"feedforward_lead_time": 0.0}),
)


def delay_study(variant: Path, twin_path: Path, tuned_config: Path,
                run) -> tuple[float, dict]:  # type: ignore[no-untyped-def]
    """The tuned config on the true vehicle with each arm of :data:`DELAY_ARMS`; D is the twin's throttle
    dead time plus lag (the identified delay)."""
    from dbw_bridge.data import find_cycle, find_scenario
    from dbw_bridge.tune.runs import RunTask, run_task

    twin = load_vehicle(twin_path).params
    delay = twin.throttle_dead_time_s + twin.throttle_tau_s
    true = load_vehicle(variant).params
    changes = tuple((f.name, getattr(true, f.name)) for f in dataclasses.fields(true))
    scenario = str(find_scenario("urban").resolve())
    tasks, labels = [], []
    for label, cls, params, control in DELAY_ARMS:
        for cycle in CYCLES:
            path = None if cycle == "urban" else str(find_cycle(cycle).resolve())
            tasks.append(RunTask(scenario, path, None, str(tuned_config.resolve()), str(twin_path.resolve()),
                                 vehicle=changes, planner=tuple(sorted(params(delay).items())), planner_class=cls,
                                 control=tuple(sorted(control(delay).items()))))
            labels.append((label, cycle))
    outcome = run(run_task, tasks, "tune-demo-delay")
    out: dict = {}
    for (label, cycle), o in zip(labels, outcome.outcomes):
        out.setdefault(label, {})[cycle] = o.value if o.error is None else {"error": o.error}
    return delay, out


def misses(m: dict) -> list[str]:
    if m.get("error"):
        return ["ran"]
    bad = []
    for key, goal in GOALS.items():
        value = m.get(key)
        if value is None or value > goal + 1e-12:
            bad.append(key)
    return bad


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(ROOT / "out" / "tune-demo"))
    parser.add_argument("--variants", default=",".join(DEFAULT_VARIANTS),
                        help="comma-separated subset of " + ", ".join(VARIANTS))
    parser.add_argument("--jobs", type=int, default=2, help="Dask workers on 127.0.0.1 (1: in this process)")
    parser.add_argument("--quick", action="store_true", help="the coarse calibration programme (less precise)")
    parser.add_argument("--reuse", action="store_true", help="reuse a variant's calibration log if present")
    parser.add_argument("--tune-args", default="", help="extra arguments for dbw-bridge tune (space-separated)")
    parser.add_argument("--delay-study", action="store_true",
                        help="also: would a feed-forward leading by the identified delay pay (docs/calibration.md)")
    parser.add_argument("--reuse-tune", action="store_true",
                        help="reuse a variant's calibration and tuning if present (for --delay-study)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR, format="%(levelname)s %(name)s: %(message)s")
    out = Path(args.out)
    names = variant_names(parser, args.variants, VARIANTS)
    results = []
    for name in names:
        d = out / name
        d.mkdir(parents=True, exist_ok=True)
        log = d / "bus.log"
        if not (args.reuse and log.is_file()):
            _, wall, cpu = timed(run_calibration_drive, log, 0, True, identification_programme(args.quick),
                                 load_vehicle(VARIANTS[name]).params)
            print(f"{name}: calibration drive {wall:.0f} s wall, {cpu:.0f} s CPU", flush=True)
        if args.reuse_tune and (d / "tune" / "tune.json").is_file() and (d / "true_bench.json").is_file():
            results.append({"name": name, "runs": json.loads((d / "true_bench.json").read_text()),
                            "tuned": json.loads((d / "tune" / "tune.json").read_text()), "calibrate_s": math.nan,
                            "tune_s": math.nan, "tune_exit": None, "dir": d})
            continue
        load0 = os.getloadavg()[0]
        code, cal_wall, cal_cpu = timed(calibrate_identify, log, d)
        if code:
            raise SystemExit(f"{name}: calibrate --identify failed with exit {code} (see {d / 'calibrate.txt'})")
        twin = d / "twin.yaml"
        child0 = children_cpu()
        code, tune_wall, tune_cpu = timed(cli, ["tune", "--vehicle", str(twin), "--out", str(d / "tune"),
                                                "--jobs", str(args.jobs), "--no-progress",
                                                *args.tune_args.split()], d / "tune.txt")
        tune_cpu += children_cpu() - child0
        if code not in (0, 1):
            raise SystemExit(f"{name}: tune failed with exit {code} (see {d / 'tune.txt'})")
        load1 = os.getloadavg()[0]
        print(f"{name}: calibrate --identify {cal_wall:.0f} s wall ({cal_cpu:.0f} s CPU), tune {tune_wall:.0f} s "
              f"wall ({tune_cpu:.0f} s CPU with its workers), exit {code}; from the log to the tuned config "
              f"{cal_wall + tune_wall:.0f} s "
              f"(load average {load0:.1f} before, {load1:.1f} after)", flush=True)
        from dbw_bridge.fleet.engine import dask_runner, open_client, sequential_runner

        with (open_client(args.jobs) if args.jobs > 1 else contextlib.nullcontext()) as client:
            run = dask_runner(client) if client is not None else sequential_runner()
            runs = true_runs(VARIANTS[name], twin, d / "tune" / "config.yaml", run)
        tuned = json.loads((d / "tune" / "tune.json").read_text())
        (d / "true_bench.json").write_text(json.dumps(runs, indent=2, default=str) + "\n")
        results.append({"name": name, "runs": runs, "tuned": tuned, "calibrate_s": cal_wall, "tune_s": tune_wall,
                        "tune_exit": code, "dir": d})
    print("\n| vehicle | cycle | RMSE before / after [km/h] | max error before / after [km/h] | band s | overlap | "
          "switches/min before / after | jerk RMS before / after | goals after |")
    print("|---|---|---|---|---|---|---|---|---|")
    for r in results:
        for cycle in CYCLES:
            b, a = r["runs"]["before"][cycle], r["runs"]["after"][cycle]

            def f(m: dict, key: str, spec: str = ".3f") -> str:
                v = m.get(key)
                return "-" if v is None else format(v, spec)
            bad = misses(a)
            print(f"| {r['name']} | {cycle} | {f(b, 'speed_rmse_kmh')} / **{f(a, 'speed_rmse_kmh')}** | "
                  f"{f(b, 'speed_max_error_kmh', '.2f')} / {f(a, 'speed_max_error_kmh', '.2f')} | "
                  f"{f(b, 'band_violation_s', '.2f')} / {f(a, 'band_violation_s', '.2f')} | "
                  f"{b.get('overlap_cycles')} / {a.get('overlap_cycles')} | "
                  f"{f(b, 'pedal_switches_per_min', '.2f')} / {f(a, 'pedal_switches_per_min', '.2f')} | "
                  f"{f(b, 'jerk_rms_mps3')} / {f(a, 'jerk_rms_mps3')} | "
                  f"{'met' if not bad else 'MISSED: ' + ', '.join(bad)} |")
    print("\n(on the true vehicle with the table fitted to its calibration drive; before: the reference config's "
          "gains, after: the tuned config)")
    print("\n| vehicle | tuned values | twin: robustness | log -> tuned config |")
    print("|---|---|---|---|")
    for r in results:
        t = r["tuned"]
        changed = ", ".join(f"`{k}` {t['start'][k]:g} -> {v:g}" if not isinstance(v, bool) else f"`{k}` {v}"
                            for k, v in t["changed"].items()) or "none"
        robust = [x for x in t["robustness"] if not any(x["misses"].values())]
        print(f"| {r['name']} | {changed} | {len(robust)} of {len(t['robustness'])} perturbed twins meet the goals | "
              f"{r['calibrate_s']:.0f} s + {r['tune_s']:.0f} s = {r['calibrate_s'] + r['tune_s']:.0f} s |")
    if args.delay_study:
        from dbw_bridge.fleet.engine import dask_runner, open_client, sequential_runner

        print("\n| vehicle | D [s] | feed-forward | urban RMSE [km/h] | UDDS RMSE [km/h] | UDDS max error [km/h] | "
              "band s | switches/min (worst) |")
        print("|---|---|---|---|---|---|---|---|")
        with (open_client(args.jobs) if args.jobs > 1 else contextlib.nullcontext()) as client:
            run = dask_runner(client) if client is not None else sequential_runner()
            for r in results:
                delay, arms = delay_study(VARIANTS[r["name"]], r["dir"] / "twin.yaml",
                                          r["dir"] / "tune" / "config.yaml", run)
                (r["dir"] / "delay_study.json").write_text(json.dumps({"delay_s": delay, "arms": arms}, indent=2)
                                                           + "\n")
                for label, runs in arms.items():
                    u, x = runs["urban"], runs["udds"]
                    band = sum((m.get("band_violation_s") or 0.0) for m in runs.values())
                    sw = max((m.get("pedal_switches_per_min") or 0.0) for m in runs.values())
                    print(f"| {r['name']} | {delay:.3f} | {label.strip()} | {u.get('speed_rmse_kmh', math.nan):.3f} | "
                          f"{x.get('speed_rmse_kmh', math.nan):.3f} | {x.get('speed_max_error_kmh', math.nan):.2f} | "
                          f"{band:.2f} | {sw:.2f} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
