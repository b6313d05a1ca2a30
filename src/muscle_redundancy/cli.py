"""The ``mrs`` command line."""

from __future__ import annotations

from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

app = typer.Typer(
    help="Muscle redundancy solver (De Groote et al. 2016): muscle excitations, activations and "
    "forces from OpenSim models and motions, by direct collocation.",
    no_args_is_help=True,
    add_completion=False,
)
console = Console()


@app.callback()
def _main() -> None:
    """Muscle redundancy solver."""


@app.command()
def demo(
    output: Path = typer.Option(Path("mrs-demo"), "--output", "-o", help="folder for the results"),
    formulation: str = typer.Option("F3", help="F1, F2, F3, F4 or rigid"),
    transcription: str = typer.Option("radau", help="radau or trapezoidal"),
    initial_guess: str = typer.Option("static-optimization", help="static-optimization or arbitrary"),
    overwrite: bool = typer.Option(False, "--overwrite", help="replace an existing output folder"),
) -> None:
    """Solve the built-in synthetic walking example (3 DOFs, 9 muscles) with a known answer."""
    from .examples.demo import run_demo
    from .problem.settings import Settings
    from .solving.solution import SolverDidNotConverge

    if output.exists() and not overwrite:
        console.print(f"[red]error:[/red] output folder {output} already exists; choose another "
                      "with --output or pass --overwrite")
        raise typer.Exit(2)
    try:
        settings = Settings(formulation=formulation, transcription=transcription,
                            initial_guess=initial_guess)
    except ValueError as error:
        console.print(f"[red]error:[/red] {error}")
        raise typer.Exit(2) from None
    with console.status("solving the built-in example..."):
        try:
            report = run_demo(output, settings, overwrite=overwrite)
        except SolverDidNotConverge as error:
            console.print(f"[bold red]NOT CONVERGED:[/bold red] {error}")
            raise typer.Exit(1) from None
    s = report.solution
    console.print(f"[green]converged[/green] ({s.status}) in {s.iterations} iterations, "
                  f"objective {s.objective:.5g}, solve {s.wall_time_s:.2f} s, "
                  f"build {s.build_time_s:.2f} s")
    console.print(f"joint moments matched: RMS error of muscles alone {report.rms_moment_error_Nm:.3g} N m, "
                  f"largest reserve {report.max_reserve_Nm:.3f} N m")
    table = Table(title="tendon force vs the simulated ground truth")
    table.add_column("muscle")
    table.add_column("correlation", justify="right")
    table.add_column("RMS difference (N)", justify="right")
    for name, r in report.tendon_force_correlation.items():
        table.add_row(name, f"{r:.3f}", f"{report.rms_tendon_force_difference_N[name]:.1f}")
    console.print(table)
    console.print(f"results and figure written to [bold]{report.folder}[/bold]")


def main() -> None:  # pragma: no cover
    app()


if __name__ == "__main__":  # pragma: no cover
    main()
