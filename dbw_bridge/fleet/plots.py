"""The fleet's pictures: ``fleet.png`` (faults per log and flag, engaged time) and ``sweep.png``.

matplotlib is the ``report`` extra: without it the PNG is skipped with a log
note, as the bench's and the replay's reports are. Written atomically, with
no timestamp in the file, so the same summary gives the same bytes.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dbw_bridge.fileio import atomic_write

__all__ = ["MAX_LOGS_SHOWN", "write_fleet_png", "write_sweep_png"]

log = logging.getLogger(__name__)

#: Logs drawn in fleet.png at most (the most eventful ones beyond that).
MAX_LOGS_SHOWN = 60


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        log.info("matplotlib is not installed (the 'report' extra): no PNG")
        return None
    return plt


def _save(fig: Any, plt: Any, path: Path) -> Path:
    try:
        with atomic_write(path, mode="wb") as handle:
            fig.savefig(handle, format="png", dpi=100, metadata={"Software": None})
    finally:
        plt.close(fig)
    return path


def _eventful(row: dict[str, Any]) -> tuple[int, int]:
    return (row["status"] != "ok", sum((row["faults"] or {}).values()) + sum((row["e2e_rejections"] or {}).values()))


def _count_matrix(ax: Any, matrix: list[list[int]], columns: Sequence[str], cmap: str) -> None:
    """Counts as a colour matrix (one row per log), each non-zero cell labelled with its count."""
    top = max((v for row in matrix for v in row), default=0)
    ax.imshow(matrix, aspect="auto", cmap=cmap, vmin=0, vmax=max(top, 1), interpolation="nearest")
    for i, row in enumerate(matrix):
        for j, value in enumerate(row):
            if value:
                ax.text(j, i, str(value), ha="center", va="center", fontsize=8,
                        color="white" if value > 0.6 * top else "black")
    ax.set_xticks(range(len(columns)), columns, rotation=45, ha="right", fontsize=8)


def write_fleet_png(rows: Sequence[dict[str, Any]], path: Path, flag_names: Sequence[str],
                    decode_only: bool = False) -> Path | None:
    """Faults per log and flag (a count matrix of ``flag_names``, the columns of fleet.csv), E2E rejections and
    engaged time per log; None without matplotlib."""
    plt = _pyplot()
    if plt is None or not rows:
        return None
    shown = list(rows)
    note = ""
    if len(shown) > MAX_LOGS_SHOWN:
        keep = sorted(range(len(shown)), key=lambda i: _eventful(shown[i]), reverse=True)[:MAX_LOGS_SHOWN]
        shown = [shown[i] for i in sorted(keep)]
        note = f" (the {MAX_LOGS_SHOWN} most eventful of {len(rows)} logs)"
    flags = [f for f in flag_names if any((r["faults"] or {}).get(f) for r in rows)] or list(flag_names)
    messages = sorted({m for r in rows for m, n in (r["e2e_rejections"] or {}).items() if n})
    labels = [r["name"] + ("  (ERROR)" if r["status"] == "error" else "  (cancelled)" if r["status"] == "cancelled"
                           else "") for r in shown]
    n = len(shown)
    height = min(4.0 + 0.28 * n, 30.0)
    columns = [len(flags) + 1.0, max(len(messages), 1) * 0.8 + 1.0, 4.0]
    # The log names are ticks of the first panel only (the others share its rows through the y limits):
    # tick objects and their layout are most of the drawing time, so none are made that would not show.
    fig, axes = plt.subplots(1, 3, figsize=(max(12.0, 0.55 * sum(columns) + 4), height),
                             gridspec_kw={"width_ratios": columns}, constrained_layout=True)
    _count_matrix(axes[0], [[(r["faults"] or {}).get(f, 0) for f in flags] for r in shown], flags, "Oranges")
    axes[0].set_yticks(range(n), labels, fontsize=8)
    for tick, r in zip(axes[0].get_yticklabels(), shown):
        if r["status"] != "ok":
            tick.set_color("#b2182b")
    axes[0].set_title("fault onsets per log and flag")
    _count_matrix(axes[1], [[(r["e2e_rejections"] or {}).get(m, 0) for m in messages] or [0] for r in shown],
                  messages or ["none"], "Purples")
    axes[1].set_title("E2E rejections")
    for ax in axes[:2]:
        for i, r in enumerate(shown):
            if r["status"] not in ("ok", "partial"):
                ax.axhspan(i - 0.5, i + 0.5, color="#bdbdbd", zorder=3)
        # white lines between the rows (one collection, not a minor tick per row)
        ax.hlines([i + 0.5 for i in range(n - 1)], 0, 1, transform=ax.get_yaxis_transform(), color="white",
                  lw=1.5, zorder=2)
    for ax in axes[1:]:
        ax.set_yticks([])
    if any(r["status"] not in ("ok", "partial") for r in shown):
        axes[0].text(0.99, 0.01, "grey: not replayed (see fleet.csv)", transform=axes[0].transAxes, ha="right",
                     va="bottom", fontsize=7, color="#636363")
    ax = axes[2]
    duration = [r["duration_s"] or 0.0 for r in shown]
    engaged = [r["engaged_s"] or 0.0 for r in shown]
    ax.barh(range(n), duration, color="#d9d9d9", label="log duration")
    if not decode_only:
        ax.barh(range(n), engaged, color="#1a9850", height=0.5, label="engaged")
    ax.set_xlabel("time [s]")
    ax.set_title("engaged time" if not decode_only else "log duration (decode only)")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_ylim(n - 0.5, -0.5)
    ax.grid(axis="x", lw=0.3)
    errors = sum(r["status"] == "error" for r in rows)
    fig.suptitle(f"dbw-bridge fleet replay: {len(rows)} logs, {errors} unreadable{note}", fontsize=12)
    return _save(fig, plt, path)


def _numeric(values: Sequence[Any]) -> bool:
    return all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in values)


#: Metrics drawn against every varied parameter in sweep.png (the first ones of the histograms).
SCATTERED = 2
#: sweep.png's fixed margins [in]: left of a panel (its tick labels and y label), below it (tick labels and x
#: label; more under rotated category names), above the first row (the title), below the last (the legend).
#: A fixed layout instead of matplotlib's constrained layout, which measures every text and draws the figure
#: twice (docs/fleet.md: sweep.png is most of the client's serial part of a sweep).
_LEFT_IN, _RIGHT_IN, _BELOW_IN, _BELOW_ROTATED_IN, _TOP_IN, _LEGEND_IN = 0.75, 0.2, 0.6, 0.95, 0.45, 0.4
#: Ticks per axis at most (matplotlib's default is up to 9 on a panel this size): each tick is a few artists to
#: make and draw, the largest part of what is left.
_TICKS = 5
#: Characters of a category's tick label at most (rotated under its panel, in the room the layout keeps).
_CATEGORY_CHARS = 16


def _short(category: str) -> str:
    """A category's tick label, its end kept if long (sweep.csv has the whole name): the fixed layout's room."""
    return category if len(category) <= _CATEGORY_CHARS else "\u2026" + category[-(_CATEGORY_CHARS - 1):]


def write_sweep_png(rows: Sequence[dict[str, Any]], parameters: Sequence[str],
                    metrics: Sequence[tuple[str, str, float | None]], path: Path, title: str) -> Path | None:
    """Histograms of ``metrics`` (key, label, goal) over the variants, and the first :data:`SCATTERED`
    metrics against every varied parameter (pass green, fail red; crashed variants are left out and
    counted in the title); None without matplotlib."""
    plt = _pyplot()
    if plt is None or not rows:
        return None
    ran = [r for r in rows if r["status"] in ("PASS", "FAIL")]
    scattered = list(metrics[:SCATTERED]) if parameters else []
    categorical = {p for p in parameters if not _numeric([v for r in ran if (v := r["params"].get(p)) is not None])}
    ncols = max(len(metrics), len(parameters), 1)
    nrows = 1 + len(scattered)
    width, height = 3.6 * ncols + 1, 3.1 * nrows + 0.8
    below = _BELOW_ROTATED_IN if categorical else _BELOW_IN
    bottom = (below + (_LEGEND_IN if scattered else 0.0)) / height
    top = 1.0 - _TOP_IN / height
    panel_w = (width * (1.0 - (_LEFT_IN + _RIGHT_IN) / width) - _LEFT_IN * (ncols - 1)) / ncols
    panel_h = (height * (top - bottom) - below * (nrows - 1)) / nrows
    fig = plt.figure(figsize=(width, height))
    grid = fig.add_gridspec(nrows, ncols, left=_LEFT_IN / width, right=1.0 - _RIGHT_IN / width, bottom=bottom,
                            top=top, wspace=_LEFT_IN / panel_w, hspace=below / panel_h)
    colour = {"PASS": "#1a9850", "FAIL": "#d73027"}
    for j, (key, label, goal) in enumerate(metrics):  # only the panels drawn are made
        ax = fig.add_subplot(grid[0, j])
        ax.locator_params(nbins=_TICKS)
        values = [r[key] for r in ran if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
        if values:
            ax.hist(values, bins=min(30, max(5, len(values) // 3)), color="#4575b4", alpha=0.85)
        if goal is not None:
            ax.axvline(goal, color="#d73027", ls="--", lw=1.2, label=f"goal {goal:g}")
            ax.legend(fontsize=8, loc="upper right")
        ax.set_xlabel(label)
        ax.set_ylabel("variants")
    for i, (key, label, goal) in enumerate(scattered, start=1):
        values_all = [r[key] for r in ran if isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
        positive = [v for v in values_all if v > 0]
        log_scale = bool(positive) and len(positive) == len(values_all) and max(positive) / min(positive) > 30
        for j, parameter in enumerate(parameters):
            ax = fig.add_subplot(grid[i, j])
            ax.locator_params(nbins=_TICKS)
            values = [r["params"].get(parameter) for r in ran]
            if parameter not in categorical:
                positions = values
            else:
                categories = sorted({str(v) for v in values})
                positions = [categories.index(str(v)) for v in values]
                ax.set_xticks(range(len(categories)), [_short(c) for c in categories], rotation=30, ha="right",
                              fontsize=7)
            for status in ("FAIL", "PASS"):  # passes drawn last: a pass is never hidden under a fail
                pts = [(x, r[key]) for x, r in zip(positions, ran) if r["status"] == status
                       and isinstance(r.get(key), (int, float)) and math.isfinite(r[key])]
                if pts:
                    ax.scatter([p[0] for p in pts], [p[1] for p in pts], s=16, color=colour[status], alpha=0.75,
                               label=status, edgecolors="none")
            if goal is not None:
                ax.axhline(goal, color="#d73027", ls="--", lw=1.0)
            if log_scale:
                ax.set_yscale("log")
            ax.set_xlabel(parameter, fontsize=8)
            ax.set_ylabel(label, fontsize=8)
            ax.grid(lw=0.3)
    handles = [plt.Line2D([], [], marker="o", ls="", color=c, label=s) for s, c in colour.items()]
    if scattered:
        handles.append(plt.Line2D([], [], ls="--", color="#d73027", label="goal"))
        fig.legend(handles=handles, loc="lower center", bbox_to_anchor=(0.5, 0.1 / height), ncol=len(handles),
                   fontsize=9)
    fig.suptitle(title, fontsize=12, y=1.0 - 0.12 / height, va="top")
    return _save(fig, plt, path)
