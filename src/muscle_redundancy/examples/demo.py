"""The built-in example solved end to end: what ``mrs demo`` does."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..problem.settings import Settings
from ..solving.solution import Solution
from ..solving.solve import solve
from .synthetic import SyntheticExample, make_example


@dataclass
class DemoReport:
    solution: Solution
    example: SyntheticExample
    rms_moment_error_Nm: float
    max_reserve_Nm: float
    tendon_force_correlation: dict[str, float]
    rms_tendon_force_difference_N: dict[str, float]
    folder: Path | None


def run_demo(folder=None, settings: Settings | None = None, overwrite: bool = False) -> DemoReport:
    """Solve the synthetic example; write results (and a figure) into ``folder`` if given."""
    example = make_example()
    solution = solve(example.trial, settings or Settings())
    times = solution.time_s
    true_force = np.column_stack(
        [
            np.interp(times, example.trial.time_s, example.tendon_forces_N[:, i])
            for i in range(len(example.trial.muscles))
        ]
    )
    found = solution.tendon_forces_N.to_numpy()
    error = solution.moments_id_Nm - solution.muscle_moments_Nm
    correlation, rms = {}, {}
    for i, name in enumerate(example.trial.muscle_names):
        correlation[name] = float(np.corrcoef(true_force[:, i], found[:, i])[0, 1])
        rms[name] = float(np.sqrt(np.mean((true_force[:, i] - found[:, i]) ** 2)))
    report = DemoReport(
        solution=solution,
        example=example,
        rms_moment_error_Nm=float(np.sqrt(np.mean(error.to_numpy() ** 2))),
        max_reserve_Nm=solution.max_reserve_torque_Nm,
        tendon_force_correlation=correlation,
        rms_tendon_force_difference_N=rms,
        folder=None,
    )
    if folder is not None:
        folder = solution.write(folder, overwrite=overwrite)
        _write_figure(report, folder / "demo.png")
        report.folder = folder
    return report


def _write_figure(report: DemoReport, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    solution, example = report.solution, report.example
    names = list(example.trial.muscle_names)
    fig, axes = plt.subplots(3, 3, figsize=(11, 8), sharex=True, constrained_layout=True)
    for ax, (i, name) in zip(axes.ravel(), enumerate(names), strict=True):
        ax.plot(
            example.trial.time_s,
            example.tendon_forces_N[:, i],
            color="0.6",
            lw=2,
            label="simulated (known excitation)",
        )
        ax.plot(
            solution.time_s, solution.tendon_forces_N[name], color="C0", label="solved (min effort)"
        )
        ax.set_title(name)
        ax.set_ylabel("tendon force (N)")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(
        f"Built-in example, {solution.formulation} {solution.transcription}: RMS moment error "
        f"{report.rms_moment_error_Nm:.2g} N m, max reserve {report.max_reserve_Nm:.2f} N m"
    )
    fig.savefig(path, dpi=110)
    plt.close(fig)
