"""Figures of a solution, for a paper or a check: a multi-page PDF and one PNG per page.

``make_report(results, compare=...)`` draws, for one set of results and any number of others
overlaid (other results folders, a MocoInverse solution, OpenSim Static Optimization):

1. a summary page (trial, settings, solver status in red if it did not converge, iterations,
   objective, times, largest reserve torque);
2. muscle activations, a grid of panels per page (``GRID``), muscles in anatomical order (hip,
   knee, ankle, then the rest alphabetically), right (``_r``, solid) and left (``_l``, dashed)
   legs of a muscle in the same panel, one color per set of results;
3. tendon forces in the same grid (N; normalized F~T = FT/FM0 if one of the sets has only that);
4. reserve torques, one panel per coordinate;
5. joint moments per coordinate: inverse dynamics against muscles, reserve and their sum;
6. fiber lengths: the range of l~M of each muscle under the active force-length curve.

Every page has a suptitle ``page_title(kind, trial, page, n_pages)``. The muscles and
coordinates shown are those of the first set of results (``results``); the others are drawn
where their names match.
"""

from __future__ import annotations

import math
import os
import re
import shutil
import tempfile
import textwrap
import warnings
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from .forked_child import beside_forked_child
from .io.results import LoadedResults, load_any
from .io.solution_files import REPORT_PAGE_PNG, check_creatable, replace_folder
from .parallelism import may_fork_a_helper

__all__ = [
    "COORDINATE_GRID",
    "FIBER_ROWS_PER_PAGE",
    "GRID",
    "TITLES",
    "ReportFigures",
    "ReportPage",
    "make_report",
    "muscle_panels",
    "page_title",
    "report_command",
]

#: rows x columns of muscle panels on a page
GRID = (4, 4)
#: rows x columns of coordinate panels (reserves, joint moments) on a page
COORDINATE_GRID = (4, 3)
#: muscles per fiber-length page
FIBER_ROWS_PER_PAGE = 20
#: A4 landscape, inches
PAGE_SIZE_IN = (11.69, 8.27)
PNG_DPI = 100

TITLES = {
    "summary": "Summary",
    "notes": "Notes on the inputs, the solves and the comparison",
    "activations": "Muscle activations",
    "tendon_forces": "Tendon forces",
    "reserves": "Reserve torques",
    "moments": "Joint moments: inverse dynamics vs muscles + reserve",
    "fiber_lengths": "Normalized fiber lengths on the active force-length curve",
}

_STYLE = {
    "font.size": 9,
    "axes.titlesize": 10,
    "axes.labelsize": 8.5,
    "xtick.labelsize": 8,
    "ytick.labelsize": 8,
    "legend.fontsize": 9,
    "figure.titlesize": 13,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "grid.linewidth": 0.6,
    "axes.spines.top": False,
    "axes.spines.right": False,
    "lines.linewidth": 1.5,
    "pdf.fonttype": 42,
}

_SIDE_STYLE = {"_r": "-", "": "-", "_l": "--"}

# Anatomical order: (group, patterns matched at the start of the lower-case name without side)
_GROUPS: tuple[tuple[str, tuple[str, ...]], ...] = (
    (
        "hip",
        (
            r"glut|glmax|glmed|glmin|gmax|gmed|gmin",
            r"ilio|iliacus|psoas",
            r"add|pect",
            r"piri|peri$|gem|quad|obt",  # gait2392 names the piriformis peri
            r"tfl|tensor",
            r"sar",
        ),
    ),
    (
        "knee",
        (
            r"ham|semimem|semiten|bflh|bfsh|bifem|bi_fem|bicep|bf_",
            r"grac",
            r"rect|recfem|rec_fem",
            r"vas",
        ),
    ),
    (
        "ankle",
        (
            r"gas|med_gas|lat_gas",
            r"sol",
            r"tibpost|tib_post|post_tib",
            r"tibant|tib_ant|ant_tib",
            r"per",
            r"edl|ehl|ext_dig|ext_hal",
            r"fdl|fhl|flex_dig|flex_hal",
        ),
    ),
)


def page_title(kind: str, trial: str, page: int = 1, n_pages: int = 1) -> str:
    """The suptitle of a page: ``"<TITLES[kind]>: <trial>"`` plus ``" (page i of n)"``."""
    title = f"{TITLES[kind]}: {trial}"
    if n_pages > 1:
        title += f" (page {page} of {n_pages})"
    return title


def split_side(name: str) -> tuple[str, str]:
    """(base, side) with side ``"_r"``, ``"_l"`` or ``""``."""
    for side in ("_r", "_l"):
        if name.endswith(side) and len(name) > 2:
            return name[:-2], side
        if name.endswith(side.upper()) and len(name) > 2:
            return name[:-2], side
    return name, ""


def anatomical_key(name: str) -> tuple[int, int, str]:
    """Sort key: hip, knee, ankle muscles (in the order of the patterns), then the others."""
    base = split_side(name)[0].lower()
    for g, (_, patterns) in enumerate(_GROUPS):
        for p, pattern in enumerate(patterns):
            if re.match(pattern, base):
                return g, p, base
    return len(_GROUPS), 0, base


def muscle_group(name: str) -> str:
    g = anatomical_key(name)[0]
    return _GROUPS[g][0] if g < len(_GROUPS) else "other"


def muscle_panels(muscles: Iterable[str]) -> list[tuple[str, list[str]]]:
    """Panels of a muscle grid: (base name, [muscle names, right before left]) in anatomical
    order; a muscle with both sides (``x_r``, ``x_l``) takes one panel."""
    panels: dict[str, list[str]] = {}
    for name in muscles:
        base, _ = split_side(name)
        panels.setdefault(base, []).append(name)
    order = sorted(panels, key=lambda base: anatomical_key(panels[base][0]))
    side_rank = {"_r": 0, "": 0, "_l": 1}
    return [
        (base, sorted(panels[base], key=lambda n: side_rank[split_side(n)[1]])) for base in order
    ]


@dataclass
class ReportPage:
    """One page: its figure, kind (a key of ``TITLES``), suptitle and PNG file if written."""

    figure: object
    kind: str
    title: str
    png: Path | None = None


@dataclass
class ReportFigures:
    """The pages of a report (matplotlib ``Figure`` objects with their titles) and the files."""

    pages: list[ReportPage] = field(default_factory=list)
    pdf: Path | None = None
    png_dir: Path | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def figures(self) -> list:
        return [page.figure for page in self.pages]

    @property
    def titles(self) -> list[str]:
        return [page.title for page in self.pages]

    @property
    def pngs(self) -> list[Path]:
        return [page.png for page in self.pages if page.png is not None]

    def of_kind(self, kind: str) -> list[ReportPage]:
        return [page for page in self.pages if page.kind == kind]

    def __len__(self) -> int:
        return len(self.pages)

    def __iter__(self):
        return iter(self.pages)

    def __getitem__(self, index):
        return self.pages[index]


# --------------------------------------------------------------------------------------------
# helpers


def _chunks(items: Sequence, size: int) -> list[Sequence]:
    return [items[i : i + size] for i in range(0, len(items), size)] or []


def _grid_shape(n: int, grid: tuple[int, int]) -> tuple[int, int]:
    """Rows x columns for n panels on a page of at most ``grid``: as few columns as fit."""
    cols = max(1, min(grid[1], math.ceil(n / grid[0])))
    return math.ceil(n / cols), cols


def _new_figure(title: str):
    from matplotlib.figure import Figure

    fig = Figure(figsize=PAGE_SIZE_IN, layout="constrained")
    fig.suptitle(title, fontweight="bold")
    return fig


def _panel_axes(
    fig, n: int, grid: tuple[int, int], sharex: bool = True, fixed_columns: bool = False
):
    rows, cols = _grid_shape(n, grid)
    if fixed_columns:  # panels of the same width on every page
        cols = min(n, grid[1])
        rows = math.ceil(n / cols)
    axes = np.atleast_1d(fig.subplots(rows, cols, sharex=sharex, squeeze=False)).ravel()
    for ax in axes[n:]:
        ax.remove()
    axes = list(axes[:n])
    # a panel shows its x tick labels when no panel is below it
    for i, ax in enumerate(axes):
        ax.tick_params(labelbottom=i + cols >= n)
    return axes, rows, cols


def _x_values(result: LoadedResults, index: pd.Index, percent: bool) -> np.ndarray:
    time = index.to_numpy(dtype=float)
    if not percent:
        return time
    start, end = result.time_range_s
    return 100.0 * (time - start) / (end - start) if end > start else np.zeros_like(time)


#: time ranges whose ends differ by at most this much are the same window: collocation rows
#: lie up to one mesh interval inside the window's edges (MocoInverse's 0.02 s mesh)
SAME_WINDOW_TOLERANCE_S = 0.03


def time_range_note(primary: LoadedResults, other: LoadedResults, percent: bool) -> str | None:
    """A note when ``other`` covers another time range than ``primary`` (ends more than
    :data:`SAME_WINDOW_TOLERANCE_S` apart): none in common, part of it, or, on axes in % of
    each set's own range (``percent``), curves that do not line up in time; None otherwise."""
    (start, end), (other_start, other_end) = primary.time_range_s, other.time_range_s
    if (abs(start - other_start) <= SAME_WINDOW_TOLERANCE_S
            and abs(end - other_end) <= SAME_WINDOW_TOLERANCE_S):
        return None
    ranges = (f"{other.label} covers {other_start:.4g}-{other_end:.4g} s, {primary.label} "
              f"{start:.4g}-{end:.4g} s")
    common_start, common_end = max(start, other_start), min(end, other_end)
    if common_end <= common_start:
        return (f"{ranges}: no time in common, so their curves do not compare (are they the "
                "same trial?)")
    if percent:
        return (f"{ranges}: with the time in % of each one's own range their curves do not "
                "line up in time; draw the report in seconds (without --percent), or compare "
                "results of the same window")
    return f"{ranges}: they compare within {common_start:.4g}-{common_end:.4g} s only"


def _x_label(percent: bool) -> str:
    return "time (% of trial)" if percent else "time (s)"


#: Okabe and Ito's colour-blind-safe palette (blue, vermillion, bluish green, reddish purple,
#: orange, sky blue, black; their yellow is too pale on white), then grey and brown: matplotlib's
#: default orange and green are a poor pair
PALETTE = ("#0072B2", "#D55E00", "#009E73", "#CC79A7", "#E69F00", "#56B4E9", "#000000",
           "#999999", "#8B4513")


def _color(i: int) -> str:
    return PALETTE[i % len(PALETTE)]


def _result_label(result: LoadedResults) -> str:
    return result.label + (" (NOT CONVERGED)" if result.converged is False else "")


def _legend(fig, results: Sequence[LoadedResults], extra: Sequence = (), sides: bool = False):
    from matplotlib.lines import Line2D

    handles = [
        Line2D([], [], color=_color(i), lw=2, label=_result_label(r)) for i, r in enumerate(results)
    ]
    if sides:
        handles += [
            Line2D([], [], color="0.3", ls="-", label="right (_r)"),
            Line2D([], [], color="0.3", ls="--", label="left (_l)"),
        ]
    handles += list(extra)
    fig.legend(
        handles=handles, loc="outside lower center", ncols=min(len(handles), 6), frameon=False
    )


def _trial(primary: LoadedResults) -> str:
    return str(primary.summary.get("trial") or primary.label)


def _max_reserve(result: LoadedResults) -> float | None:
    value = result.summary.get("max_reserve_torque_Nm")
    if value is not None:
        return float(value)
    table = result.tables.get("reserve_torques_Nm")
    return None if table is None or table.empty else float(np.abs(table.to_numpy()).max())


def _fmt(value, digits: int = 4) -> str:
    if value is None:
        return "–"
    if isinstance(value, bool):
        return "yes" if value else "NO"
    if isinstance(value, float):
        return f"{value:.{digits}g}"
    return str(value)


def _objective(results: LoadedResults) -> str | None:
    """The objective as the summary page shows it: a static optimization's is the trapezoidal
    rule over its frames (with ``objective_sum_over_frames`` beside it), or, written before
    that, a sum over its frames, not a time integral like the others', and says so."""
    value = results.summary.get("objective")
    if value is None:
        return None
    if results.summary.get("formulation") == "static-optimization":
        if "objective_sum_over_frames" in results.summary:
            return f"{_fmt(float(value))} (over the frames' times)"
        return f"{_fmt(float(value))} (sum over frames)"
    return _fmt(float(value)) if isinstance(value, int | float) else str(value)


# --------------------------------------------------------------------------------------------
# pages


def _summary_page(results: Sequence[LoadedResults], title: str, notes: Sequence[str]):
    fig = _new_figure(title)
    ax = fig.add_subplot(111)
    ax.axis("off")
    rows = [
        ("source", lambda r: r.kind if r.source is None else f"{r.kind}: {Path(r.source).name}"),
        ("trial", lambda r: r.summary.get("trial")),
        ("formulation", lambda r: r.summary.get("formulation")),
        ("transcription", lambda r: r.summary.get("transcription")),
        ("solver status", lambda r: r.summary.get("status")),
        ("converged", lambda r: r.converged),
        ("iterations", lambda r: r.summary.get("iterations")),
        ("objective (∫ cost dt)", _objective),
        ("solve wall time (s)", lambda r: r.summary.get("wall_time_s")),
        ("solve CPU time (s)", lambda r: r.summary.get("cpu_time_s")),
        ("build time (s)", lambda r: r.summary.get("build_time_s")),
        ("max |reserve torque| (N m)", _max_reserve),
        ("max moment error (N m)", lambda r: r.summary.get("max_moment_error_Nm")),
        ("muscles", lambda r: len(r.muscles)),
        ("coordinates", lambda r: len(r.coordinates) or None),
        ("mesh intervals", lambda r: r.summary.get("mesh_intervals")),
        ("time window (s)", _window),
        ("padding added (samples)", _padding),
    ]
    width = max(14, int(96 / len(results)))

    def clip(text: str) -> str:
        return text if len(text) <= width else text[: width - 1] + "…"

    cells = [[clip(_fmt(getter(r))) for r in results] for _, getter in rows]
    labels = [clip(_result_label(r)) for r in results]
    failed = [r for r in results if r.converged is False]
    table_top = 0.98 - (0.05 + 0.03 * len(failed) if failed else 0.0)
    table = ax.table(
        cellText=cells,
        rowLabels=[name for name, _ in rows],
        colLabels=labels,
        loc="upper center",
        cellLoc="center",
        bbox=[0.22, 0.36, 0.78, table_top - 0.36],
    )
    table.auto_set_font_size(False)
    table.set_fontsize(9 if len(results) < 4 else 7.5)
    for (row, col), cell in table.get_celld().items():
        cell.set_edgecolor("0.8")
        if row == 0:
            cell.set_text_props(fontweight="bold")
            cell.set_facecolor("0.93")
        if row > 0 and col >= 0:
            name = rows[row - 1][0]
            if name in ("converged", "solver status") and results[col].converged is False:
                cell.set_text_props(color="red", fontweight="bold")
                cell.set_facecolor("#ffe5e5")
    y = 0.31
    if failed:
        text = "NOT CONVERGED — these numbers are not a solution:\n" + "\n".join(
            f"{r.label}: {r.summary.get('status', 'unknown status')} after "
            f"{r.summary.get('iterations', '?')} iterations"
            for r in failed
        )
        ax.text(
            0.5,
            0.995,
            text,
            transform=ax.transAxes,
            ha="center",
            va="top",
            fontsize=14,
            color="white",
            fontweight="bold",
            bbox={"boxstyle": "round,pad=0.5", "facecolor": "#c00000", "edgecolor": "none"},
            zorder=5,
        )
    settings = results[0].summary.get("settings") or {}
    if settings:
        items = []
        for key, value in settings.items():
            if isinstance(value, dict):
                if set(value) == {"lower", "upper"}:
                    value = f"[{value['lower']:g}, {value['upper']:g}]"
                else:
                    value = ", ".join(f"{k}={v}" for k, v in value.items() if v not in ({}, None))
            items.extend(textwrap.wrap(f"{key} = {value}", 52, subsequent_indent="    "))
        ax.text(
            0.0,
            y,
            f"Settings of {results[0].label}:",
            transform=ax.transAxes,
            fontweight="bold",
            va="top",
        )
        n_cols = 3
        per_col = math.ceil(len(items) / n_cols)
        for c in range(n_cols):
            chunk = items[c * per_col : (c + 1) * per_col]
            ax.text(
                c / n_cols,
                y - 0.035,
                "\n".join(chunk),
                transform=ax.transAxes,
                va="top",
                fontsize=7.5,
                family="monospace",
                linespacing=1.35,
            )
    if notes:  # in full on the notes page, which nothing else shares
        ax.text(
            0.0,
            0.0,
            f"{len(notes)} note{'s' if len(notes) > 1 else ''} on the inputs, the solves or the "
            "comparison: see the notes page",
            transform=ax.transAxes,
            va="bottom",
            fontsize=9,
            fontweight="bold",
            color="#8a4b00",
        )
    return fig


def _window(results: LoadedResults) -> str:
    """The window the solve was asked for (summary.json's ``window_s``), else the data's."""
    window = results.summary.get("window_s")
    if isinstance(window, list | tuple) and len(window) == 2:
        return "{:.3f} – {:.3f}".format(*window)
    return "{:.3f} – {:.3f}".format(*results.time_range_s)


def _padding(results: LoadedResults) -> str | None:
    """'5 / 0 (data end)': the samples the window was padded by at its start / end, and
    whether the data ended before the padding asked for."""
    added = results.summary.get("padding_added_samples")
    if not (isinstance(added, list | tuple) and len(added) == 2):
        return None
    asked = results.summary.get("padding_asked_samples")
    short = isinstance(asked, int) and asked > 0 and min(added) < asked
    return f"{added[0]} / {added[1]}" + (" (data end)" if short else "")


#: who solved a set, by its kind (for the notes)
KIND_NAMES = {"results": "muscle_redundancy", "moco": "MocoInverse",
              "static_optimization": "OpenSim Static Optimization"}

#: wrapped lines of notes per notes page (at 9 pt on an A4 landscape page)
NOTE_LINES_PER_PAGE = 44


def _notes_pages(notes: Sequence[str], trial: str) -> list[tuple[object, str]]:
    """The notes, wrapped, on as many pages as they need (a note is never split)."""
    pages: list[list[str]] = [[]]
    used = 0
    for note in notes:
        wrapped = textwrap.fill(f"• {note}", 165, subsequent_indent="   ")
        lines = wrapped.count("\n") + 1
        if pages[-1] and used + lines > NOTE_LINES_PER_PAGE:
            pages.append([])
            used = 0
        pages[-1].append(wrapped)
        used += lines
    figures = []
    for p, chunk in enumerate(pages, start=1):
        title = page_title("notes", trial, p, len(pages))
        fig = _new_figure(title)
        ax = fig.add_subplot(111)
        ax.axis("off")
        ax.text(0.0, 1.0, "\n".join(chunk), transform=ax.transAxes, va="top", fontsize=9,
                color="#5a3200", linespacing=1.4)
        figures.append((fig, title))
    return figures


def solve_notes(results: Sequence[LoadedResults]) -> list[str]:
    """The notes each solve's summary.json keeps (``input_notes``, ``solution_notes``), each
    prefixed with the labels of the sets that have it (the same input note of one trial
    solved three ways is said once)."""
    labels: dict[str, list[str]] = {}
    for result in results:
        for key in ("input_notes", "solution_notes"):
            for note in result.summary.get(key) or []:
                labels.setdefault(note, [])
                if result.label not in labels[note]:
                    labels[note].append(result.label)
    return [f"{', '.join(names)}: {note}" for note, names in labels.items()]


def _muscle_grid_pages(
    kind, primary, results, table_name, ylabel, trial, grid, percent, y_from_zero=True, min_top=None
):
    panels = muscle_panels(primary.muscles)
    pages = _chunks(panels, grid[0] * grid[1])
    any_left = any(split_side(n)[1] == "_l" for _, names in panels for n in names)
    # muscles active only to cancel a negative passive force (summary.json), marked with *
    cancelling = set(primary.summary.get("passive_force_cancelling_muscles") or {})
    figures = []
    for p, chunk in enumerate(pages, start=1):
        title = page_title(kind, trial, p, len(pages))
        fig = _new_figure(title)
        axes, rows, cols = _panel_axes(fig, len(chunk), grid, fixed_columns=True)
        for k, (ax, (base, names)) in enumerate(zip(axes, chunk, strict=True)):
            top = 0.0
            for i, result in enumerate(results):
                table = (
                    table_name(result) if callable(table_name) else result.tables.get(table_name)
                )
                if table is None:
                    continue
                for name in names:
                    if name not in table.columns:
                        continue
                    side = split_side(name)[1]
                    x = _x_values(result, table.index, percent)
                    ax.plot(
                        x,
                        table[name].to_numpy(),
                        color=_color(i),
                        ls=_SIDE_STYLE[side],
                        lw=1.8 if i == 0 else 1.4,
                    )
                    top = max(top, float(np.nanmax(table[name].to_numpy())))
            group = muscle_group(names[0])
            marked = "*" if any(n in cancelling for n in names) else ""
            ax.set_title(f"{base}{marked}" + (f"  ({group})" if group != "other" else ""),
                         loc="left")
            if y_from_zero:
                ax.set_ylim(0, max(top * 1.08, min_top or 0) or 1)
            if k % cols == 0:
                ax.set_ylabel(ylabel)
            if k + cols >= len(chunk):
                ax.set_xlabel(_x_label(percent))
        shown = [
            r
            for r in results
            if (table_name(r) if callable(table_name) else r.tables.get(table_name)) is not None
        ]
        _legend(fig, shown, sides=any_left)
        if any(n in cancelling for _, names in chunk for n in names):
            fig.text(0.01, 0.005, f"* at times active while its tendon carries almost no "
                     f"force in {primary.label}: there the activation only cancels a negative "
                     "passive fiber force (the notes page says when)", fontsize=7.5,
                     color="#8a4b00")
        figures.append((fig, title))
    return figures


def _corner_text(ax, text: str) -> None:
    """A panel's figure of merit in its upper right corner, over a faint white box, with the
    y range raised so that the box covers no data."""
    low, high = ax.get_ylim()
    ax.set_ylim(low, high + 0.2 * (high - low))
    ax.text(0.99, 0.97, text, transform=ax.transAxes, ha="right", va="top", fontsize=7,
            color="0.3", zorder=6,
            bbox={"boxstyle": "round,pad=0.2", "facecolor": "white", "alpha": 0.7,
                  "edgecolor": "none"})


def _tendon_table_choice(results):
    """('tendon_forces_N', label) if every set with tendon data has N; else normalized."""
    having = [r for r in results if "tendon_forces_N" in r or "tendon_forces_normalized" in r]
    if not having:
        return None, None
    if all("tendon_forces_N" in r for r in having):
        return "tendon_forces_N", "tendon force (N)"
    return "tendon_forces_normalized", "tendon force F$^T$/F$^M_0$ (–)"


def _coordinate_pages(kind, primary, trial, grid, draw):
    coordinates = primary.coordinates
    pages = _chunks(coordinates, grid[0] * grid[1])
    figures = []
    for p, chunk in enumerate(pages, start=1):
        title = page_title(kind, trial, p, len(pages))
        fig = _new_figure(title)
        axes, rows, cols = _panel_axes(fig, len(chunk), grid)
        for k, (ax, coordinate) in enumerate(zip(axes, chunk, strict=True)):
            draw(ax, coordinate, first_col=k % cols == 0, bottom=k + cols >= len(chunk))
        figures.append((fig, title))
    return figures


def _reserve_pages(primary, results, trial, percent):
    having = [(i, r) for i, r in enumerate(results) if "reserve_torques_Nm" in r]

    def draw(ax, coordinate, first_col, bottom):
        ax.axhline(0.0, color="0.5", lw=0.8)
        peaks = []
        for i, result in having:
            table = result.tables["reserve_torques_Nm"]
            if coordinate not in table.columns:
                continue
            values = table[coordinate].to_numpy()
            ax.plot(_x_values(result, table.index, percent), values, color=_color(i))
            peaks.append(float(np.abs(values).max()))
        ax.set_title(coordinate, loc="left")
        if peaks:  # inside the panel: beside the title it ran over it in three columns
            _corner_text(ax, f"max |T$_R$| = {peaks[0]:.3g} N m ({having[0][1].label})")
        ax.set_ylabel("reserve torque (N m)")
        if bottom:
            ax.set_xlabel(_x_label(percent))

    figures = _coordinate_pages("reserves", primary, trial, COORDINATE_GRID, draw)
    for fig, _ in figures:
        _legend(fig, [r for _, r in having])
    return figures


def _moment_pages(primary, results, trial, percent):
    from matplotlib.lines import Line2D

    having = [
        (i, r) for i, r in enumerate(results) if "moments_id_Nm" in r and "muscle_moments_Nm" in r
    ]

    def draw(ax, coordinate, first_col, bottom):
        ax.axhline(0.0, color="0.5", lw=0.8)
        drawn_id = False
        errors = []
        for i, result in having:
            id_table = result.tables["moments_id_Nm"]
            if coordinate not in id_table.columns:
                continue
            x = _x_values(result, id_table.index, percent)
            muscles = result.tables["muscle_moments_Nm"][coordinate].to_numpy()
            reserve = (
                result.tables["reserve_torques_Nm"][coordinate].to_numpy()
                if "reserve_torques_Nm" in result
                and coordinate in result.tables["reserve_torques_Nm"].columns
                else np.zeros_like(muscles)
            )
            if not drawn_id:
                ax.plot(x, id_table[coordinate].to_numpy(), color="0.75", lw=4.5, zorder=1)
                drawn_id = True
            ax.plot(x, muscles + reserve, color=_color(i), ls=":", lw=1.6, zorder=3)
            ax.plot(x, muscles, color=_color(i), lw=1.2, zorder=2)
            ax.plot(x, reserve, color=_color(i), ls="--", lw=1.0, zorder=2)
            errors.append(float(np.abs(id_table[coordinate].to_numpy() - muscles - reserve).max()))
        if errors:
            _corner_text(ax, f"max |ID − muscles − reserve| = {errors[0]:.2g} N m "
                             f"({having[0][1].label})")
        ax.set_title(coordinate, loc="left")
        ax.set_ylabel("moment (N m)")
        if bottom:
            ax.set_xlabel(_x_label(percent))

    extra = [
        Line2D([], [], color="0.75", lw=4.5, label="inverse dynamics"),
        Line2D([], [], color="0.3", lw=1.2, label="muscles"),
        Line2D([], [], color="0.3", ls="--", lw=1.0, label="reserve"),
        Line2D([], [], color="0.3", ls=":", lw=1.6, label="muscles + reserve"),
    ]
    figures = _coordinate_pages("moments", primary, trial, COORDINATE_GRID, draw)
    for fig, _ in figures:
        _legend(fig, [r for _, r in having], extra=extra)
    return figures


def _curves_for(primary: LoadedResults):
    from .physics.curves import CurveSet, adjusted_curves

    settings = primary.summary.get("settings") or {}
    name = settings.get("curve_set") or ("opensim" if primary.kind == "moco" else "paper")
    curves = CurveSet.named(name)
    return adjusted_curves(
        curves,
        ignore_passive=bool(settings.get("ignore_passive_fiber_force", False)),
        active_width_scale=float(settings.get("active_force_width_scale", 1.0) or 1.0),
    ), name


def _fiber_pages(primary, results, trial):
    having = [(i, r) for i, r in enumerate(results) if "fiber_lengths_normalized" in r]
    muscles = [name for _, names in muscle_panels(primary.muscles) for name in names]
    pages = _chunks(muscles, FIBER_ROWS_PER_PAGE)
    curves, curve_name = _curves_for(primary)
    lengths = np.linspace(0.2, 1.9, 400)  # the widest fiber-length bounds in use, 0.2 to 1.8
    active = np.asarray(curves.active_force_length(lengths), dtype=float)
    passive = np.asarray(curves.passive_force_length(lengths), dtype=float)
    figures = []
    n_sets = len(having)
    for p, chunk in enumerate(pages, start=1):
        title = page_title("fiber_lengths", trial, p, len(pages))
        fig = _new_figure(title)
        top, bottom = fig.subplots(
            2, 1, sharex=True, gridspec_kw={"height_ratios": [1, max(2.0, len(chunk) / 6)]}
        )
        top.plot(lengths, active, color="k", lw=2, label="active f$_{act}$")
        top.plot(lengths, passive, color="0.5", lw=1.4, ls="--", label="passive f$_{pas}$")
        # the paper's passive curve dips below zero under the optimal length (to -0.019):
        # shown, as it is why a short fiber with a slack tendon can be active at no force
        top.set_ylim(min(0.0, float(passive.min()) * 1.5), 1.25)
        top.axhline(0.0, color="0.6", lw=0.6)
        top.set_ylabel("force multiplier (–)")
        top.set_title(f"Force-length curves ({curve_name} constants)", loc="left")
        top.legend(loc="upper left", frameon=False)
        for ax in (top, bottom):
            ax.axvline(1.0, color="0.4", lw=0.8, ls=":")
        span_lo, span_hi = [], []
        for row, name in enumerate(chunk):
            for j, (i, result) in enumerate(having):
                table = result.tables["fiber_lengths_normalized"]
                if name not in table.columns:
                    continue
                values = table[name].to_numpy()
                y = row + (j - (n_sets - 1) / 2) * (0.6 / max(n_sets, 1))
                lo, hi = float(values.min()), float(values.max())
                bottom.plot(
                    [lo, hi],
                    [y, y],
                    color=_color(i),
                    lw=5 if n_sets < 3 else 3,
                    solid_capstyle="butt",
                )
                bottom.plot(
                    [float(np.median(values))],
                    [y],
                    "o",
                    color="white",
                    ms=5,
                    mec=_color(i),
                    mew=1.2,
                )
                span_lo.append(lo)
                span_hi.append(hi)
        bottom.set_yticks(range(len(chunk)))
        bottom.set_yticklabels(chunk)
        bottom.set_ylim(len(chunk) - 0.5, -0.5)
        bottom.grid(axis="y", alpha=0.15)
        bottom.set_xlabel("normalized fiber length l$^M$/l$^M_0$ (–)")
        bottom.set_ylabel("muscle")
        bottom.set_title(
            "Range of each muscle's fiber length over the trial (bar: min–max, dot: median)",
            loc="left",
        )
        bounds = (primary.summary.get("settings") or {}).get("fiber_length_bounds") or {}
        drawn_bounds = [float(bounds[k]) for k in ("lower", "upper")
                        if isinstance(bounds.get(k), int | float)]
        for value in drawn_bounds:  # the bounds the primary solve used
            bottom.axvline(value, color="#8a4b00", lw=1.0, ls="--")
        if drawn_bounds:
            bottom.text(1.0, 1.0, "dashed: the fiber-length bounds of "
                        f"{primary.label} ({', '.join(f'{b:g}' for b in drawn_bounds)})",
                        transform=bottom.transAxes, ha="right", va="bottom", fontsize=7.5,
                        color="#8a4b00")
        lo = min([0.4, *span_lo, *drawn_bounds]) - 0.05
        hi = max([1.6, *span_hi, *drawn_bounds]) + 0.05
        bottom.set_xlim(lo, hi)
        _legend(fig, [r for _, r in having])
        figures.append((fig, title))
    return figures


def _input_mismatch(
    primary: LoadedResults, other: LoadedResults, tolerance_Nm: float = 0.5
) -> str | None:
    """A note if the two sets' inverse-dynamics moments differ (not the same input data)."""
    a, b = primary.tables.get("moments_id_Nm"), other.tables.get("moments_id_Nm")
    if a is None or b is None:
        return None
    common = [c for c in a.columns if c in b.columns]
    start = max(a.index[0], b.index[0])
    end = min(a.index[-1], b.index[-1])
    if not common or end <= start:
        return None
    # at the coarser table's own times, the finer one interpolated there: interpolating the
    # coarser one (a mesh's 10 ms points) cuts the moments' peaks by up to a newton-metre
    def inside(table):
        index = table.index.to_numpy()
        return table[(index >= start - 1e-9) & (index <= end + 1e-9)]

    coarse, fine = sorted((inside(a), inside(b)), key=len)
    if coarse.empty:
        return None
    times = coarse.index.to_numpy()
    worst, where = 0.0, ""
    for coordinate in common:
        difference = np.abs(
            coarse[coordinate].to_numpy()
            - np.interp(times, fine.index.to_numpy(), fine[coordinate].to_numpy())
        ).max()
        if difference > worst:
            worst, where = float(difference), coordinate
    if worst <= tolerance_Nm:
        return None
    return (
        f"the inverse-dynamics moments of {other.label} and {primary.label} differ by up "
        f"to {worst:.3g} N m ({where}): they were not solved from the same data"
    )


# --------------------------------------------------------------------------------------------


def make_report(
    results,
    compare: Iterable = (),
    output_pdf: str | os.PathLike | None = None,
    png_dir: str | os.PathLike | None = None,
    percent_of_trial: bool = False,
    grid: tuple[int, int] = GRID,
) -> ReportFigures:
    """Draw the report of ``results`` with ``compare`` overlaid; write a PDF and PNGs.

    ``results`` and each of ``compare``: a :class:`LoadedResults`, a results folder, a
    MocoInverse or Static Optimization ``.sto`` file, or ``"label=path"``. ``output_pdf``: the
    multi-page PDF to write (None: none); ``png_dir``: a folder for one PNG per page
    (``page01_summary.png`` ...; None: none). ``percent_of_trial``: time axes in % of each
    set's own time window instead of seconds. ``grid``: rows x columns of muscle panels.

    Returns the pages (figures and suptitles) and the files written.
    """
    import matplotlib

    primary = load_any(results)
    others = [load_any(c) for c in compare]
    all_results = [primary, *others]
    seen: dict[str, int] = {}
    for result in all_results:  # distinct legend labels
        count = seen.get(result.label, 0)
        seen[result.label] = count + 1
        if count:
            result.label = f"{result.label} #{count + 1}"
    notes: list[str] = []
    primary_muscles = set(primary.muscles)
    for other in others:
        common = primary_muscles & set(other.muscles)
        if not common:
            notes.append(
                f"{other.label} has no muscle in common with {primary.label}: it "
                "does not appear in the muscle pages"
            )
        elif len(common) < len(primary_muscles):
            notes.append(
                f"{other.label} has {len(common)} of the {len(primary_muscles)} "
                f"muscles of {primary.label}"
            )
        mismatch = _input_mismatch(primary, other)
        if mismatch is not None:
            notes.append(mismatch)
        apart = time_range_note(primary, other, percent_of_trial)
        if apart is not None:
            notes.append(apart)
        if (other.kind != primary.kind and other.summary.get("objective") is not None
                and primary.summary.get("objective") is not None):
            notes.append(
                f"{other.label} is {KIND_NAMES.get(other.kind, 'another tool')}'s solution "
                f"of its own problem (its inputs, muscle curves, cost and tolerances), "
                f"{primary.label} {KIND_NAMES.get(primary.kind, 'another tool')}'s: their "
                "objectives are not comparable"
            )
    for result in all_results:
        notes.extend(
            f"{result.label}: {note}" for note in result.notes if not note.startswith("not muscles")
        )
    trial = _trial(primary)
    report = ReportFigures(notes=notes)
    with matplotlib.rc_context(_STYLE):
        drawn: list[tuple[str, object, str]] = []
        title = page_title("summary", trial)
        shown_notes = [*notes, *solve_notes(all_results)]
        drawn.append(("summary", _summary_page(all_results, title, shown_notes), title))
        for fig, title in _notes_pages(shown_notes, trial) if shown_notes else ():
            drawn.append(("notes", fig, title))
        for fig, title in _muscle_grid_pages(
            "activations",
            primary,
            all_results,
            "activations",
            "activation (–)",
            trial,
            grid,
            percent_of_trial,
            min_top=0.1,
        ):
            drawn.append(("activations", fig, title))
        tendon_table, tendon_label = _tendon_table_choice(all_results)
        if tendon_table is not None and tendon_table in primary:
            for fig, title in _muscle_grid_pages(
                "tendon_forces",
                primary,
                all_results,
                tendon_table,
                tendon_label,
                trial,
                grid,
                percent_of_trial,
            ):
                drawn.append(("tendon_forces", fig, title))
        if "reserve_torques_Nm" in primary:
            for fig, title in _reserve_pages(primary, all_results, trial, percent_of_trial):
                drawn.append(("reserves", fig, title))
        if "moments_id_Nm" in primary and "muscle_moments_Nm" in primary:
            for fig, title in _moment_pages(primary, all_results, trial, percent_of_trial):
                drawn.append(("moments", fig, title))
        if "fiber_lengths_normalized" in primary:
            for fig, title in _fiber_pages(primary, all_results, trial):
                drawn.append(("fiber_lengths", fig, title))
        report.pages = [ReportPage(fig, kind, title) for kind, fig, title in drawn]

        if png_dir is not None:
            png_dir = Path(png_dir)
            png_dir.mkdir(parents=True, exist_ok=True)
            counts: dict[str, int] = {}
            totals = {kind: sum(1 for p in report.pages if p.kind == kind) for kind in TITLES}
            for number, page in enumerate(report.pages, start=1):
                counts[page.kind] = counts.get(page.kind, 0) + 1
                suffix = f"_{counts[page.kind]}" if totals[page.kind] > 1 else ""
                page.png = png_dir / f"page{number:02d}_{page.kind}{suffix}.png"
            report.png_dir = png_dir
        if output_pdf is not None:
            output_pdf = Path(output_pdf)
            output_pdf.parent.mkdir(parents=True, exist_ok=True)
        _write_pages(report, png_dir is not None, output_pdf, trial)
    return report


#: a helper drawing the PNGs that takes longer than this is killed; this process draws them
PNG_CHILD_TIMEOUT_S = 300.0


def _write_pages(report: ReportFigures, pngs: bool, output_pdf: Path | None, trial: str) -> None:
    """Draw every page as a PNG (``page.png``) and into one PDF. Each is a full draw of the
    figure, its constrained layout included (hundreds of panels' tick labels measured, as
    long as the drawing itself), so with both asked for and a second CPU a forked child draws
    the PNGs while this process draws the PDF; otherwise the PDF reuses the layout found for
    the PNGs. A child that fails or is killed costs time and a warning: the PNGs are then
    drawn here."""
    from matplotlib.backends import backend_agg, backend_pdf  # noqa: F401  (not in the child)

    def write_pngs() -> None:
        for page in report.pages:
            page.figure.savefig(page.png, dpi=PNG_DPI)

    def write_pdf() -> None:
        partial = output_pdf.with_name(f".{output_pdf.name}.partial")
        try:
            with backend_pdf.PdfPages(
                partial,
                metadata={"Title": f"Muscle redundancy report: {trial}",
                          "Creator": "muscle_redundancy"},
            ) as pdf:
                for page in report.pages:
                    pdf.savefig(page.figure)
            os.replace(partial, output_pdf)
        finally:
            partial.unlink(missing_ok=True)
        report.pdf = output_pdf

    if pngs and output_pdf is not None and may_fork_a_helper():
        from PIL import Image

        Image.preinit()  # PIL's image plugins, else imported at the child's first PNG
        why_not = beside_forked_child(write_pngs, write_pdf, PNG_CHILD_TIMEOUT_S)
        if why_not is not None:
            warnings.warn(
                f"drawing the PNGs in a helper process did not work ({why_not}); this process "
                "drew them instead",
                RuntimeWarning,
                stacklevel=3,
            )
            write_pngs()
        return
    if pngs:
        write_pngs()
    if output_pdf is not None:
        engines = [page.figure.get_layout_engine() for page in report.pages]
        if pngs:  # laid out for the PNGs already
            for page in report.pages:
                page.figure.set_layout_engine("none")
        try:
            write_pdf()
        finally:
            for page, engine in zip(report.pages, engines, strict=True):
                page.figure.set_layout_engine(engine)  # redrawn later: laid out again


def _check_targets(output: Path, png_dir: Path, replace_pdf: bool) -> None:
    """Where the report goes can take it, and nothing of the user's is replaced: an existing
    PDF only if ``replace_pdf``, a PNG folder only if it holds nothing but report pages."""
    if output.is_dir():
        raise ValueError(f"report output {str(output)!r} is a folder; name a .pdf file")
    if output.exists() and not replace_pdf:
        raise FileExistsError(
            f"report output {str(output)!r} already exists; nothing was overwritten. Name "
            "another file, or pass --overwrite to replace it"
        )
    try:
        check_creatable(output, "the report")
    except ValueError as error:
        raise ValueError(f"{error}; name another .pdf file") from None
    if png_dir.is_symlink():
        raise ValueError(
            f"the report's PNG folder {str(png_dir)!r} is a symbolic link (the pages replace the "
            "folder as a whole); make it a folder, or name another .pdf file"
        )
    if png_dir.exists():
        if not png_dir.is_dir():
            raise ValueError(
                f"the report's PNG folder {str(png_dir)!r} is a file; move it, or name "
                "another .pdf file"
            )
        other = sorted(p.name for p in png_dir.iterdir() if not REPORT_PAGE_PNG.fullmatch(p.name))
        if other:
            shown = ", ".join(other[:5]) + (" ..." if len(other) > 5 else "")
            raise ValueError(
                f"the report's PNG folder {str(png_dir)!r} holds other files ({shown}); move "
                "them, or name another .pdf file"
            )


def report_command(
    results_dir: str | os.PathLike,
    compare: Sequence[str | os.PathLike] = (),
    output: str | os.PathLike | None = None,
    percent_of_trial: bool = False,
    overwrite: bool = False,
) -> ReportFigures:
    """What ``mrs report RESULTS_DIR --compare OTHER ... [--output report.pdf]`` does.

    ``results_dir``: a results folder (or a reference .sto). ``compare``: results folders,
    MocoInverse solution or Static Optimization activation files, each optionally written
    ``label=path``. ``output``: the PDF (default ``<results_dir>/report.pdf``); the PNGs go to
    ``<output stem>_png/`` beside it. Returns the :class:`ReportFigures` (``.pdf``, ``.pngs``,
    ``.titles``). Raises FileNotFoundError / ResultsError naming a path that cannot be read,
    ValueError / FileExistsError where the report cannot go: an existing PDF named by
    ``output`` is replaced only if ``overwrite`` (the default one always is), the PNG folder
    only if it holds report pages alone (old pages not redrawn are removed).
    """
    source = Path(results_dir)
    primary = load_any(source)
    replace_pdf = overwrite or output is None
    if output is None:
        output = source / "report.pdf" if source.is_dir() else source.with_suffix(".report.pdf")
    output = Path(output)
    if output.suffix.lower() != ".pdf":
        output = (
            output.with_suffix(output.suffix + ".pdf")
            if output.suffix
            else (output.with_suffix(".pdf"))
        )
    png_dir = output.with_name(f"{output.stem}_png")
    _check_targets(output, png_dir, replace_pdf)
    others = [load_any(c) for c in compare]
    # the pages are drawn into a fresh folder that replaces the old one when all are drawn:
    # an interrupted report leaves the old pages as they were, not old and new mixed
    output.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(
        tempfile.mkdtemp(prefix=f".{png_dir.name}.", suffix=".partial", dir=png_dir.parent)
    )
    try:
        figures = make_report(
            primary, others, output_pdf=output, png_dir=staging, percent_of_trial=percent_of_trial
        )
        os.chmod(staging, 0o755)
        replace_folder(staging, png_dir)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    for page in figures.pages:
        if page.png is not None:
            page.png = png_dir / page.png.name
    figures.png_dir = png_dir
    return figures
