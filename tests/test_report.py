"""Report figures: the results loaders and the pages of ``make_report``."""

from __future__ import annotations

import json
import math
import re
import shutil
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from muscle_redundancy.io.results import (
    LoadedResults,
    ResultsError,
    load_any,
    load_reference,
    load_results,
)
from muscle_redundancy.report import (
    COORDINATE_GRID,
    FIBER_ROWS_PER_PAGE,
    GRID,
    PAGE_SIZE_IN,
    PNG_DPI,
    make_report,
    muscle_panels,
    page_title,
    report_command,
)

TRIAL = "synthetic_gait"
MOCO = "mocoinverse/walk3d_rigid_fbp_mesh0.02_solution.sto"
SO = "opensim_static_optimization/walk3d_SO_dgf_step1_StaticOptimization_activation.sto"


@pytest.fixture(scope="session")
def solved_folders(tmp_path_factory) -> dict[str, Path]:
    """The built-in example solved once (trapezoidal, 40 intervals) with F3 and rigid tendons,
    written as results folders."""
    from muscle_redundancy.examples.synthetic import make_example
    from muscle_redundancy.problem.settings import Settings
    from muscle_redundancy.solving.solve import solve

    example = make_example()
    root = tmp_path_factory.mktemp("report_results")
    folders = {}
    for name, formulation in (("compliant", "F3"), ("rigid", "rigid")):
        settings = Settings(formulation=formulation, transcription="trapezoidal", mesh_intervals=40)
        solution = solve(example.trial, settings)
        assert solution.converged
        folders[name] = solution.write(root / name)
    return folders


@pytest.fixture(scope="session")
def report(solved_folders, tmp_path_factory):
    out = tmp_path_factory.mktemp("report")
    primary = load_results(solved_folders["compliant"])
    rigid = load_results(solved_folders["rigid"])
    pages = make_report(primary, [rigid], output_pdf=out / "report.pdf", png_dir=out / "png")
    return pages, primary, rigid


def pdf_page_count(path: Path) -> int:
    return len(re.findall(rb"/Type\s*/Page(?![s\w])", path.read_bytes()))


def expected_pages(n_muscles: int, n_panels: int, n_coordinates: int, grid=GRID,
                   notes: bool = False) -> dict:
    per_page = grid[0] * grid[1]
    per_coordinate_page = COORDINATE_GRID[0] * COORDINATE_GRID[1]
    return {
        "summary": 1,
        **({"notes": 1} if notes else {}),
        "activations": math.ceil(n_panels / per_page),
        "tendon_forces": math.ceil(n_panels / per_page),
        "reserves": math.ceil(n_coordinates / per_coordinate_page),
        "moments": math.ceil(n_coordinates / per_coordinate_page),
        "fiber_lengths": math.ceil(n_muscles / FIBER_ROWS_PER_PAGE),
    }


# ---------------------------------------------------------------------------------- loaders


def test_load_results_reads_every_table(solved_folders):
    results = load_results(solved_folders["compliant"])
    assert results.kind == "results"
    assert results.label == "compliant (F3)"
    assert results.converged is True
    assert results.summary["trial"] == TRIAL
    assert len(results.muscles) == 9
    assert results.coordinates == ["hip_flexion_r", "knee_angle_r", "ankle_angle_r"]
    for name in (
        "excitations",
        "activations",
        "tendon_forces_normalized",
        "tendon_forces_N",
        "fiber_lengths_normalized",
        "fiber_velocities_normalized",
        "reserve_torques_Nm",
        "moments_id_Nm",
        "muscle_moments_Nm",
    ):
        table = results.table(name)
        assert isinstance(table, pd.DataFrame), name
        assert table.index.name == "time"
    assert list(results.table("tendon_forces_N").columns) == results.muscles
    # the moment balance holds in what was read back
    balance = (
        results.table("moments_id_Nm")
        - results.table("muscle_moments_Nm")
        - results.table("reserve_torques_Nm")
    )
    assert np.abs(balance.to_numpy()).max() < 1e-6
    assert results.table("activations").to_numpy().min() >= 0.0
    assert results.notes == []


def test_load_results_notes_every_missing_file(solved_folders, tmp_path):
    """A file gone from a results folder is noted, the moments file too (its page is then
    left out of the report; was: left out without a word)."""
    import shutil

    folder = tmp_path / "old"
    shutil.copytree(solved_folders["compliant"], folder)
    (folder / "moments_Nm.sto").unlink()
    (folder / "fiber_lengths_normalized.sto").unlink()
    results = load_results(folder)
    assert results.notes == ["fiber_lengths_normalized.sto is missing", "moments_Nm.sto is missing"]
    assert "moments_id_Nm" not in results.tables


def test_load_results_errors_name_the_folder(tmp_path, solved_folders):
    with pytest.raises(FileNotFoundError, match="nowhere"):
        load_results(tmp_path / "nowhere")
    empty = tmp_path / "not_results"
    empty.mkdir()
    (empty / "notes.txt").write_text("x")
    with pytest.raises(ResultsError, match="not_results.*activations.sto") as info:
        load_results(empty)
    assert "notes.txt" in str(info.value)
    with pytest.raises(ResultsError, match="load_reference"):
        load_results(solved_folders["compliant"] / "activations.sto")
    with pytest.raises(ResultsError, match="load_results") as info:
        load_reference(solved_folders["compliant"] / "reserve_torques_Nm.sto")
    # what to compare with, in words that hold for the command too (--compare)
    assert "a results folder, a MocoInverse solution or a Static Optimization" in str(info.value)
    with pytest.raises(ResultsError, match="is a folder"):
        load_reference(solved_folders["compliant"])
    broken = tmp_path / "broken"
    shutil.copytree(solved_folders["compliant"], broken)
    (broken / "summary.json").write_text("{not json")
    with pytest.raises(ResultsError, match="summary.json"):
        load_results(broken)


def test_load_any_label_syntax(solved_folders):
    results = load_any(f"mine={solved_folders['rigid']}")
    assert results.label == "mine"
    assert results.summary["formulation"] == "rigid"


def test_load_reference_moco_solution(shared_dir):
    moco = load_reference(shared_dir / "reference" / MOCO, label="MocoInverse")
    assert moco.kind == "moco"
    assert moco.label == "MocoInverse"
    assert len(moco.muscles) == 80
    assert sum(m.endswith("_r") for m in moco.muscles) == 40
    activations = moco.table("activations").to_numpy()
    assert activations.min() >= 0.0 and activations.max() <= 1.0
    assert list(moco.table("excitations").columns) == moco.muscles
    assert moco.table("tendon_forces_N") is None  # rigid tendons: no tendon-force state
    assert moco.converged is True
    assert moco.summary["iterations"] > 0


def test_load_reference_static_optimization(shared_dir):
    so = load_reference(shared_dir / "reference" / SO, label="SO")
    moco = load_reference(shared_dir / "reference" / MOCO)
    assert so.kind == "static_optimization"
    assert sorted(so.muscles) == sorted(moco.muscles)  # residuals, reserves, arms dropped
    assert so.table("activations").to_numpy().max() <= 1.0


# ---------------------------------------------------------------------------------- ordering


def test_muscle_panels_anatomical_order_and_sides():
    names = [
        "tibant_l",
        "soleus_r",
        "vasmed_r",
        "glmax1_r",
        "tibant_r",
        "zzz_r",
        "psoas_r",
        "soleus_l",
        "bflh_r",
    ]
    panels = muscle_panels(names)
    assert [base for base, _ in panels] == [
        "glmax1",
        "psoas",
        "bflh",
        "vasmed",
        "soleus",
        "tibant",
        "zzz",
    ]
    assert dict(panels)["soleus"] == ["soleus_r", "soleus_l"]
    assert dict(panels)["tibant"] == ["tibant_r", "tibant_l"]
    # the order does not depend on the input order
    assert muscle_panels(reversed(names)) == panels


def _two_sided(label: str, scale: float) -> LoadedResults:
    time = pd.Index(np.linspace(0.5, 1.5, 21), name="time")
    data = {
        name: scale * (0.2 + 0.1 * np.sin(np.linspace(0, 6, 21) + k))
        for k, name in enumerate(["soleus_r", "soleus_l", "gasmed_r", "gasmed_l"])
    }
    return LoadedResults(
        label=label,
        tables={"activations": pd.DataFrame(data, index=time)},
        summary={"trial": "two_sides", "kind": "moco"},
        kind="moco",
    )


def test_left_and_right_share_a_panel(tmp_path):
    pages = make_report(_two_sided("A", 1.0), [_two_sided("B", 0.5)])
    assert pages.titles == [
        page_title("summary", "two_sides"),
        page_title("activations", "two_sides"),
    ]
    (activation_page,) = pages.of_kind("activations")
    axes = activation_page.figure.axes
    assert [ax.get_title(loc="left").split()[0] for ax in axes] == ["gasmed", "soleus"]
    for ax in axes:
        lines = ax.get_lines()
        assert len(lines) == 4  # 2 results x 2 sides
        assert [line.get_linestyle() for line in lines] == ["-", "--", "-", "--"]


# ---------------------------------------------------------------------------------- report


def test_page_count_and_suptitles(report):
    pages, primary, _ = report
    n_panels = len(muscle_panels(primary.muscles))
    counts = expected_pages(len(primary.muscles), n_panels, len(primary.coordinates))
    assert pdf_page_count(pages.pdf) == sum(counts.values()) == len(pages)
    expected_titles = []
    for kind, n in counts.items():
        expected_titles += [page_title(kind, TRIAL, i, n) for i in range(1, n + 1)]
    assert pages.titles == expected_titles
    assert pages.titles[:2] == ["Summary: synthetic_gait", "Muscle activations: synthetic_gait"]
    for page in pages:
        assert page.figure.get_suptitle() == page.title


def test_each_activation_panel_has_one_line_per_result(report):
    pages, primary, rigid = report
    activation_pages = pages.of_kind("activations")
    axes = [ax for page in activation_pages for ax in page.figure.axes]
    assert len(axes) == len(muscle_panels(primary.muscles))
    for ax in axes:
        assert len(ax.get_lines()) == 2, ax.get_title(loc="left")
        assert ax.get_ylabel() in ("activation (–)", "")
    # the legend names both results
    legend_texts = [t.get_text() for t in activation_pages[0].figure.legends[0].get_texts()]
    assert legend_texts == [primary.label, rigid.label]
    # the lines are the activations as read
    first = axes[0]
    base = first.get_title(loc="left").split()[0]
    name = next(m for m in primary.muscles if m.startswith(base))
    np.testing.assert_allclose(
        first.get_lines()[0].get_ydata(), primary.table("activations")[name].to_numpy()
    )


def test_other_pages_have_units_and_lines(report):
    pages, primary, _ = report
    (tendon,) = pages.of_kind("tendon_forces")
    assert all(ax.get_ylabel() in ("tendon force (N)", "") for ax in tendon.figure.axes)
    assert all(len(ax.get_lines()) == 2 for ax in tendon.figure.axes)
    (reserves,) = pages.of_kind("reserves")
    assert [ax.get_title(loc="left") for ax in reserves.figure.axes] == primary.coordinates
    assert all(ax.get_ylabel() == "reserve torque (N m)" for ax in reserves.figure.axes)
    (moments,) = pages.of_kind("moments")
    for ax in moments.figure.axes:
        assert ax.get_ylabel() == "moment (N m)"
        # zero line + inverse dynamics + (muscles + reserve, muscles, reserve) per result
        assert len(ax.get_lines()) == 2 + 3 * 2
    (fibers,) = pages.of_kind("fiber_lengths")
    curve_axes, range_axes = fibers.figure.axes
    assert "fiber length" in range_axes.get_xlabel()
    assert [t.get_text() for t in range_axes.get_yticklabels()] == [
        name for _, names in muscle_panels(primary.muscles) for name in names
    ]


def test_png_files_are_images(report):
    from PIL import Image

    pages, _, _ = report
    assert len(pages.pngs) == len(pages)
    for path in pages.pngs:
        assert path.is_file() and path.stat().st_size > 10_000
        with Image.open(path) as image:
            assert image.format == "PNG"
            width, height = (round(size * PNG_DPI) for size in PAGE_SIZE_IN)
            assert image.size == (width, height)
    assert pages.pngs[0].name == "page01_summary.png"


def test_smaller_grid_gives_more_pages(report, tmp_path):
    _, primary, rigid = report
    grid = (2, 2)
    pages = make_report(primary, [rigid], output_pdf=tmp_path / "r.pdf", grid=grid)
    n_panels = len(muscle_panels(primary.muscles))
    counts = expected_pages(len(primary.muscles), n_panels, len(primary.coordinates), grid)
    assert counts["activations"] == 3
    assert pdf_page_count(tmp_path / "r.pdf") == sum(counts.values())
    titles = [p.title for p in pages.of_kind("activations")]
    assert titles == [f"Muscle activations: {TRIAL} (page {i} of 3)" for i in (1, 2, 3)]
    assert sum(len(p.figure.axes) for p in pages.of_kind("activations")) == n_panels


def test_percent_of_trial(report):
    _, primary, rigid = report
    pages = make_report(primary, [rigid], percent_of_trial=True)
    ax = pages.of_kind("activations")[0].figure.axes[0]
    x = ax.get_lines()[0].get_xdata()
    assert x[0] == pytest.approx(0.0) and x[-1] == pytest.approx(100.0)
    assert "%" in pages.of_kind("activations")[0].figure.axes[-1].get_xlabel()


def test_not_converged_is_loud(solved_folders, tmp_path):
    folder = tmp_path / "failed"
    shutil.copytree(solved_folders["rigid"], folder)
    summary = json.loads((folder / "summary.json").read_text())
    summary.update(converged=False, status="Maximum_Iterations_Exceeded", iterations=3)
    (folder / "summary.json").write_text(json.dumps(summary))
    pages = make_report(load_results(solved_folders["compliant"]), [folder])
    summary_figure = pages[0].figure
    texts = [t.get_text() for ax in summary_figure.axes for t in ax.texts]
    assert any("NOT CONVERGED" in t and "Maximum_Iterations_Exceeded" in t for t in texts)
    legend = [t.get_text() for t in pages.of_kind("activations")[0].figure.legends[0].get_texts()]
    assert "failed (rigid) (NOT CONVERGED)" in legend


def test_report_command_defaults(solved_folders, tmp_path):
    folder = tmp_path / "copy"
    shutil.copytree(solved_folders["compliant"], folder)
    pages = report_command(folder, [f"rigid={solved_folders['rigid']}"], None)
    assert pages.pdf == folder / "report.pdf" and pages.pdf.stat().st_size > 0
    assert pages.png_dir == folder / "report_png"
    assert len(list(pages.png_dir.glob("*.png"))) == len(pages)
    # a results folder with a report in it still reads as results
    assert load_results(folder).muscles == load_results(solved_folders["compliant"]).muscles
    with pytest.raises(FileNotFoundError, match="missing_folder"):
        report_command(tmp_path / "missing_folder", [], None)


def test_report_command_replaces_nothing_of_the_users(solved_folders, tmp_path):
    results = solved_folders["rigid"]
    mine = tmp_path / "mine.pdf"
    mine.write_text("the user's own PDF")
    with pytest.raises(FileExistsError, match="already exists; nothing was overwritten"):
        report_command(results, [], mine)
    assert mine.read_text() == "the user's own PDF"
    (tmp_path / "folder.pdf").mkdir()
    with pytest.raises(ValueError, match="is a folder"):
        report_command(results, [], tmp_path / "folder.pdf")
    (tmp_path / "a_file").write_text("x")
    with pytest.raises(ValueError, match="is a file"):
        report_command(results, [], tmp_path / "a_file" / "r.pdf")
    (tmp_path / "elsewhere").mkdir()
    (tmp_path / "linked_png").symlink_to(tmp_path / "elsewhere")
    with pytest.raises(ValueError, match="PNG folder .* is a symbolic link"):
        report_command(results, [], tmp_path / "linked.pdf")
    assert not (tmp_path / "linked.pdf").exists() and not list((tmp_path / "elsewhere").iterdir())
    (tmp_path / "theirs_png").mkdir()
    (tmp_path / "theirs_png" / "holiday.png").write_text("x")
    with pytest.raises(ValueError, match="holds other files .holiday.png"):
        report_command(results, [], tmp_path / "theirs.pdf")
    # --overwrite replaces the named PDF; pages of an earlier, longer report are removed
    stale = tmp_path / "mine_png" / "page99_activations.png"
    stale.parent.mkdir()
    stale.write_text("an old page")
    figures = report_command(results, [], mine, overwrite=True)
    assert mine.read_bytes().startswith(b"%PDF") and not stale.exists()
    assert sorted(p.name for p in stale.parent.iterdir()) == sorted(
        p.name for p in figures.pngs
    )


def test_an_interrupted_report_leaves_the_old_pages_whole(solved_folders, tmp_path, monkeypatch):
    """Ctrl-C while the pages are drawn: the PNG folder keeps the old report's pages, none of
    the new ones, and no staging folder is left behind."""
    import matplotlib.figure

    folder = tmp_path / "copy"
    shutil.copytree(solved_folders["rigid"], folder)
    first = report_command(folder, [], None)
    before = {p.name: p.read_bytes() for p in first.pngs}
    real_savefig = matplotlib.figure.Figure.savefig
    drawn = []

    def interrupted(self, target, *args, **kwargs):
        if str(target).endswith(".png") and drawn:
            raise KeyboardInterrupt  # after the first new page
        drawn.append(target)
        return real_savefig(self, target, *args, **kwargs)

    monkeypatch.setattr(matplotlib.figure.Figure, "savefig", interrupted)
    monkeypatch.setattr("muscle_redundancy.report.may_fork_a_helper", lambda: False)
    with pytest.raises(KeyboardInterrupt):
        report_command(folder, [f"compliant={solved_folders['compliant']}"], None)
    assert drawn  # a new page had been drawn
    after = {p.name: p.read_bytes() for p in (folder / "report_png").iterdir()}
    assert after == before
    assert sorted(p.name for p in folder.iterdir() if p.name.startswith(".")) == []


def test_moco_overlay_on_its_own_muscles(shared_dir, tmp_path):
    moco = load_reference(shared_dir / "reference" / MOCO, label="MocoInverse")
    so = load_reference(shared_dir / "reference" / SO, label="Static optimization")
    pages = make_report(moco, [so], png_dir=tmp_path)
    n_panels = len(muscle_panels(moco.muscles))
    assert n_panels == 40
    activation_pages = pages.of_kind("activations")
    assert len(activation_pages) == math.ceil(n_panels / (GRID[0] * GRID[1]))
    for page in activation_pages:
        for ax in page.figure.axes:
            assert len(ax.get_lines()) == 4  # 2 results x right/left
    # a reference has no reserves, moments or fiber lengths: only these pages
    assert {p.kind for p in pages} == {"summary", "activations"}


def test_different_input_data_is_noted(report):
    _, primary, rigid = report
    shifted = LoadedResults(
        label="other data",
        tables={**rigid.tables, "moments_id_Nm": rigid.table("moments_id_Nm") + 5.0},
        summary=dict(rigid.summary),
    )
    assert make_report(primary, [rigid]).notes == []
    notes = make_report(primary, [shifted]).notes
    assert any("other data" in n and "not solved from the same data" in n for n in notes)


def test_a_static_optimizations_objective_is_said_to_be_a_sum_over_frames(report):
    _, primary, rigid = report
    so = LoadedResults(
        label="SO",
        tables=dict(rigid.tables),
        summary={**rigid.summary, "formulation": "static-optimization", "objective": 1126.0},
    )
    page = make_report(primary, [so]).of_kind("summary")[0]
    tables = page.figure.axes[0].tables
    cells = [cell.get_text().get_text() for t in tables for cell in t.get_celld().values()]
    assert "1126 (sum over frames)" in cells and "objective (∫ cost dt)" in cells  # written
    assert f"{primary.summary['objective']:.4g}" in cells  # before the objective was integrated
    integrated = LoadedResults(label="SO", tables=dict(rigid.tables), summary={
        **rigid.summary, "formulation": "static-optimization", "objective": 1.474,
        "objective_sum_over_frames": 88.77})
    page = make_report(primary, [integrated]).of_kind("summary")[0]
    cells = [cell.get_text().get_text() for t in page.figure.axes[0].tables
             for cell in t.get_celld().values()]
    assert "1.474 (over the frames' times)" in cells


def test_the_same_moments_on_a_coarse_and_a_fine_grid_are_the_same_data():
    """A mesh's 10 ms points and 1 ms data of the same moments: compared at the coarse times,
    not both interpolated onto a third grid (which cut the peaks and said 'not the same
    data' of two solves of the same files)."""
    from muscle_redundancy.report import _input_mismatch

    def moments(times):
        values = 100.0 * np.sin(2 * np.pi * 5 * times)  # a sharp moment: 1e5 N m / s^2
        return LoadedResults(
            label=f"{len(times)} samples",
            tables={"moments_id_Nm": pd.DataFrame({"hip_flexion_r": values}, index=times)},
            summary={},
        )

    fine = moments(np.linspace(0.0, 1.0, 1001))
    coarse = moments(np.sort(np.r_[np.linspace(0.0, 1.0, 101), np.linspace(0.003, 0.993, 100)]))
    assert _input_mismatch(fine, coarse) is None and _input_mismatch(coarse, fine) is None
    shifted = moments(np.linspace(0.0, 1.0, 101))
    shifted.tables["moments_id_Nm"] += 1.0
    assert "differ by up to 1 N m" in _input_mismatch(fine, shifted)


def test_pngs_drawn_beside_the_pdf_equal_those_drawn_here(solved_folders, tmp_path, monkeypatch):
    """A forked child draws the PNGs while this process draws the PDF (two CPUs), or this
    process draws both; a child that does not finish costs a warning, never a page."""
    from PIL import Image

    import muscle_redundancy.report as report_module

    primary = load_results(solved_folders["compliant"])

    def pixels(folder):
        return {p.name: np.asarray(Image.open(p)) for p in sorted(folder.glob("*.png"))}

    monkeypatch.setattr(report_module, "may_fork_a_helper", lambda: True)
    beside = make_report(primary, output_pdf=tmp_path / "a.pdf", png_dir=tmp_path / "a")
    monkeypatch.setattr(report_module, "may_fork_a_helper", lambda: False)
    here = make_report(primary, output_pdf=tmp_path / "b.pdf", png_dir=tmp_path / "b")
    a, b = pixels(tmp_path / "a"), pixels(tmp_path / "b")
    assert list(a) == list(b) == [p.name for p in beside.pngs] and len(a) == len(here)
    for name in a:
        assert np.array_equal(a[name], b[name]), name
    assert pdf_page_count(tmp_path / "a.pdf") == pdf_page_count(tmp_path / "b.pdf") == len(here)
    # the figures are laid out again when drawn later (the PDF reused the PNGs' layout)
    from matplotlib.layout_engine import ConstrainedLayoutEngine

    assert all(isinstance(page.figure.get_layout_engine(), ConstrainedLayoutEngine)
               for page in here)

    monkeypatch.setattr(report_module, "may_fork_a_helper", lambda: True)
    monkeypatch.setattr(report_module, "beside_forked_child",
                        lambda child, own, timeout: own() or "it was killed")
    with pytest.warns(RuntimeWarning, match="helper process did not work .it was killed"):
        again = make_report(primary, output_pdf=tmp_path / "c.pdf", png_dir=tmp_path / "c")
    assert pixels(tmp_path / "c").keys() == a.keys() and again.pdf == tmp_path / "c.pdf"


def test_the_summary_names_each_results_folder(report):
    pages, _, _ = report
    (table,) = pages[0].figure.axes[0].tables
    texts = {cell.get_text().get_text() for cell in table.get_celld().values()}
    assert {"results: compliant", "results: rigid"} <= texts  # not "results" twice


def test_mrs_inspect_a_results_folder(solved_folders, tmp_path):
    from typer.testing import CliRunner

    from muscle_redundancy.cli import app

    runner = CliRunner()
    folder = solved_folders["compliant"]
    peaks = load_results(folder).tables["activations"].max().sort_values(ascending=False)
    result = runner.invoke(app, ["inspect", str(folder)])
    flat = " ".join(result.output.split())
    assert result.exit_code == 0, result.output
    assert "converged (Solve_Succeeded)" in flat and "NOT CONVERGED" not in flat
    assert f"{len(peaks)} muscles" in flat and "F3" in flat
    assert f"{peaks.index[0]} {peaks.iloc[0]:.3f}" in " ".join(flat.replace("│", " ").split())
    shown = [m for m in peaks.index if m in result.output]
    assert len(shown) == min(10, len(peaks))
    everything = runner.invoke(app, ["inspect", str(folder), "--all"])
    assert all(m in everything.output for m in peaks.index)

    failed = tmp_path / "failed"
    shutil.copytree(folder, failed)
    summary = json.loads((failed / "summary.json").read_text())
    summary.update(converged=False, status="Maximum_Iterations_Exceeded",
                   solution_notes=["2 muscle(s) are active while their tendons carry nothing"])
    (failed / "summary.json").write_text(json.dumps(summary))
    result = runner.invoke(app, ["inspect", str(failed)])
    assert result.exit_code == 0 and "NOT CONVERGED" in result.output
    assert "not a solution" in " ".join(result.output.split())
    assert "note: 2 muscle(s) are active" in " ".join(result.output.split())

    for written, says in (({"objective_sum_over_frames": 88.8}, "(over the frames' times)"),
                          ({}, "(sum over frames)")):  # a static optimization, new and old
        so = tmp_path / f"so{len(written)}"
        shutil.copytree(folder, so)
        summary = json.loads((so / "summary.json").read_text())
        summary.update(formulation="static-optimization", objective=1.47, **written)
        (so / "summary.json").write_text(json.dumps(summary))
        result = runner.invoke(app, ["inspect", str(so)])
        assert f"objective 1.47 {says}" in " ".join(result.output.split())

    (tmp_path / "empty").mkdir()
    result = runner.invoke(app, ["inspect", str(tmp_path / "empty")])
    flat = " ".join(result.output.split())
    assert result.exit_code == 2 and "is not a muscle_redundancy results folder" in flat
    assert "an .osim model" in flat


def test_mrs_inspect_lists_the_ten_most_active_muscles_unless_all(tmp_path):
    """Twelve muscles: the ten with the highest peaks, the two others only with --all."""
    from typer.testing import CliRunner

    from muscle_redundancy.cli import app
    from muscle_redundancy.io.storage import write_storage

    folder = tmp_path / "twelve"
    folder.mkdir()
    time = np.linspace(0.0, 1.0, 11)
    peaks = {f"muscle{i:02d}_r": 0.05 + 0.07 * i for i in range(12)}
    write_storage(folder / "activations.sto", time,
                  {name: peak * np.sin(np.pi * time) for name, peak in peaks.items()})
    (folder / "summary.json").write_text(json.dumps({"converged": True, "iterations": 3}))
    runner = CliRunner()
    shown = runner.invoke(app, ["inspect", str(folder)])
    assert shown.exit_code == 0, shown.output
    lowest = ["muscle00_r", "muscle01_r"]
    assert all(name in shown.output for name in peaks if name not in lowest)
    assert not any(name in shown.output for name in lowest)
    assert "2 more (use --all)" in shown.output
    everything = runner.invoke(app, ["inspect", str(folder), "--all"])
    assert all(name in everything.output for name in peaks)
    assert "more (use --all)" not in everything.output


def test_the_solves_notes_padding_and_marked_muscles_reach_the_report(report):
    """The notes kept in summary.json (input_notes, solution_notes) never reached the report,
    nor the padding the window actually got; muscles whose activation only cancels a negative
    passive force were not marked; gait2392's piriformis ('peri') was sorted as an ankle
    muscle; a MocoInverse objective stood beside ours as if comparable."""
    from muscle_redundancy.report import anatomical_key, muscle_group

    _, primary, rigid = report
    muscle = primary.muscles[0]
    noted = LoadedResults(label=primary.label, tables=dict(primary.tables), summary={
        **primary.summary,
        "input_notes": ["model file 'm.osim' gives activation time constants of 10 / 40 ms"],
        "solution_notes": ["the reserve torque of 'hip' reaches 12 N m at 0.5 s"],
        "passive_force_cancelling_muscles": {muscle: 0.9},
        "padding_added_samples": [0, 5], "padding_asked_samples": 5})
    pages = make_report(noted, [rigid])
    (notes_page,) = pages.of_kind("notes")
    text = " ".join(t.get_text() for t in notes_page.figure.axes[0].texts)
    assert "compliant (F3): model file 'm.osim' gives activation time constants" in text
    # the same note of two sets is said once, with both labels; many notes take more pages
    twice = LoadedResults(label="again", tables=dict(primary.tables), summary=noted.summary)
    assert any(n.startswith("compliant (F3), again: model file 'm.osim'") for n in
               make_report(noted, [twice]).of_kind("notes")[0].figure.axes[0].texts[0]
               .get_text().replace("• ", "\n").split("\n"))
    many = LoadedResults(label=primary.label, tables=dict(primary.tables), summary={
        **primary.summary, "input_notes": [f"note {k} " + "x" * 200 for k in range(70)]})
    notes_pages = make_report(many).of_kind("notes")
    assert len(notes_pages) > 1 and notes_pages[-1].title.endswith(f"of {len(notes_pages)})")
    said = " ".join(t.get_text() for p in notes_pages for t in p.figure.axes[0].texts)
    assert all(f"note {k} " in said for k in range(70))  # none lost
    assert "reserve torque of 'hip' reaches 12 N m" in text
    summary = pages.of_kind("summary")[0].figure.axes[0]
    assert any("2 notes on the inputs" in t.get_text() for t in summary.texts)
    cells = [c.get_text().get_text() for t in summary.tables for c in t.get_celld().values()]
    assert "0 / 5 (data end)" in cells and "mesh intervals" in cells
    base = muscle_panels([muscle])[0][0]
    titles = [ax.get_title(loc="left") for p in pages.of_kind("activations")
              for ax in p.figure.axes]
    assert any(title.startswith(f"{base}*") for title in titles)
    assert make_report(primary, [rigid]).of_kind("notes") == []  # nothing to say: no page
    assert muscle_group("peri_r") == "hip" and muscle_group("per_brev_r") == "ankle"
    assert anatomical_key("peri_r")[0] == 0


def test_a_peers_objective_is_said_not_to_be_comparable(report, shared_dir):
    _, primary, _ = report
    moco = load_reference(shared_dir / "reference" / MOCO, label="MocoInverse")
    assert moco.summary.get("objective") is not None  # from its summary .json
    notes = make_report(primary, [moco]).notes
    assert any("MocoInverse is MocoInverse's solution of its own problem" in n
               and "compliant (F3) muscle_redundancy's: their objectives are not comparable"
               in n for n in notes)
    # a peer as the primary set: our own results are not called a peer's
    reverse = make_report(moco, [primary]).notes
    assert any("compliant (F3) is muscle_redundancy's solution" in n for n in reverse)


def test_the_fiber_pages_draw_the_bounds_used_and_the_passive_curves_dip(report):
    from muscle_redundancy.physics.curves import CurveSet

    pages, primary, _ = report
    bounds = primary.summary["settings"]["fiber_length_bounds"]
    page = pages.of_kind("fiber_lengths")[0].figure
    top, bottom = page.axes[:2]
    dashed = {round(float(line.get_xdata()[0]), 6) for line in bottom.get_lines()
              if line.get_linestyle() == "--"}
    assert {round(bounds["lower"], 6), round(bounds["upper"], 6)} <= dashed
    if CurveSet.named(primary.summary["settings"]["curve_set"]).passive_force_length(0.5) < 0:
        assert top.get_ylim()[0] < 0  # the paper's passive curve below zero is shown


def test_sets_of_other_time_ranges_are_noted():
    """A user test: results of 0.8-1.3 s against references of 0.6-1.9 s with --percent were
    drawn as if they lined up (each scaled to its own range), and references of another trial
    (no time in common) drew without a word."""
    def shifted(label, start, end):
        result = _two_sided(label, 1.0)
        table = result.tables["activations"]
        table.index = pd.Index(np.linspace(start, end, len(table)), name="time")
        return result

    ours = shifted("ours", 0.8, 1.3)
    assert make_report(ours, [shifted("same", 0.81, 1.29)], percent_of_trial=True).notes == []
    (apart,) = make_report(ours, [shifted("Moco", 0.6, 1.9)], percent_of_trial=True).notes
    assert apart.startswith("Moco covers 0.6-1.9 s, ours 0.8-1.3 s: with the time in %")
    (part,) = make_report(ours, [shifted("Moco", 0.6, 1.9)]).notes
    assert part.endswith("they compare within 0.8-1.3 s only")
    (none,) = make_report(ours, [shifted("other", 2.9, 3.4)]).notes
    assert "other covers 2.9-3.4 s, ours 0.8-1.3 s: no time in common" in none
