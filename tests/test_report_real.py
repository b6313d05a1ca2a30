"""Reports on real trials (issue: figures a researcher would put in a paper).

gait2392_walking solved by dynamic optimization (F3) and by static optimization, overlaid;
rajagopal_walking_3d (rigid tendons, both legs) with the MocoInverse reference overlaid.
Checked: the PDF's page count, each page's title and the curves on the activation pages.
"""

from __future__ import annotations

import math
import warnings

import pytest

from muscle_redundancy.io.results import load_reference, load_results
from muscle_redundancy.report import GRID, make_report, muscle_panels, page_title
from muscle_redundancy.workflow import solve_config
from test_report import expected_pages, pdf_page_count

pytestmark = pytest.mark.slow

GAIT2392_COORDINATES = [
    "hip_flexion_r",
    "hip_adduction_r",
    "hip_rotation_r",
    "knee_angle_r",
    "ankle_angle_r",
]


def _check_pages(pages, primary, n_results, trial_name):
    n_panels = len(muscle_panels(primary.muscles))
    # a notes page after the summary: the comparison's notes and the solves' (summary.json)
    noted = bool(pages.notes) or bool(primary.summary.get("input_notes")
                                      or primary.summary.get("solution_notes"))
    assert noted  # these real trials have something to say
    counts = expected_pages(len(primary.muscles), n_panels, len(primary.coordinates),
                            notes=noted)
    assert pdf_page_count(pages.pdf) == sum(counts.values()) == len(pages)
    expected = [
        page_title(kind, trial_name, i, n) for kind, n in counts.items() for i in range(1, n + 1)
    ]
    assert pages.titles == expected
    activation_axes = [ax for page in pages.of_kind("activations") for ax in page.figure.axes]
    assert len(activation_axes) == n_panels
    return activation_axes


def test_gait2392_dynamic_and_static_optimization(shared_dir, tmp_path):
    d = shared_dir / "data" / "gait2392_walking"
    config = {
        "name": "gait2392_walking",
        "model": str(d / "subject1.osim"),
        "motion": str(d / "Walking_IK.mot"),
        "moments": str(d / "Walking_ID.sto"),
        "muscle_analysis": str(d / "muscle_analysis"),
        "coordinates": GAIT2392_COORDINATES,
        "window_s": [0.516, 1.95],
        "settings": {
            "transcription": "trapezoidal",
            "mesh_intervals": 60,
            "fiber_length_bounds": {"lower": 0.2, "upper": 1.8},
        },
    }
    from muscle_redundancy.io.config import TrialConfig

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dynamic = solve_config(TrialConfig.from_dict(config), output=tmp_path / "dynamic")
        static = solve_config(
            TrialConfig.from_dict(config), output=tmp_path / "static", static_optimization=True
        )
    assert dynamic.converged and static.converged
    primary = load_results(tmp_path / "dynamic", label="dynamic (F3)")
    other = load_results(tmp_path / "static", label="static optimization")
    pages = make_report(
        primary, [other], output_pdf=tmp_path / "report.pdf", png_dir=tmp_path / "png"
    )
    assert len(primary.muscles) == 43
    axes = _check_pages(pages, primary, 2, "gait2392_walking")
    assert math.ceil(43 / (GRID[0] * GRID[1])) == len(pages.of_kind("activations"))
    for ax in axes:
        assert len(ax.get_lines()) == 2, ax.get_title(loc="left")
    legend = [t.get_text() for t in pages.of_kind("activations")[0].figure.legends[0].get_texts()]
    assert legend == ["dynamic (F3)", "static optimization"]
    assert len(list((tmp_path / "png").glob("*.png"))) == len(pages)


def test_rajagopal_with_the_mocoinverse_reference(shared_dir, tmp_path, opensim_required):
    d = shared_dir / "data" / "rajagopal_walking_3d"
    coordinates = [
        f"{c}_{s}"
        for s in "rl"
        for c in ("hip_flexion", "hip_adduction", "hip_rotation", "knee_angle", "ankle_angle")
    ]
    from muscle_redundancy.io.config import TrialConfig

    config = TrialConfig.from_dict(
        {
            "name": "rajagopal_walk3d",
            "model": str(d / "subject_walk_scaled.osim"),
            "motion": str(d / "coordinates_assembled.sto"),
            "moments": str(d / "id_walk.sto"),
            "function_based_paths": str(d / "subject_walk_scaled_FunctionBasedPathSet.xml"),
            "coordinates": coordinates,
            "window_s": [0.48, 1.61],
            "filter": {"enabled": False},
            "settings": {
                "formulation": "rigid",
                "transcription": "trapezoidal",
                "curve_set": "opensim",
                "ignore_passive_fiber_force": True,
                "active_force_width_scale": 1.5,
                "mesh_interval_s": 0.02,
                "padding_samples": 0,
                "reserve_scale_Nm": 1.0,
                "reserve_weight": 1.0,
                "reserve_control_limit": 1000.0,
            },
        }
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        solution = solve_config(config, output=tmp_path / "rigid")
    assert solution.converged
    primary = load_results(tmp_path / "rigid", label="ours (rigid)")
    moco = load_reference(
        shared_dir / "reference" / "mocoinverse" / "walk3d_rigid_fbp_mesh0.02_solution.sto",
        label="MocoInverse",
    )
    pages = make_report(
        primary, [moco], output_pdf=tmp_path / "report.pdf", png_dir=tmp_path / "png"
    )
    assert len(primary.muscles) == 80
    axes = _check_pages(pages, primary, 2, "rajagopal_walk3d")
    # left and right legs share a panel: 2 results x 2 sides
    assert len(axes) == 40
    for ax in axes:
        assert len(ax.get_lines()) == 4, ax.get_title(loc="left")
