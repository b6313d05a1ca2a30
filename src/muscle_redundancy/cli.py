"""The ``mrs`` command line: ``demo``, ``solve CONFIG.toml``, ``inspect FILE``."""

# typer declares options as parameter defaults:
# ruff: noqa: B008

from __future__ import annotations

import contextlib
import math
from pathlib import Path

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

from .status_spinner import spinner

app = typer.Typer(
    help="Muscle redundancy solver (De Groote et al. 2016): muscle excitations, activations and "
    "forces from OpenSim models and motions, by direct collocation.",
    no_args_is_help=True,
    add_completion=False,
)
console = Console()


def _print_version(asked: bool) -> None:
    if asked:
        from . import __version__

        console.print(f"muscle-redundancy {__version__}")
        raise typer.Exit(0)


@app.callback()
def _main(
    version: bool = typer.Option(
        False,
        "--version",
        metavar="",
        is_eager=True,
        callback=_print_version,
        help="print the version and exit",
    ),
) -> None:
    """Muscle redundancy solver."""


@app.command()
def demo(
    output: Path = typer.Option(Path("mrs-demo"), "--output", "-o", help="folder for the results"),
    formulation: str = typer.Option("F3", help="F1, F2, F3, F4 or rigid"),
    transcription: str = typer.Option("radau", help="radau or trapezoidal"),
    initial_guess: str = typer.Option(
        "static-optimization", help="static-optimization or arbitrary"
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", metavar="", help="replace an existing output folder"
    ),
) -> None:
    """Solve the built-in synthetic walking example (3 DOFs, 9 muscles) with a known answer."""
    output = _user_path(output)
    from .examples.demo import run_demo
    from .problem.settings import Settings
    from .solving.solution import SolverDidNotConverge

    if output.exists() and not overwrite:
        console.print(
            f"[red]error:[/red] output folder {output} already exists; choose another "
            "with --output or pass --overwrite"
        )
        raise typer.Exit(2)
    if output.exists():
        from .io.solution_files import check_replaceable

        try:
            check_replaceable(output)
        except FileExistsError as error:
            raise _fail(str(error)) from None
    try:
        settings = Settings(
            formulation=formulation, transcription=transcription, initial_guess=initial_guess
        )
    except ValueError as error:
        console.print(f"[red]error:[/red] {error}")
        raise typer.Exit(2) from None
    with spinner(console, "solving the built-in example..."), warnings_as_notes():
        try:
            report = run_demo(output, settings, overwrite=overwrite)
        except SolverDidNotConverge as error:
            console.print(f"[bold red]NOT CONVERGED:[/bold red] {error}")
            raise typer.Exit(1) from None
    s = report.solution
    console.print(
        f"[green]converged[/green] ({s.status}) in {s.iterations} iterations, "
        f"objective {s.objective:.5g}, solve {s.wall_time_s:.2f} s, "
        f"build {s.build_time_s:.2f} s"
    )
    console.print(
        "joint moments matched: RMS error of muscles alone "
        f"{report.rms_moment_error_Nm:.3g} N m, "
        f"largest reserve {report.max_reserve_Nm:.3f} N m"
    )
    table = Table(title="tendon force vs the simulated ground truth")
    table.add_column("muscle")
    table.add_column("correlation", justify="right")
    table.add_column("RMS difference (N)", justify="right")
    for name, r in report.tendon_force_correlation.items():
        table.add_row(name, f"{r:.3f}", f"{report.rms_tendon_force_difference_N[name]:.1f}")
    console.print(table)
    console.print(f"results and figure written to [bold]{report.folder}[/bold]")


def _user_path(path):
    """A path given on the command line with ``~`` (or ``~user``) expanded to the home folder,
    as the configuration's paths are: quoted (``--output '~/results'``) the shell leaves it,
    and a folder named ``~`` appeared in the current one. None stays None."""
    return None if path is None else Path(path).expanduser()


def _user_path_entry(entry: str) -> str:
    """A ``--compare`` entry, a path or ``label=path``, with ``~`` expanded in its path."""
    if "=" in entry and not _user_path(entry).exists():
        label, _, path = entry.partition("=")
        return f"{label}={_user_path(path)}"
    return str(_user_path(entry))


def _fail(message: str, code: int = 2) -> typer.Exit:
    console.print(f"[bold red]error:[/bold red] {escape(message)}", soft_wrap=True)
    return typer.Exit(code)


def _parse_value(text: str, key: str = ""):
    """A --set value: TOML syntax (numbers, true/false, "strings", [lists]), none or null (no
    value: the field's unset state, e.g. settings.mesh_intervals=none; but IPOPT's own options,
    settings.solver.options.*, take the word as it is: nlp_scaling_method=none), else a
    string."""
    import tomllib

    if text.strip().lower() in ("none", "null") and not key.startswith("settings.solver.options."):
        return None
    try:
        return tomllib.loads(f"v = {text}")["v"]
    except tomllib.TOMLDecodeError:
        return text


def _split_names(values: list[str] | None) -> list[str] | None:
    if not values:
        return None
    names = [n.strip() for v in values for n in v.split(",") if n.strip()]
    return names or None


def show_note(message, *args, **kwargs) -> None:
    """A warning or remark as a yellow note (also ``warnings.showwarning``'s signature)."""
    console.print(f"[yellow]note:[/yellow] {escape(str(message))}", soft_wrap=True)


@contextlib.contextmanager
def warnings_as_notes():
    """Inside the block every warning is shown as a note (``show_note``), each time it is
    raised: the notes on the inputs as they are read and on the solution after the solve
    (``solving.solution_notes.SolutionNote``); the libraries' deprecations, addressed to their
    developers, are not shown."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("always")
        warnings.simplefilter("ignore", DeprecationWarning)
        warnings.simplefilter("ignore", PendingDeprecationWarning)
        warnings.showwarning = show_note  # restored on leaving the block
        yield


def ignored_option_notes(config, given: list[str], static_optimization: bool) -> list[str]:
    """Notes for options given on the command line that the solve will not use: ``given`` are
    the option names (``--radau-degree``) the user passed."""
    settings = config.settings
    unused = {
        "the static optimization (rigid tendons, every data sample of the window)": (
            [
                o
                for o in ("--formulation", "--transcription", "--radau-degree",
                          "--mesh-intervals", "--mesh-interval-s", "--padding-samples",
                          "--initial-guess")
                if static_optimization
            ]
        ),
        "the trapezoidal transcription": (
            ["--radau-degree"]
            if settings.transcription == "trapezoidal" and not static_optimization
            else []
        ),
        "rigid tendons": (
            ["--tendon-stiffness"]
            if static_optimization or settings.formulation == "rigid"
            else []
        ),
        "unfiltered inputs (filter.enabled = false)": (
            ["--filter-hz", "--filter-order"] if not config.filter.enabled else []
        ),
    }
    notes = []
    for what, options in unused.items():
        ignored = [o for o in options if o in given]
        if ignored:
            notes.append(f"{', '.join(ignored)} ignored: not used by {what}")
    return notes


@app.command("solve")
def solve_command(
    config: Path = typer.Argument(..., help="the trial configuration (.toml, or config.json)"),
    output: Path | None = typer.Option(
        None, "--output", "-o", help="results folder (default: 'output' in the config)"
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", metavar="", help="replace an existing output folder"
    ),
    formulation: str | None = typer.Option(None, help="F1, F2, F3, F4 or rigid"),
    transcription: str | None = typer.Option(None, help="radau or trapezoidal"),
    radau_degree: int | None = typer.Option(None, help="collocation points per interval"),
    mesh_intervals: int | None = typer.Option(None, help="mesh intervals over the padded window"),
    mesh_interval_s: float | None = typer.Option(None, help="or the length of one interval (s)"),
    padding_samples: int | None = typer.Option(
        None, help="data samples added at each end (at least settings.padding_min_s long; 0: none)"
    ),
    initial_guess: str | None = typer.Option(None, help="static-optimization or arbitrary"),
    curve_set: str | None = typer.Option(None, help="paper or opensim"),
    tendon_stiffness: float | None = typer.Option(None, help="kT of every muscle without its own"),
    max_iterations: int | None = typer.Option(None, help="IPOPT iteration limit"),
    tolerance: float | None = typer.Option(None, help="IPOPT tolerance"),
    window: tuple[float, float] | None = typer.Option(
        None,
        "--window",
        metavar="START END",
        help="the cycle's start and end (s), e.g. --window 0.6 1.9",
    ),
    coordinates: list[str] | None = typer.Option(
        None, "--coordinate", "-c", help="a coordinate (repeat, or comma-separate)"
    ),
    muscles: list[str] | None = typer.Option(
        None, "--muscle", "-m", help="a muscle (repeat, or comma-separate)"
    ),
    model: str | None = typer.Option(None, metavar="PATH", help=".osim model"),
    motion: str | None = typer.Option(None, metavar="PATH", help="inverse kinematics .mot/.sto"),
    moments: str | None = typer.Option(None, metavar="PATH", help="inverse dynamics .sto"),
    muscle_analysis: str | None = typer.Option(
        None, metavar="PATH", help="MuscleAnalysis output folder"
    ),
    function_based_paths: str | None = typer.Option(
        None, metavar="PATH", help="FunctionBasedPathSet .xml"
    ),
    filter_hz: float | None = typer.Option(None, help="low-pass cutoff of every signal (Hz)"),
    filter_order: int | None = typer.Option(None, help="Butterworth order"),
    no_filter: bool = typer.Option(
        False, "--no-filter", metavar="", help="do not filter the inputs"
    ),
    name: str | None = typer.Option(None, help="trial name for the results"),
    report: bool = typer.Option(
        False,
        "--report",
        metavar="",
        help="also write report.pdf and report_png/ into the results folder",
    ),
    static_optimization: bool = typer.Option(
        False,
        "--static-optimization",
        metavar="",
        help="solve rigid-tendon static optimization instead (every sample of the window)",
    ),
    set_: list[str] | None = typer.Option(
        None,
        "--set",
        help="any configuration field, dotted: settings.solver.tolerance=1e-4, "
        "filter.moments_hz=false, overrides.'soleus_r'.tendon_stiffness=20, "
        "settings.mesh_intervals=none (unset; repeatable)",
    ),
) -> None:
    """Solve one trial described by a TOML configuration; options override the file.

    Exit status: 0 converged, 1 not converged (results written for diagnosis, marked
    NOT_CONVERGED.txt), 2 bad input (nothing solved).
    """
    from pydantic import ValidationError

    from .io.config import PATH_FIELDS, TrialConfig
    from .workflow import TrialInputError, prestart_muscle_analysis, solve_config

    config, output = _user_path(config), _user_path(output)
    changes: dict = {}
    for key, value in (
        ("settings.formulation", formulation),
        ("settings.transcription", transcription),
        ("settings.radau_degree", radau_degree),
        ("settings.mesh_intervals", mesh_intervals),
        ("settings.mesh_interval_s", mesh_interval_s),
        ("settings.padding_samples", padding_samples),
        ("settings.initial_guess", initial_guess),
        ("settings.curve_set", curve_set),
        ("settings.tendon_stiffness", tendon_stiffness),
        ("settings.solver.max_iterations", max_iterations),
        ("settings.solver.tolerance", tolerance),
        ("filter.cutoff_hz", filter_hz),
        ("filter.order", filter_order),
        ("name", name),
        ("window_s", list(window) if window else None),
        ("coordinates", _split_names(coordinates)),
        ("muscles", _split_names(muscles)),
    ):
        if value is not None:
            changes[key] = value
    for key, value in (
        ("model", model),
        ("motion", motion),
        ("moments", moments),
        ("muscle_analysis", muscle_analysis),
        ("function_based_paths", function_based_paths),
    ):
        if value is not None:
            if not value.strip():
                raise _fail(f"--{key.replace('_', '-')} was given an empty path; name the file "
                            "or folder, or leave the option out to use the configuration's")
            changes[key] = str(_user_path(value).resolve())
    if no_filter:
        changes["filter.enabled"] = False
    for item in set_ or []:
        key, sep, text = item.partition("=")
        if not sep or not key.strip():
            raise _fail(f"--set {item!r}: expected KEY=VALUE, e.g. settings.solver.tolerance=1e-4")
        key = key.strip().replace("'", "").replace('"', "")
        changes[key] = _parse_value(text.strip(), key)
        if key in PATH_FIELDS and isinstance(changes[key], str) and changes[key].strip():
            changes[key] = str(_user_path(changes[key]))

    try:
        with warnings_as_notes():
            cfg = TrialConfig.load(config)
            if changes:
                cfg = cfg.with_changes(changes)
            given = {
                "--formulation": formulation,
                "--transcription": transcription,
                "--radau-degree": radau_degree,
                "--mesh-intervals": mesh_intervals,
                "--mesh-interval-s": mesh_interval_s,
                "--padding-samples": padding_samples,
                "--initial-guess": initial_guess,
                "--tendon-stiffness": tendon_stiffness,
                "--filter-hz": filter_hz,
                "--filter-order": filter_order,
            }
            for note in ignored_option_notes(
                cfg, [k for k, v in given.items() if v is not None], static_optimization
            ):
                show_note(note)
            # OpenSim (if needed) loads the model while the inputs are read and the solver loads
            opensim_worker = prestart_muscle_analysis(cfg)
            doing = f"solving {cfg.trial_name} ({cfg.settings.formulation.value})..."
            with spinner(console, doing):
                solution = solve_config(
                    cfg,
                    output=output,
                    overwrite=overwrite,
                    report=report,
                    static_optimization=static_optimization,
                    opensim_worker=opensim_worker,
                )
    except (TrialInputError, ValidationError, FileExistsError) as error:
        raise _fail(str(error)) from None
    except OSError as error:  # the system refused a file operation (a special or full disk)
        raise _fail(f"{error}; the results were not written") from None
    folder = solution.info.get("output_folder")
    if folder is not None:  # absolute, whether it came from --output or the configuration
        folder = Path(folder).resolve()
    if not solution.converged:
        console.print(
            f"[bold red]NOT CONVERGED[/bold red] [red]({escape(solution.status)} after "
            f"{solution.iterations} iterations): the results written to {escape(str(folder))} "
            "are the solver's last iterate for diagnosis; the results are not a solution.[/red]",
            soft_wrap=True,
        )
        from .solving.solution import non_convergence_advice

        advice = non_convergence_advice(solution).replace(
            "settings.solver.max_iterations", "--max-iterations"
        )
        console.print(escape(advice), soft_wrap=True)
        raise typer.Exit(1)
    s = solution
    console.print(
        f"[green]converged[/green] ({escape(s.status)}) in {s.iterations} iterations: "
        f"{len(s.activations.columns)} muscles, {len(s.reserve_torques_Nm.columns)} coordinates, "
        f"objective {s.objective:.6g}, "
        + (f"solve {s.wall_time_s:.2g} s" if s.formulation == "static-optimization"
           else f"IPOPT {s.wall_time_s:.1f} s, build {s.build_time_s:.1f} s")
    )
    console.print(
        f"largest reserve torque {s.max_reserve_torque_Nm:.3f} N m, largest moment "
        f"error {s.max_moment_error_Nm:.2e} N m"
    )
    peaks = s.activations.max().sort_values(ascending=False).head(10)
    cancelling = s.info.get("passive_force_cancelling_muscles")
    console.print(_peak_table("peak activations (top 10)", peaks, cancelling))
    console.print(f"results written to [bold]{escape(str(folder))}[/bold]")


def _peak_table(title: str, peaks, cancelling):
    """Peak activations; a peak reached at a slack tendon, where the activation only cancels
    a negative passive force (``cancelling``: muscle -> its largest such activation, see
    ``workflow.cancelled_passive_force_muscles``), is marked, with the reason under the
    table."""
    from rich.console import Group
    from rich.text import Text

    cancelling = cancelling or {}
    marked = {m for m, value in peaks.items() if cancelling.get(m, -1.0) >= value - 1e-3}
    table = Table(title=title)
    table.add_column("muscle")
    table.add_column("peak activation", justify="right")
    for muscle, value in peaks.items():
        table.add_row(escape(muscle) + (" *" if muscle in marked else ""), f"{value:.3f}")
    if not marked:
        return table
    return Group(
        table,
        Text(
            "* a peak at a slack tendon, where the activation only cancels a negative passive "
            "fiber force (see the note above): it moves no joint"
        ),
    )


@app.command("inspect")
def inspect_command(
    file: Path = typer.Argument(
        ...,
        help="an .osim model, a .sto/.mot table, a FunctionBasedPathSet .xml, an OpenSim "
        "MuscleAnalysis folder or a results folder",
    ),
    all_rows: bool = typer.Option(False, "--all", metavar="", help="list every muscle/column/path"),
) -> None:
    """Summarize an .osim model (muscles, types, coordinates), a .sto/.mot table, a
    FunctionBasedPathSet .xml (its paths, and whether OpenSim is needed to evaluate them), an
    OpenSim MuscleAnalysis folder (muscles, frames, the coordinates it has moment arms for and
    the muscles crossing each) or a results folder of 'mrs solve' (converged or not,
    objective, reserves, peak activations)."""
    import warnings

    file = _user_path(file)
    if file.is_dir():
        from .io.muscle_analysis_folder import is_muscle_analysis_folder
        from .io.results import ResultsError, load_results

        if is_muscle_analysis_folder(file) and not (file / "summary.json").exists():
            _inspect_muscle_analysis_folder(file, all_rows)
            return

        try:
            loaded = load_results(file)
        except ResultsError as error:
            raise _fail(
                f"{error} 'mrs inspect' reads a results folder, or a file: an .osim model, a "
                ".sto/.mot table or a FunctionBasedPathSet .xml."
            ) from None
        _inspect_results(loaded, all_rows)
        return
    if not file.exists():
        raise _fail(f"{file} does not exist; check the path")
    if not file.is_file():
        raise _fail(f"{file} is not a regular file; give an .osim, .sto, .mot or .xml file")
    suffix = file.suffix.lower()
    if suffix == ".osim":
        from .io.osim_model import OsimModelError, read_osim_model

        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                model = read_osim_model(file)
        except OsimModelError as error:
            raise _fail(str(error)) from None
        _inspect_model(model, all_rows)
    elif suffix in (".sto", ".mot", ".txt"):
        from .io.storage import StorageError, read_storage

        try:
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                # shown despite repeated time stamps (said in a note; mrs solve refuses them)
                table = read_storage(file, drop_duplicate_times=True)
        except StorageError as error:
            raise _fail(str(error)) from None
        for warning in caught:  # a quirk of the file, said as a note (not Python's warning)
            message = str(warning.message)
            if "repeating the previous time stamp" in message:
                message = message.rstrip(".") + (
                    "; mrs solve refuses such a file unless the configuration says "
                    "repeated_time_stamps = 'keep-first' (--set repeated_time_stamps=keep-first)"
                )
            show_note(message)
        _inspect_table(table, all_rows)
    elif suffix == ".xml":
        from .io.function_based_paths import FunctionBasedPathsError, read_function_based_paths

        try:
            found = read_function_based_paths(file)
        except FunctionBasedPathsError as error:
            raise _fail(str(error)) from None
        _inspect_paths(found, all_rows)
    else:
        raise _fail(
            f"{file}: unknown kind of file; give an .osim, .sto, .mot or FunctionBasedPathSet "
            ".xml file"
        )


def _inspect_muscle_analysis_folder(folder: Path, all_rows: bool) -> None:
    """An OpenSim MuscleAnalysis folder: its muscles, time range, the coordinates it has
    moment arms for, and per coordinate the muscles that cross it (|moment arm| above the
    configuration's default moment_arm_threshold_m at some frame, as the muscle selection)."""
    import numpy as np

    from .io.muscle_analysis_folder import (
        MuscleAnalysisFolderError,
        moment_arm_coordinates,
        read_muscle_analysis_folder,
    )
    from .io.preprocessing import DEFAULT_MOMENT_ARM_THRESHOLD_M
    from .io.storage import StorageError

    try:
        coordinates = moment_arm_coordinates(folder)
        if not coordinates:
            raise _fail(f"MuscleAnalysis folder {folder} has a Length file but no MomentArm "
                        "files; rerun the MuscleAnalysis with moment arms for your coordinates")
        geometry = read_muscle_analysis_folder(folder, coordinates)
    except (MuscleAnalysisFolderError, StorageError) as error:
        raise _fail(str(error)) from None
    time = geometry.time_s
    rate = _rate_text(time)
    console.print(
        f"[bold]OpenSim MuscleAnalysis folder[/bold] {escape(str(folder))}: "
        f"{len(geometry.muscle_names)} muscles, {len(time)} frames, {time[0]:g} to {time[-1]:g} s"
        f"{rate}; moment arms for {len(coordinates)} coordinates",
        soft_wrap=True,
    )
    table = Table("coordinate", "muscles crossing it", "largest |moment arm| (m)")
    crossing = np.abs(geometry.moment_arms_m).max(axis=0)  # (muscles, coordinates)
    for k, name in enumerate(coordinates):
        spanning = [m for m, arm in zip(geometry.muscle_names, crossing[:, k], strict=True)
                    if arm > DEFAULT_MOMENT_ARM_THRESHOLD_M]
        table.add_row(name, str(len(spanning)), f"{crossing[:, k].max():.4f}")
    console.print(table)
    names = list(geometry.muscle_names)
    shown = names if all_rows else names[:12]
    more = "" if all_rows or len(names) <= 12 else f", ... ({len(names) - 12} more: --all)"
    console.print(f"muscles: {escape(', '.join(shown))}{more}", soft_wrap=True)
    console.print(
        "use it with muscle_analysis = \"<this folder>\" in the configuration (coordinates "
        "among those above)",
        soft_wrap=True,
    )


def _inspect_results(loaded, all_rows: bool) -> None:
    summary = loaded.summary
    console.print(
        f"[bold]results of {escape(str(summary.get('trial', loaded.source.name)))}[/bold] "
        f"({escape(str(loaded.source))}): {summary.get('formulation', '?')}, "
        f"{summary.get('transcription', '?')}, {len(loaded.muscles)} muscles, "
        f"{len(loaded.coordinates)} coordinates"
    )
    iterations = summary.get("iterations", "?")
    status = escape(str(summary.get("status", "?")))
    if loaded.converged:
        console.print(f"[green]converged[/green] ({status}) in {iterations} iterations")
    else:
        console.print(
            f"[bold red]NOT CONVERGED[/bold red] [red]({status} after {iterations} iterations): "
            "these tables are the solver's last iterate, not a solution[/red]",
            soft_wrap=True,
        )
    figures = []
    objective = "objective {:.6g}"
    if summary.get("formulation") == "static-optimization":  # which kind of figure it is
        objective += (" (over the frames' times)" if "objective_sum_over_frames" in summary
                      else " (sum over frames)")
    for key, text in (
        ("objective", objective),
        ("max_reserve_torque_Nm", "largest reserve torque {:.3f} N m"),
        ("max_moment_error_Nm", "largest moment error {:.2e} N m"),
        ("wall_time_s", "solver wall time {:.1f} s"),
    ):
        if isinstance(summary.get(key), int | float):
            figures.append(text.format(summary[key]))
    if figures:
        console.print(", ".join(figures))
    recorded = [*summary.get("input_notes", []), *summary.get("solution_notes", [])]
    for note in [*loaded.notes, *(str(n) for n in recorded if n)]:
        show_note(note)
    peaks = loaded.tables["activations"].max().sort_values(ascending=False)
    shown = peaks if all_rows else peaks.head(10)
    title = "peak activations" + ("" if all_rows else " (top 10)")
    console.print(_peak_table(title, shown, summary.get("passive_force_cancelling_muscles")))
    if len(shown) < len(peaks):
        console.print(f"... {len(peaks) - len(shown)} more (use --all)")


def _inspect_paths(found, all_rows: bool) -> None:
    total = len(found.paths) + len(found.other)
    console.print(f"[bold]FunctionBasedPathSet[/bold] ({escape(str(found.path))}): {total} paths")
    if found.other:
        console.print(
            f"{len(found.paths)} polynomial, {len(found.other)} other (these need OpenSim's "
            "muscle analysis: "
            + escape(", ".join(f"{name} {what}" for name, what in list(found.other.items())[:3]))
            + (", ..." if len(found.other) > 3 else "")
            + ")"
        )
    else:
        console.print(
            "all polynomials of the coordinates: evaluated by this package, no OpenSim needed "
            "(unless the model has a muscle without a path, or constraints other than couplers)"
        )
    groups: dict[tuple[str, ...], list] = {}
    for path in found.paths.values():
        groups.setdefault(path.coordinates, []).append(path)
    table = Table(title="coordinates of the polynomial paths")
    for column in ("coordinates", "paths", "orders"):
        table.add_column(column)
    for coordinates, paths in sorted(groups.items(), key=lambda item: -len(item[1])):
        orders = sorted({int(p.exponents.sum(axis=1).max()) for p in paths})
        table.add_row(", ".join(coordinates), str(len(paths)), ", ".join(map(str, orders)))
    console.print(table)
    if all_rows:
        console.print("paths: " + ", ".join(found.paths))


def _inspect_model(model, all_rows: bool) -> None:
    import math
    from collections import Counter

    types = Counter(model.muscle_types.values())
    console.print(
        f"[bold]{escape(model.name)}[/bold] ({escape(str(model.path))}), OpenSim "
        f"document version {model.opensim_version}"
    )
    console.print(
        f"{len(model.muscles)} enabled muscles: "
        + ", ".join(f"{n} {escape(t)}" for t, n in types.items())
        + (f"; {len(model.disabled_muscles)} disabled" if model.disabled_muscles else "")
    )
    table = Table(title="muscles")
    for column in (
        "muscle",
        "type",
        "FM0 (N)",
        "lM0 (m)",
        "lTs (m)",
        "alpha0 (deg)",
        "vMmax (lM0/s)",
    ):
        named = column in ("muscle", "type")  # names whole (wrapped if need be), never cut
        table.add_column(
            column, justify="left" if named else "right", overflow="fold" if named else "ellipsis"
        )
    shown = model.muscles if all_rows else model.muscles[:60]
    for m in shown:
        table.add_row(
            m.name,
            model.muscle_types[m.name],
            f"{m.max_isometric_force_N:.0f}",
            f"{m.optimal_fiber_length_m:.4f}",
            f"{m.tendon_slack_length_m:.4f}",
            f"{math.degrees(m.pennation_angle_at_optimal_rad):.1f}",
            f"{m.max_contraction_velocity_m_per_s / m.optimal_fiber_length_m:.3g}",
        )
    console.print(table)
    if len(shown) < len(model.muscles):
        console.print(f"... {len(model.muscles) - len(shown)} more (use --all)")
    coords = Table(title=f"{len(model.coordinates)} coordinates")
    for column in ("coordinate", "joint", "motion", "range", "notes"):
        coords.add_column(column)
    for c in model.coordinates.values():
        if c.range is None:
            rng = ""
        elif c.is_angle:
            rng = f"{math.degrees(c.range[0]):.0f} to {math.degrees(c.range[1]):.0f} deg"
        else:
            rng = f"{c.range[0]:.3g} to {c.range[1]:.3g}"
        notes = []
        if c.locked:
            notes.append("locked")
        if c.clamped:
            notes.append("clamped")
        if c.has_coupler_constraint:
            notes.append("coupled to " + ", ".join(c.coupler_independent_coordinates))
        coords.add_row(
            c.name, f"{c.joint} ({c.joint_type})", c.motion_type, rng, escape("; ".join(notes))
        )
    console.print(coords)


def _inspect_table(table, all_rows: bool) -> None:

    time = table.time_s
    rate = _rate_text(time)
    angles = any(_maybe_angle(short) for short in table.short_labels)
    if not angles:
        units = "; no column is an angle by its name (moments, forces, translations)"
    elif table.in_degrees_declared:
        units = "; angles in " + (
            "degrees (inDegrees=yes)" if table.in_degrees else "radians (inDegrees=no)"
        )
    else:
        units = "; no inDegrees line (as a motion, its angles would be read as radians)"
    console.print(f"[bold]{escape(table.name)}[/bold] ({escape(str(table.path))})")
    columns = len(table.labels)
    console.print(
        f"{len(time)} rows, {columns} column{'' if columns == 1 else 's'} (plus time), time "
        f"{time[0]:g} to {time[-1]:g} s{rate}{units}",
        soft_wrap=True,
    )
    if not table.in_degrees_declared and angles:
        _note_values_beyond_radians(table)
    out = Table(title="columns")
    for column in ("column", "short label", "min", "max"):
        out.add_column(column, justify="right" if column in ("min", "max") else "left")
    labels = table.labels if all_rows else table.labels[:80]
    for i, label in enumerate(labels):
        short = table.short_labels[i]
        values = table.values[:, i]
        out.add_row(
            label, "" if short == label else short, f"{values.min():.4g}", f"{values.max():.4g}"
        )
    console.print(out)
    if len(labels) < len(table.labels):
        console.print(f"... {len(table.labels) - len(labels)} more (use --all)")


def _rate_text(time) -> str:
    """', 100 Hz' (the median step's rate), with the steps and the mean rate when they are
    uneven beyond the rounding of printed time stamps; '' for a single row."""
    import numpy as np

    steps = np.diff(np.asarray(time, dtype=float))
    if not steps.size:
        return ""
    rate = f", {1 / np.median(steps):.4g} Hz"
    if steps.min() > 0 and steps.max() > 1.01 * steps.min():
        rate += (f" (median step; uneven: steps of {steps.min():.3g} to {steps.max():.3g} s, "
                 f"mean rate {len(steps) / (time[-1] - time[0]):.4g} Hz)")
    return rate


def _maybe_angle(short_label: str) -> bool:
    """Whether a column may hold an angle: not a translation (``_tx`` ...) nor, by its name, a
    moment, force or torque (inverse dynamics, ground reactions' ``_vx``, ``_px`` ...)."""
    loads = ("moment", "force", "torque")
    return (not short_label.endswith(("_tx", "_ty", "_tz"))
            and not any(word in short_label.lower() for word in loads))


def _note_values_beyond_radians(table) -> None:
    """A table without an inDegrees line whose largest value, outside the columns that are
    translations, moments, forces or torques by their names (ground reactions' ``_vx``, ``_px``
    included), is beyond 2 pi: as a motion it would be
    read as radians, and ``mrs solve`` refuses it once the model says which are angles."""
    import numpy as np

    candidates = [i for i, short in enumerate(table.short_labels)
                  if _maybe_angle(short) and np.isfinite(table.values[:, i]).any()]
    if not candidates:
        return
    peaks = [float(np.nanmax(np.abs(table.values[:, i]))) for i in candidates]
    largest = int(np.argmax(peaks))
    if peaks[largest] > 2 * math.pi:
        name = table.short_labels[candidates[largest]]
        show_note(f"as a motion: {name} reaches {peaks[largest]:.4g}, more than 2 pi, not a "
             "plausible angle in radians; if the file holds degrees, set "
             "motion_in_degrees = true in the configuration")


@app.command("batch")
def batch_cli(
    manifest: Path = typer.Argument(..., help="the manifest (.toml or .csv) listing the trials"),
    workers: int = typer.Option(2, "--workers", "-w", min=1, help="local worker processes"),
    scheduler: str | None = typer.Option(
        None, "--scheduler", help="address of an existing Dask scheduler (tcp://host:8786)"
    ),
    force: bool = typer.Option(False, "--force", metavar="", help="solve every trial again"),
    output_root: Path | None = typer.Option(
        None, "--output-root", help="folder for the results (default: the manifest's)"
    ),
    report: bool = typer.Option(
        True, "--report/--no-report", help="write report.pdf and PNGs for every solved trial"
    ),
) -> None:
    """Solve many trials in parallel on Dask; finished trials are skipped on a rerun.

    Exit status: 0 all converged, 1 some failed, 2 bad manifest or scheduler, 130 interrupted.
    """
    from .batch import batch_command

    manifest, output_root = _user_path(manifest), _user_path(output_root)
    code = batch_command(
        manifest,
        workers=workers,
        scheduler=scheduler,
        force=force,
        output_root=output_root,
        console=console,
        report=report,
    )
    raise typer.Exit(code)


@app.command("report")
def report_cli(
    results: Path = typer.Argument(..., help="a results folder (or a reference .sto)"),
    compare: list[str] = typer.Option(
        [],
        "--compare",
        "-c",
        help="results folders, MocoInverse solutions or Static Optimization activation files "
        "to overlay, each optionally 'label=path' (repeat the option)",
    ),
    output: Path | None = typer.Option(
        None,
        "--output",
        "-o",
        help="the PDF (default RESULTS/report.pdf); the PNGs go to <its stem>_png/ beside it",
    ),
    percent: bool = typer.Option(
        False, "--percent", metavar="", help="time axis in % of the trial"
    ),
    overwrite: bool = typer.Option(
        False, "--overwrite", metavar="", help="replace an existing PDF named with --output"
    ),
) -> None:
    """Figures of a solution: activations, tendon forces, reserves, moments, fiber lengths."""
    from .report import report_command

    results, output = _user_path(results), _user_path(output)
    compare = [_user_path_entry(entry) for entry in compare]
    try:
        figures = report_command(
            results, compare, output, percent_of_trial=percent, overwrite=overwrite
        )
    except (FileNotFoundError, FileExistsError, ValueError) as error:
        raise _fail(str(error)) from None
    console.print(
        f"wrote {len(figures.pages)} pages to [bold]{figures.pdf}[/bold] "
        f"(PNGs in {figures.png_dir})"
    )
    for note in figures.notes:
        console.print(f"note: {note}")


def main() -> None:  # pragma: no cover
    """The ``mrs`` console script: the app, then a quick exit (ends the calling process: for
    the console script only; call ``app`` from Python).

    Dismantling the interpreter's modules at exit (pandas, SciPy, CasADi) takes about 0.2 s,
    10 % of a 3D walking solve. Once the command is done (every file written and closed, its
    message printed) and no other non-daemon thread runs, the exit handlers run and the process
    ends without that teardown. Errors (tracebacks) take the usual way out.
    """
    import atexit
    import os
    import sys
    import threading

    try:
        app()
        code = 0
    except SystemExit as stop:
        code = stop.code
    if not (code is None or isinstance(code, int)) or any(
        t is not threading.main_thread() and t.is_alive() and not t.daemon
        for t in threading.enumerate()
    ):
        sys.exit(code)  # a message to print, or threads to wait for: the usual exit

    def flush() -> bool:
        try:
            for stream in (sys.stdout, sys.stderr):
                if stream is not None:
                    stream.flush()
            return True
        except (OSError, ValueError):  # a closed pipe (mrs inspect ... | head): as Python does
            return False

    flushed = flush()
    atexit._run_exitfuncs()
    flushed = flush() and flushed
    os._exit(int(code or 0) if flushed else 120)


if __name__ == "__main__":  # pragma: no cover
    main()
