"""Bench metrics, computed from bus traffic only.

Everything here works on time series decoded from frames (the planner's
target, the speed report, the throttle and brake commands and the bridge's
status, found through the config's roles), never on a simulator's internals, so the numbers hold for any vehicle node plugged
into the bench, and for a recorded log of a real car.

:class:`TraceRecorder` is a network tap (or log consumer) that decodes
those frames into a :class:`Trace`; the metric functions are pure functions
over arrays, each with a definition in its docstring. Speeds are signed
(negative in reverse) in m/s.
"""

from __future__ import annotations

import math
from array import array
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any, NamedTuple

import can
import numpy as np
import numpy.ma  # np.unique imports it on first use (~0.1 s): pay for it at import, not mid-run

if TYPE_CHECKING:
    from dbw_bridge.config import BridgeConfig

from dbw_bridge.physics import MPS_PER_MPH
from dbw_bridge.safety import DbwState

__all__ = [
    "STATE_NAMES",
    "BandViolations",
    "FaultReaction",
    "TOLERANCE_BAND_MPS",
    "Trace",
    "TraceColumn",
    "TraceRecorder",
    "TraceSource",
    "fault_reactions",
    "jerk_rms",
    "overlap_cycles",
    "pair_cycles",
    "pedal_switches",
    "pedal_switches_per_minute",
    "real_time_factor",
    "speed_tracking_error",
    "stop_position_errors",
    "summarize",
    "trace_sources",
    "tolerance_band_violations",
]

#: 40 CFR 86.115 speed tolerance: 2 mph [m/s].
TOLERANCE_BAND_MPS = 2 * MPS_PER_MPH
#: DBW_STATE values.
DBW_OFF, DBW_READY, DBW_ENGAGED, DBW_SAFE_STOP, DBW_FAULT = (int(s) for s in DbwState)
#: Names of the DBW states by value (a dict lookup: ``state.name`` is a Python-level property call).
STATE_NAMES = {s.value: s.name for s in DbwState}

Array = np.ndarray


def _arr(x: Iterable[float]) -> Array:
    return np.asarray(x, dtype=float)


# -- speed tracking ------------------------------------------------------------


def _held(target_t: Array, target_v: Array, t: Array) -> tuple[Array, Array]:
    """Zero-order hold of the target at times ``t``: (mask of t with a target, values)."""
    idx = np.searchsorted(target_t, t, side="right") - 1
    ok = idx >= 0
    return ok, target_v[np.clip(idx, 0, None)]


def _window(t: Array, t_start: float | None, t_end: float | None) -> Array:
    mask = np.ones(len(t), dtype=bool)
    if t_start is not None:
        mask &= t >= t_start
    if t_end is not None:
        mask &= t <= t_end
    return mask


def speed_tracking_error(target_t: Sequence[float], target_v: Sequence[float], actual_t: Sequence[float],
                         actual_v: Sequence[float], t_start: float | None = None,
                         t_end: float | None = None) -> tuple[float, float]:
    """(RMSE, max |error|) [m/s] of actual minus target speed.

    Evaluated at each actual sample in ``[t_start, t_end]``, against the
    latest target at or before it (zero-order hold); samples before the first
    target are skipped. NaN when no sample qualifies.
    """
    tt, tv, at, av = _arr(target_t), _arr(target_v), _arr(actual_t), _arr(actual_v)
    if len(tt) == 0 or len(at) == 0:
        return math.nan, math.nan
    ok, held = _held(tt, tv, at)
    ok &= _window(at, t_start, t_end)
    if not ok.any():
        return math.nan, math.nan
    err = av[ok] - held[ok]
    return float(np.sqrt(np.mean(err * err))), float(np.max(np.abs(err)))


def _sparse_table(values: Array, op: Any) -> list[Array]:
    table = [values]
    span = 1
    while 2 * span <= len(values):
        prev = table[-1]
        table.append(op(prev[:-span], prev[span:]))
        span *= 2
    return table


def _range_query(table: list[Array], lo: Array, hi: Array, op: Any) -> Array:
    """``op`` over values[lo..hi] inclusive (lo <= hi), vectorised."""
    length = hi - lo + 1
    level = np.floor(np.log2(length)).astype(int)
    out = np.empty(len(lo))
    for k in np.unique(level):
        sel = level == k
        row = table[k]
        out[sel] = op(row[lo[sel]], row[hi[sel] - (1 << k) + 1])
    return out


class BandViolations(NamedTuple):
    """Tolerance-band result: separate excursions and their total duration [s]."""

    count: int
    seconds: float


def tolerance_band_violations(target_t: Sequence[float], target_v: Sequence[float], actual_t: Sequence[float],
                              actual_v: Sequence[float], band: float = TOLERANCE_BAND_MPS,
                              window_s: float = 1.0, t_start: float | None = None,
                              t_end: float | None = None) -> BandViolations:
    """Drive-cycle tolerance check after 40 CFR 86.115.

    An actual sample at ``t`` violates the band when it is above
    ``band`` + the highest target within ``[t - window_s, t + window_s]``, or
    below the lowest one minus ``band``. ``count`` is the number of runs of
    consecutive violating samples; ``seconds`` sums each violating sample's
    interval to the next sample (the last one gets the median interval).
    Samples with no target in their window are skipped.
    """
    tt, tv, at, av = _arr(target_t), _arr(target_v), _arr(actual_t), _arr(actual_v)
    if len(tt) == 0 or len(at) == 0:
        return BandViolations(0, 0.0)
    lo = np.searchsorted(tt, at - window_s - 1e-9, side="left")
    hi = np.searchsorted(tt, at + window_s + 1e-9, side="right") - 1
    ok = (hi >= lo) & _window(at, t_start, t_end)
    violating = np.zeros(len(at), dtype=bool)
    if ok.any():
        upper = _range_query(_sparse_table(tv, np.maximum), lo[ok], hi[ok], np.maximum)
        lower = _range_query(_sparse_table(tv, np.minimum), lo[ok], hi[ok], np.minimum)
        violating[ok] = (av[ok] > upper + band) | (av[ok] < lower - band)
    if not violating.any():
        return BandViolations(0, 0.0)
    dt = np.diff(at)
    last = float(np.median(dt)) if len(dt) else 0.0
    dt = np.append(dt, last)
    starts = violating & ~np.concatenate(([False], violating[:-1]))
    return BandViolations(int(starts.sum()), float(dt[violating].sum()))


# -- pedals --------------------------------------------------------------------


def pair_cycles(throttle_t: Sequence[float], throttle: Sequence[float], brake_t: Sequence[float],
                brake: Sequence[float], resolution_s: float = 0.001) -> tuple[Array, Array, Array]:
    """Join THROTTLE_CMD and BRAKE_CMD samples of the same control cycle.

    The bridge sends both frames of a cycle at the same instant, so samples
    are paired when their times agree to ``resolution_s``. Returns
    (times, throttle, brake) of the paired cycles, in time order.
    """
    tt, tv, bt, bv = _arr(throttle_t), _arr(throttle), _arr(brake_t), _arr(brake)
    tk = np.round(tt / resolution_s).astype(np.int64)
    bk = np.round(bt / resolution_s).astype(np.int64)
    common, ti, bi = np.intersect1d(tk, bk, return_indices=True)
    return tt[ti], tv[ti], bv[bi]


def overlap_cycles(throttle: Sequence[float], brake: Sequence[float], threshold_pct: float = 0.0) -> int:
    """Paired cycles in which both pedals are above ``threshold_pct`` (the contract says never)."""
    tv, bv = _arr(throttle), _arr(brake)
    return int(np.count_nonzero((tv > threshold_pct) & (bv > threshold_pct)))


def pedal_switches(throttle: Sequence[float], brake: Sequence[float], threshold_pct: float = 0.0) -> int:
    """How often the active pedal changes from one to the other.

    Per cycle the active pedal is throttle if its command is above
    ``threshold_pct``, brake if that one is, else none (coasting). A switch is
    throttle -> brake or brake -> throttle between consecutive *active*
    cycles: coasting in between does not reset it (T, -, -, B is one switch),
    and starting from or ending in coasting is not a switch. A cycle with both
    pedals above the threshold counts as brake.
    """
    tv, bv = _arr(throttle), _arr(brake)
    active = np.where(bv > threshold_pct, 2, np.where(tv > threshold_pct, 1, 0))
    active = active[active != 0]
    if len(active) < 2:
        return 0
    return int(np.count_nonzero(active[1:] != active[:-1]))


def pedal_switches_per_minute(times: Sequence[float], throttle: Sequence[float], brake: Sequence[float],
                              threshold_pct: float = 0.0) -> float:
    """:func:`pedal_switches` divided by the span of ``times`` in minutes (0 if no span)."""
    t = _arr(times)
    if len(t) < 2 or t[-1] <= t[0]:
        return 0.0
    return pedal_switches(throttle, brake, threshold_pct) / ((t[-1] - t[0]) / 60.0)


# -- comfort -------------------------------------------------------------------


def _central_diff(t: Array, x: Array, k: int) -> tuple[Array, Array]:
    if len(x) <= 2 * k:
        return np.empty(0), np.empty(0)
    return t[k:-k], (x[2 * k:] - x[:-2 * k]) / (t[2 * k:] - t[:-2 * k])


def jerk_rms(times: Sequence[float], speed: Sequence[float], k: int = 5) -> float:
    """RMS jerk [m/s^3] from speed samples.

    Acceleration is the central difference over +/-``k`` samples, and jerk
    the same central difference of that acceleration (with 10 ms speed
    reports, k=5 differentiates over 0.1 s, which keeps the 0.01 km/h
    quantisation from dominating). NaN when there are too few samples.
    """
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    t, v = _arr(times), _arr(speed)
    ta, a = _central_diff(t, v, k)
    _, j = _central_diff(ta, a, k)
    if len(j) == 0:
        return math.nan
    return float(np.sqrt(np.mean(j * j)))


# -- stopping ------------------------------------------------------------------


def _integral(t: Array, v: Array, t0: float, t1: float) -> float:
    """Trapezoid integral of |v| over [t0, t1] on the samples (linear between them)."""
    if t1 <= t0:
        return 0.0
    inner = (t > t0) & (t < t1)
    ts = np.concatenate(([t0], t[inner], [t1]))
    vs = np.abs(np.interp(ts, t, v))
    return float(np.sum((vs[1:] + vs[:-1]) * np.diff(ts)) / 2)


def stop_position_errors(target_t: Sequence[float], target_v: Sequence[float], actual_t: Sequence[float],
                         actual_v: Sequence[float], standstill_mps: float = 0.01) -> list[float]:
    """Distance by which the vehicle overshoots (+) or falls short of (-) each target stop [m].

    A target stop is an instant ``t_stop`` where the target speed reaches 0
    after moving; its leg starts at ``t_go``, when the target last left 0 (or
    the first target sample). The target distance is the integral of the
    target speed over ``[t_go, t_stop]``. The vehicle's distance is the
    integral of its speed from ``t_go`` to its first standstill
    (``|v| <= standstill_mps``) after it has moved in that leg and covered
    half the leg's target distance, or to the next leg's ``t_go`` if it does
    not stop before. (The half: a car still running out the previous leg
    when a short target stop ends stands still a moment into the new leg;
    that is the previous stop, not this one.) Positions restart at every leg,
    so errors do not accumulate over a cycle.
    """
    tt, tv, at, av = _arr(target_t), _arr(target_v), _arr(actual_t), _arr(actual_v)
    if len(tt) < 2 or len(at) < 2:
        return []
    moving = np.abs(tv) > 0
    stops = np.nonzero(moving[:-1] & ~moving[1:])[0] + 1
    goes = np.nonzero(~moving[:-1] & moving[1:])[0]
    errors = []
    for s in stops:
        t_stop = tt[s]
        before = goes[goes < s]
        t_go = tt[before[-1]] if len(before) else tt[0]
        after = goes[goes >= s]
        t_next = tt[after[0]] if len(after) else at[-1]
        target_dist = _integral(tt, tv, t_go, t_stop)
        leg = np.nonzero((at >= t_go) & (at <= t_next))[0]
        ts, vs = at[leg], np.abs(av[leg])
        moved = vs > standstill_mps
        if not moved.any():
            t_rest = t_next
        else:
            # the distance covered from t_go at each sample of the leg
            covered = _integral(at, av, t_go, ts[0]) + np.concatenate(
                ([0.0], np.cumsum((vs[1:] + vs[:-1]) * np.diff(ts)) / 2))
            still = ((np.arange(len(ts)) > np.argmax(moved)) & (vs <= standstill_mps)
                     & (covered >= target_dist / 2))
            t_rest = ts[np.argmax(still)] if still.any() else t_next
        errors.append(_integral(at, av, t_go, t_rest) - target_dist)
    return errors


# -- faults ----------------------------------------------------------------------


class FaultReaction(NamedTuple):
    """Reaction to one injected fault: seconds to throttle 0 and to a safe state (None: never)."""

    fault_time: float
    to_throttle_zero: float | None
    to_safe_state: float | None


def fault_reactions(fault_times: Sequence[float], throttle_t: Sequence[float], throttle: Sequence[float],
                    state_t: Sequence[float], state: Sequence[int],
                    safe_states: Sequence[int] = (DBW_OFF, DBW_SAFE_STOP)) -> list[FaultReaction]:
    """Time from each fault to the first THROTTLE_CMD at 0 % and the first DBW_STATE in ``safe_states``.

    Both look at samples at or after the fault's time; a sample exactly at the
    fault time gives 0.
    """
    tt, tv, st, sv = _arr(throttle_t), _arr(throttle), _arr(state_t), np.asarray(state)
    safe = np.isin(sv, list(safe_states)) if len(sv) else np.zeros(0, dtype=bool)
    out = []
    for tf in fault_times:
        hit = (tt >= tf) & (tv <= 0.0)
        to_zero = float(tt[np.argmax(hit)] - tf) if hit.any() else None
        hit = (st >= tf) & safe
        to_safe = float(st[np.argmax(hit)] - tf) if hit.any() else None
        out.append(FaultReaction(float(tf), to_zero, to_safe))
    return out


def real_time_factor(sim_seconds: float, wall_seconds: float) -> float:
    """Simulated seconds per wall-clock second (inf if the wall time is 0)."""
    return sim_seconds / wall_seconds if wall_seconds > 0 else math.inf


# -- traces from bus traffic ------------------------------------------------------


@dataclass
class Trace:
    """Time series decoded from the bus; speeds signed [m/s], pedals [%]."""

    target_t: Array
    target_speed: Array
    target_accel: Array
    stop_distance: Array
    engage_request: Array
    speed_t: Array
    speed: Array
    throttle_t: Array
    throttle: Array
    throttle_enable: Array
    brake_t: Array
    brake: Array
    brake_enable: Array
    state_t: Array
    dbw_state: Array
    fault_flags: Array
    accel_cmd: Array

    @property
    def duration(self) -> float:
        """Span of all samples [s]."""
        ends = [a[-1] for a in (self.target_t, self.speed_t, self.throttle_t, self.state_t) if len(a)]
        starts = [a[0] for a in (self.target_t, self.speed_t, self.throttle_t, self.state_t) if len(a)]
        return float(max(ends) - min(starts)) if ends else 0.0


@dataclass(frozen=True)
class TraceColumn:
    """One series of a :class:`TraceSource`: the DBC signals of a role, in the unit the metrics use.

    ``factor`` turns the DBC value into SI (the config's unit conversion); ``combine`` joins several
    signals (``mean``, ``min``, ``max``, as the bridge does); ``values`` maps an enum's raw value to the
    number the metrics compare (a direction to 1 for reverse, a state to its :class:`DbwState` value).
    """

    signals: tuple[str, ...]
    factor: float = 1.0
    combine: str | None = None
    values: Mapping[int, int] | None = None


@dataclass(frozen=True)
class TraceSource:
    """A message the metrics read and its columns; the frames' times are the series' time column."""

    key: str
    message: str
    columns: tuple[TraceColumn | None, ...]  # None: the role is not configured (a column of zeros)


def trace_sources(config: BridgeConfig) -> tuple[TraceSource, ...]:
    """Where the metrics' series are on the bus, by the config's roles (never by reference-DBC names).

    target: the inputs ``target_speed``, ``target_accel``, ``stop_distance``, ``engage_request`` and
    ``target_direction`` (1 for reverse); speed: ``speed`` and ``direction`` (1 for reverse), in m/s;
    throttle and brake: the outputs' ``command`` and ``enable``; state: the status output's ``state``
    (as :class:`DbwState` values), ``fault_flags`` and ``accel_cmd``. Each group is one message.

    :raises ValueError: a role the metrics need is missing, or a group's roles are in different messages.
    """
    def reverse_is_one(values: Mapping[int, str] | None) -> dict[int, int] | None:
        return None if values is None else {raw: int(name == "reverse") for raw, name in values.items()}

    def inputs(key: str, roles: tuple[str, ...], enums: tuple[str, ...]) -> TraceSource:
        message = config.inputs[roles[0]].message if roles[0] in config.inputs else None
        if message is None:
            raise ValueError(f"the bench metrics need the input role {roles[0]!r}")
        columns: list[TraceColumn | None] = []
        for role in roles:
            spec = config.inputs.get(role)
            if spec is None:
                if role not in enums:
                    raise ValueError(f"the bench metrics need the input role {role!r}")
                columns.append(None)
                continue
            if spec.message != message:
                raise ValueError(f"the bench metrics read {', '.join(roles)} from one message: {role} is in "
                                 f"{spec.message}, {roles[0]} in {message}")
            values = reverse_is_one(spec.values) if role in enums else None
            columns.append(TraceColumn(spec.signals, spec.factor, spec.combine, values))
        return TraceSource(key, message, tuple(columns))

    def output(key: str, role: str, fields: tuple[str, ...]) -> TraceSource:
        spec = config.outputs.get(role)
        if spec is None:
            raise ValueError(f"the bench metrics need the output role {role!r}")
        columns = []
        for name in fields:
            values = None
            if name == "state" and spec.state_values is not None:
                values = {raw: int(DbwState[state]) for state, raw in spec.state_values.items()}
            columns.append(TraceColumn((spec.signals[name],), values=values))
        return TraceSource(key, spec.message, tuple(columns))

    return (
        inputs("target", ("target_speed", "target_accel", "stop_distance", "engage_request", "target_direction"),
               ("target_direction",)),
        inputs("speed", ("speed", "direction"), ("direction",)),
        output("throttle", "throttle", ("command", "enable")),
        output("brake", "brake", ("command", "enable")),
        output("state", "status", ("state", "fault_flags", "accel_cmd")),
    )


_COMBINE = {"mean": lambda cols: np.mean(cols, axis=0), "min": lambda cols: np.min(cols, axis=0),
            "max": lambda cols: np.max(cols, axis=0)}


class TraceRecorder:
    """Collects the frames the metrics need; a network tap or a log consumer.

    Recording only appends the time and payload; :meth:`trace` decodes all
    of them at once (:meth:`~dbw_bridge.codec.DbcCodec.decode_batch`), so the
    recorder costs little inside a timed run. The frames
    and signals are the config's roles (:func:`trace_sources`), so the
    metrics hold on any vehicle's DBC.

    :param config: the bridge's config (default: the bundled reference config).
    """

    def __init__(self, config: BridgeConfig | None = None) -> None:
        if config is None:
            from dbw_bridge.config import load_config
            from dbw_bridge.data import REFERENCE_CONFIG

            config = load_config(REFERENCE_CONFIG)
        self.config = config
        self.codec = codec = config.codec
        self._by_id: dict[int, tuple[array, bytearray, int]] = {}
        self._sources: list[tuple[TraceSource, Any, tuple[array, bytearray]]] = []
        stores: dict[str, tuple[array, bytearray]] = {}  # one per message (two groups may share one)
        for source in trace_sources(config):
            layout = codec.message(source.message)
            store = stores.get(source.message)
            if store is None:
                store = stores[source.message] = (array("d"), bytearray())
                self._by_id[layout.frame_id] = (*store, layout.length)
            self._sources.append((source, layout, store))

    @property
    def frame_ids(self) -> tuple[int, ...]:
        """The frame ids of the metric sources."""
        return tuple(self._by_id)

    def __call__(self, sender: str, msg: can.Message, now: float) -> None:
        self.feed(msg.arbitration_id, msg.data, now)

    def feed(self, frame_id: int, data: bytes | bytearray, t: float) -> None:
        """Record one frame (ignored unless it is one of the metric sources or too short)."""
        store = self._by_id.get(frame_id)
        if store is None:
            return
        times, payloads, length = store
        if len(data) != length:
            return  # a malformed frame: the bridge would reject it too
        times.append(t)
        payloads.extend(data)

    def series(self) -> dict[str, list[Array]]:
        """Per source: [times, one array per column], decoded and converted."""
        out: dict[str, list[Array]] = {}
        for source, layout, (times, payloads) in self._sources:
            t = np.frombuffer(times, dtype=float).copy() if times else np.empty(0)
            if not times:
                out[source.key] = [t] + [np.empty(0) for _ in source.columns]
                continue
            data = np.frombuffer(bytes(payloads), dtype=np.uint8).reshape(len(times), -1)
            decoded = self.codec.decode_batch(layout.frame_id, data)  # the codec's batch decoder, every row at once
            out[source.key] = [t] + [_column(column, decoded, len(data)) for column in source.columns]
        return out

    def trace(self) -> Trace:
        """The recorded series as arrays (speeds signed, in m/s)."""
        s = self.series()
        tgt, spd, thr, brk, st = s["target"], s["speed"], s["throttle"], s["brake"], s["state"]
        target_speed = np.where(tgt[5] == 1, -tgt[1], tgt[1])
        speed = np.where(spd[2] == 1, -1.0, 1.0) * spd[1]
        return Trace(tgt[0], target_speed, tgt[2], tgt[3], tgt[4], spd[0], speed, thr[0], thr[1], thr[2],
                     brk[0], brk[1], brk[2], st[0], st[1].astype(int), st[2].astype(int), st[3])


def _column(column: TraceColumn | None, decoded: Mapping[str, Any], rows: int) -> Array:
    """One :class:`TraceColumn` from the batch-decoded signals of ``rows`` frames (zeros for an unconfigured role)."""
    if column is None:
        return np.zeros(rows)
    values = [np.asarray(decoded[name], dtype=float) for name in column.signals]
    value = values[0] if len(values) == 1 else _COMBINE[column.combine or "mean"](values)
    if column.values is not None and any(raw != mapped for raw, mapped in column.values.items()):
        lookup = column.values
        value = np.array([lookup.get(int(v), -1) for v in value], dtype=float)
    return value * column.factor if column.factor != 1.0 else value


def summarize(trace: Trace, fault_times: Sequence[float] = (), wall_seconds: float | None = None,
              t_start: float | None = None, t_end: float | None = None) -> dict[str, Any]:
    """Every bench metric for one run, as a flat dict (JSON-friendly; None where undefined)."""
    rmse, max_err = speed_tracking_error(trace.target_t, trace.target_speed, trace.speed_t, trace.speed,
                                         t_start, t_end)
    band = tolerance_band_violations(trace.target_t, trace.target_speed, trace.speed_t, trace.speed,
                                     t_start=t_start, t_end=t_end)
    cyc_t, cyc_thr, cyc_brk = pair_cycles(trace.throttle_t, trace.throttle, trace.brake_t, trace.brake)
    stops = stop_position_errors(trace.target_t, trace.target_speed, trace.speed_t, trace.speed)
    reactions = fault_reactions(fault_times, trace.throttle_t, trace.throttle, trace.state_t, trace.dbw_state)

    def num(x: float) -> float | None:
        return None if x is None or not math.isfinite(x) else float(x)

    result: dict[str, Any] = {
        "speed_rmse_mps": num(rmse),
        "speed_max_error_mps": num(max_err),
        "band_violations": band.count,
        "band_violation_s": band.seconds,
        "overlap_cycles": overlap_cycles(cyc_thr, cyc_brk),
        "pedal_switches_per_min": pedal_switches_per_minute(cyc_t, cyc_thr, cyc_brk),
        "jerk_rms_mps3": num(jerk_rms(trace.speed_t, trace.speed)),
        "stop_errors_m": [float(e) for e in stops],
        "stop_error_max_abs_m": max((abs(e) for e in stops), default=None),
        "fault_reactions": [r._asdict() for r in reactions],
        "sim_seconds": trace.duration,
    }
    if wall_seconds is not None:
        result["real_time_factor"] = num(real_time_factor(trace.duration, wall_seconds))
    return result
